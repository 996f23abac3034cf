"""Shared fixtures: the reference figures derived from the benchmark's Matlab data.

``tests/data/hycon2_reference.npz`` and ``hycon2_reference_indexes.json`` were written by
``tests/derive_reference.py`` from the 18 ``dataSim.mat`` files of the HYCON2 PNS
benchmark (Riverso & Ferrari-Trecate, 2012). Keys are ``"<scenario>/<disc>_<mpc>"``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data"
SCENARIOS = ("scenario1", "scenario2", "scenario3")
SCHEMES = ("D", "Dss")
MPCS = ("MPCfull", "MPCdiag", "MPCzero")
EXPERIMENTS = [f"{s}/{d}_{m}" for s in SCENARIOS for d in SCHEMES for m in MPCS]


#: a small two-area network file (tests of the command lines); ``two_area_toml`` fills it in
TWO_AREA_NET = """\
name = "{name}"
Ts = 1.0
Tsim = {Tsim}

[[area]]
id = 1
H = 12.0
R = 0.05
D = 0.7
Tt = 0.65
Tg = 0.1
u_max = 0.5

[[area]]
id = 7
H = {H}
R = {R}
D = 0.9
Tt = 0.4
Tg = 0.1
u_max = 0.65

[[tie]]
between = [1, 7]
P = 4.0

[[load_step]]
time = 3
area = 1
level = 0.15

[[load_step]]
time = 12
area = 7
level = {level}
"""


def two_area_toml(name: str = "twoarea", Tsim: int = 30, H=10.0, R=0.0625, level=-0.1, N=None) -> str:
    """The text of :data:`TWO_AREA_NET` (with an ``[mpc] N`` section when N is given)."""
    text = TWO_AREA_NET.format(name=name, Tsim=Tsim, H=H, R=R, level=level)
    return text if N is None else text + f"\n[mpc]\nN = {N}\n"


class Reference:
    """Lazy access to one experiment's reference arrays: ``ref["scenario1/D_MPCzero"]["A"]``."""

    def __init__(self) -> None:
        self._npz = np.load(DATA / "hycon2_reference.npz")
        self.indexes = json.loads((DATA / "hycon2_reference_indexes.json").read_text())

    def __getitem__(self, key: str) -> dict[str, np.ndarray]:
        prefix = key + "/"
        return {k[len(prefix):]: self._npz[k] for k in self._npz.files if k.startswith(prefix)}


@pytest.fixture(scope="session")
def reference() -> Reference:
    return Reference()


def short_pnp(net=None):
    """The ``pnp`` scenario (or ``net``, a variant of it) in 15 samples instead of 150: every time
    divided by 10 (area 5 joins at t = 5, area 4 leaves at t = 10), the same sequence of events
    and load levels."""
    import dataclasses

    from pnsmpc.network.scenarios import load_scenario

    net = load_scenario("pnp") if net is None else net
    return dataclasses.replace(net, Tsim=net.Tsim // 10,
                               events=tuple(dataclasses.replace(e, time=e.time // 10) for e in net.events),
                               load_steps=tuple(dataclasses.replace(s, time=s.time // 10) for s in net.load_steps))
