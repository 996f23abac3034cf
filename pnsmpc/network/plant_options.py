"""Imperfections of the simulated plant that the controllers' linear model leaves out.

The controllers are designed on the linear model (paper eq. 1-2). A network file's optional
``[plant]`` table makes the plant they run on depart from it (:mod:`pnsmpc.model.nonideal`);
every imperfection is off by default::

    [plant]
    coupling = "nonlinear"    # tie power P_ij sin(dtheta_i - dtheta_j); default "linear"
    rate_limit = 0.0017       # |d dPm/dt| <= rate_limit [p.u./s] in every area, > 0; default none
    deadband = 0.0005         # governor deadband on domega [p.u.] in every area, >= 0; default 0
    [[plant.area]]            # optional per-area overrides of rate_limit and deadband
    id = 2                    # an existing area id, at most one table per area
    rate_limit = 0.1

An area without an override takes the table's values; an override sets only the keys it
lists. An area has no rate limit unless ``rate_limit`` is given for it (in the table or in its
override). Validation (:func:`validate_plant_options`) raises
:class:`~pnsmpc.errors.NetworkError` naming ``plant.rate_limit``, ``plant.area[2].deadband``
(overrides counted from 1), ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from pnsmpc.errors import NetworkError

if TYPE_CHECKING:
    from pnsmpc.network.network import Network

__all__ = ["COUPLINGS", "AreaPlantOptions", "PlantOptions", "validate_plant_options"]

COUPLINGS = ("linear", "nonlinear")


@dataclass(frozen=True)
class AreaPlantOptions:
    """Overrides of the plant's imperfections for the area with id ``id`` (None: the table's value)."""

    id: int
    rate_limit: float | None = None
    deadband: float | None = None


@dataclass(frozen=True)
class PlantOptions:
    """The simulated plant's imperfections (module docstring); the defaults are the linear plant.

    Parameters
    ----------
    coupling : {"linear", "nonlinear"}
        Tie power ``P_ij (dtheta_i - dtheta_j)`` or ``P_ij sin(dtheta_i - dtheta_j)``.
    rate_limit : float or None
        Generation rate limit ``|d dPm/dt| <= rate_limit`` [p.u./s] of every area; None: none.
    deadband : float
        Half-width [p.u. of speed] of every area's governor deadband; 0: none.
    areas : tuple of AreaPlantOptions
        Per-area overrides of ``rate_limit`` and ``deadband``.
    """

    coupling: str = "linear"
    rate_limit: float | None = None
    deadband: float = 0.0
    areas: tuple[AreaPlantOptions, ...] = ()

    def rate_limits(self, network: Network) -> np.ndarray:
        """Each area's rate limit [p.u./s] in state order, ``inf`` where it has none."""
        return np.array([_or(self._override(a.id).rate_limit, self.rate_limit, math.inf) for a in network.areas])

    def deadbands(self, network: Network) -> np.ndarray:
        """Each area's deadband half-width [p.u.] in state order (0: none)."""
        return np.array([_or(self._override(a.id).deadband, self.deadband, 0.0) for a in network.areas])

    def is_linear(self, network: Network) -> bool:
        """True when no imperfection acts on ``network``: the plant is the linear model."""
        return (self.coupling == "linear" and bool(np.all(np.isinf(self.rate_limits(network))))
                and not np.any(self.deadbands(network)))

    def restrict(self, area_ids) -> PlantOptions:
        """The options of the sub-network of these areas (the overrides of the others dropped)."""
        keep = set(area_ids)
        return replace(self, areas=tuple(o for o in self.areas if o.id in keep))

    def describe(self) -> str:
        """The options that are set, e.g. ``"coupling=nonlinear, rate_limit=0.0017; area 2: deadband=0.0"``."""
        parts = [f"coupling={self.coupling}"] if self.coupling != "linear" else []
        parts += [f"rate_limit={self.rate_limit!r}"] if self.rate_limit is not None else []
        parts += [f"deadband={self.deadband!r}"] if self.deadband else []
        text = ", ".join(parts)
        for o in self.areas:
            keys = [f"{k}={getattr(o, k)!r}" for k in ("rate_limit", "deadband") if getattr(o, k) is not None]
            text += ("; " if text else "") + f"area {o.id}: " + ", ".join(keys)
        return text

    def _override(self, area_id: int) -> AreaPlantOptions:
        return next((o for o in self.areas if o.id == area_id), AreaPlantOptions(area_id))


def _or(*values):
    """The first value that is not None."""
    return next(v for v in values if v is not None)


def _check(value: float | None, field: str, *, allow_zero: bool) -> None:
    if value is None:
        return
    ok = (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
          and (value >= 0 if allow_zero else value > 0))
    if not ok:
        raise NetworkError(field, f"expected a finite number {'>= 0' if allow_zero else '> 0'}, found {value!r}")


def validate_plant_options(network: Network) -> None:
    """Check a network's plant options; raise :class:`NetworkError` naming ``plant.<field>``.

    Raises
    ------
    NetworkError
        For an unknown coupling, a rate limit that is not a finite number > 0, a deadband
        that is not a finite number >= 0, an override of an unknown area or a second one of
        the same area.
    """
    opts = network.plant
    if opts.coupling not in COUPLINGS:
        raise NetworkError("plant.coupling", f"expected one of {', '.join(COUPLINGS)}, found {opts.coupling!r}")
    _check(opts.rate_limit, "plant.rate_limit", allow_zero=False)
    _check(opts.deadband, "plant.deadband", allow_zero=True)
    ids, seen = set(network.area_ids), set()
    for k, o in enumerate(opts.areas, start=1):
        where = f"plant.area[{k}]"
        if o.id not in ids:
            raise NetworkError(f"{where}.id", f"expected the id of an existing area, found unknown id {o.id!r}")
        if o.id in seen:
            raise NetworkError(f"{where}.id", f"expected at most one override per area, found area {o.id} again")
        seen.add(o.id)
        _check(o.rate_limit, f"{where}.rate_limit", allow_zero=False)
        _check(o.deadband, f"{where}.deadband", allow_zero=True)
