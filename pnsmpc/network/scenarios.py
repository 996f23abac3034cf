"""The three scenarios of the HYCON2 PNS benchmark, and the plug-and-play run ``pnp``, shipped as package data.

``pnp`` is scenario 1 from t = 0, area 5 joining at t = 50 (scenario 2's
topology) and area 4 leaving at t = 100 (scenario 3's), Tsim = 150; see
``pnsmpc/network/data/pnp.toml`` and :mod:`pnsmpc.network.events`.
"""

from __future__ import annotations

from importlib import resources

from pnsmpc.errors import NetworkError
from pnsmpc.network.netfile import network_from_text
from pnsmpc.network.network import Network

SCENARIO_NAMES = ("scenario1", "scenario2", "scenario3")
"""The benchmark's three scenarios (the sweep's default set)."""
BUILTIN_NAMES = SCENARIO_NAMES + ("pnp",)
"""Every built-in network: the three scenarios and the plug-and-play run ``pnp``."""


def load_scenario(name: str | int) -> Network:
    """Load a built-in benchmark scenario.

    Parameters
    ----------
    name : str or int
        ``"scenario1"``, ``"scenario2"``, ``"scenario3"``, the number 1, 2, 3, or ``"pnp"``.

    Returns
    -------
    Network

    Raises
    ------
    NetworkError
        If there is no such scenario.
    """
    key = f"scenario{name}" if isinstance(name, int) or str(name).isdigit() else str(name)
    if key not in BUILTIN_NAMES:
        raise NetworkError("scenario", f"expected one of {', '.join(SCENARIO_NAMES)} (or 1, 2, 3) or pnp, "
                           f"found {name!r}")
    text = resources.files("pnsmpc.network").joinpath("data", f"{key}.toml").read_text(encoding="utf-8")
    return network_from_text(text, f"pnsmpc/network/data/{key}.toml")
