"""Network description: areas, tie-lines, load steps and MPC weights.

A :class:`Network` is plain validated data. Files in the TOML network format are read
and written by :mod:`pnsmpc.network.netfile`; the benchmark's scenarios by
:mod:`pnsmpc.network.scenarios`; the linear model is assembled by :mod:`pnsmpc.model.continuous`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from pnsmpc.errors import NetworkError
from pnsmpc.network.events import Event, validate_events
from pnsmpc.network.graph import CouplingGraph
from pnsmpc.network.layout import PM, PV, STATES_PER_AREA, THETA
from pnsmpc.network.plant_options import PlantOptions, validate_plant_options


@dataclass(frozen=True)
class Area:
    """One generation area (paper Table 2). Times in seconds, powers in p.u."""

    id: int
    H: float
    R: float
    D: float
    Tt: float
    Tg: float
    u_max: float
    theta_max: float = 0.1


@dataclass(frozen=True)
class TieLine:
    """A tie-line between two areas (by id) with coefficient ``P`` (= P_ij = P_ji)."""

    between: tuple[int, int]
    P: float


@dataclass(frozen=True)
class LoadStep:
    """From sample ``time`` on, the load of area ``area`` (an id) is ``level``."""

    time: int
    area: int
    level: float


@dataclass(frozen=True)
class MpcSettings:
    """Horizon and per-area weights of the centralized MPC (paper section 2)."""

    N: int = 15
    Q: tuple[float, float, float, float] = (500.0, 0.01, 0.01, 10.0)
    R: float = 10.0


@dataclass(frozen=True)
class Network:
    """A power network: areas in state order, tie-lines, load steps, settings.

    Parameters
    ----------
    name : str
        Name of the network (used as the scenario name in results).
    areas : tuple of Area
        Areas in state order; area ``k`` owns states ``4k .. 4k+3`` and input ``k``.
    ties : tuple of TieLine
    load_steps : tuple of LoadStep
    Ts : float
        Sampling time [s].
    Tsim : int
        Simulation length in samples.
    mpc : MpcSettings
    events : tuple of Event
        Timed plug-in / unplug events (:mod:`pnsmpc.network.events`); none by default.
    plant : PlantOptions
        Imperfections of the simulated plant (:mod:`pnsmpc.network.plant_options`); none by default.

    Raises
    ------
    NetworkError
        If the description is inconsistent (see :func:`validate_network`).
    """

    name: str
    areas: tuple[Area, ...]
    ties: tuple[TieLine, ...] = ()
    load_steps: tuple[LoadStep, ...] = ()
    Ts: float = 1.0
    Tsim: int = 100
    mpc: MpcSettings = field(default_factory=MpcSettings)
    events: tuple[Event, ...] = ()
    plant: PlantOptions = field(default_factory=PlantOptions)

    def __post_init__(self) -> None:
        validate_network(self)

    @property
    def n_areas(self) -> int:
        return len(self.areas)

    @property
    def n_states(self) -> int:
        return STATES_PER_AREA * len(self.areas)

    @property
    def area_ids(self) -> tuple[int, ...]:
        return tuple(a.id for a in self.areas)

    @cached_property
    def graph(self) -> CouplingGraph:
        """The coupling graph (areas and ties), built once on first use."""
        return CouplingGraph.from_network(self)

    def area_index(self, area_id: int) -> int:
        """Position of the area with this id in state order, O(1).

        Raises
        ------
        NetworkError
            If no area has this id.
        """
        return self.graph.index(area_id)

    @property
    def theta_max(self) -> np.ndarray:
        return np.array([a.theta_max for a in self.areas])

    @property
    def u_max(self) -> np.ndarray:
        return np.array([a.u_max for a in self.areas])

    def tie_indices(self) -> list[tuple[int, int, float]]:
        """Tie-lines as ``(i, j, P)`` with ``i, j`` positions in state order, each once."""
        return list(self.graph.tie_indices())

    def neighbours(self, index: int) -> list[tuple[int, float]]:
        """Neighbours ``(j, P_ij)`` of the area at position ``index``, in tie order, O(degree)."""
        return list(self.graph.neighbours(index))

    def load_profile(self) -> np.ndarray:
        """Load level of each area at each sample, shape ``(Tsim, n_areas)``."""
        profile = np.zeros((self.Tsim, self.n_areas))
        for step in sorted(self.load_steps, key=lambda s: s.time):
            profile[step.time :, self.area_index(step.area)] = step.level
        return profile

    def Q_matrix(self) -> np.ndarray:
        """Block-diagonal state weight ``diag(Q_1, ..., Q_M)``."""
        return np.kron(np.eye(self.n_areas), np.diag(self.mpc.Q))

    def R_matrix(self) -> np.ndarray:
        """Input weight ``diag(R_1, ..., R_M)``."""
        return self.mpc.R * np.eye(self.n_areas)

    def equilibrium_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Matrices ``Ex, Eu`` with ``x^O = Ex dP_L`` and ``u^O = Eu dP_L``.

        ``x^O_i = (0, 0, dP_L_i, dP_L_i)`` and ``u^O_i = dP_L_i`` (paper section 2).
        """
        M = self.n_areas
        Ex = np.zeros((self.n_states, M))
        for k in range(M):
            Ex[STATES_PER_AREA * k + PM, k] = 1.0
            Ex[STATES_PER_AREA * k + PV, k] = 1.0
        return Ex, np.eye(M)

    def theta_indices(self) -> np.ndarray:
        """State indices of the angles ``dtheta_i``."""
        return STATES_PER_AREA * np.arange(self.n_areas) + THETA


def _check_positive(value: float, name: str, *, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        expected = ">= 0" if allow_zero else "> 0"
        raise NetworkError(name, f"expected a finite number {expected}, found {value!r}")


def validate_network(net: Network) -> None:
    """Check a network for consistency; raise :class:`NetworkError` naming the field."""
    if not net.name:
        raise NetworkError("name", "expected a non-empty string, found ''")
    if not net.areas:
        raise NetworkError("area", "expected at least one area, found none")
    _check_positive(net.Ts, "Ts")
    if net.Tsim < 1:
        raise NetworkError("Tsim", f"expected an integer >= 1, found {net.Tsim!r}")
    seen: set[int] = set()
    for k, a in enumerate(net.areas, start=1):
        if a.id in seen:
            raise NetworkError(f"area[{k}].id", f"expected a unique id, found {a.id} again")
        seen.add(a.id)
        for name in ("H", "R", "Tt", "Tg", "u_max", "theta_max"):
            _check_positive(getattr(a, name), f"area[{k}].{name}")
        _check_positive(a.D, f"area[{k}].D", allow_zero=True)
    pairs: set[frozenset[int]] = set()
    for k, t in enumerate(net.ties, start=1):
        if len(t.between) != 2:
            raise NetworkError(f"tie[{k}].between", f"expected two area ids, found {list(t.between)}")
        for end in t.between:
            if end not in seen:
                raise NetworkError(f"tie[{k}].between", f"expected ids of existing areas, found unknown id {end}")
        if t.between[0] == t.between[1]:
            raise NetworkError(f"tie[{k}].between", f"expected two distinct areas, found a tie from area {t.between[0]} to itself")
        pair = frozenset(t.between)
        if pair in pairs:
            raise NetworkError(f"tie[{k}].between", f"expected at most one tie per pair, found a second tie between areas {sorted(pair)}")
        pairs.add(pair)
        _check_positive(t.P, f"tie[{k}].P")
    steps: dict[tuple[int, int], int] = {}
    for k, s in enumerate(net.load_steps, start=1):
        if not 0 <= s.time < net.Tsim:
            raise NetworkError(f"load_step[{k}].time", f"expected an integer sample in [0, Tsim={net.Tsim}), found {s.time}")
        if s.area not in seen:
            raise NetworkError(f"load_step[{k}].area", f"expected the id of an existing area, found unknown id {s.area}")
        if not math.isfinite(s.level):
            raise NetworkError(f"load_step[{k}].level", f"expected a finite number, found {s.level!r}")
        first = steps.setdefault((s.time, s.area), k)
        if first != k:
            raise NetworkError(f"load_step[{k}]", f"expected one load step per sample and area, found a second "
                               f"step of area {s.area} at time {s.time} (load_step[{first}] is the first)")
    if net.mpc.N < 1:
        raise NetworkError("mpc.N", f"expected an integer >= 1, found {net.mpc.N}")
    if len(net.mpc.Q) != STATES_PER_AREA or any(not (q >= 0 and math.isfinite(q)) for q in net.mpc.Q):
        raise NetworkError("mpc.Q", f"expected 4 finite numbers >= 0, found {list(net.mpc.Q)}")
    _check_positive(net.mpc.R, "mpc.R")
    validate_events(net)
    validate_plant_options(net)
