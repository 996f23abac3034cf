"""Reduction of an ANDES case to the benchmark's multi-area model (one area per ANDES area).

:func:`reduce_case` loads a case, solves its power flow and returns a :class:`Reduction`:
the pnsmpc :class:`~pnsmpc.Network` (one area per distinct ``Bus.area``, area ids = ANDES
area ids) and what it was built from (members of each area with their ANDES idx, the
power-flow point, the synchronizing coefficients).

Units. Powers are p.u. of the system base ``ss.config.mva`` (ANDES stores every device
parameter on that base); the speed deviation ``domega`` is in p.u. of the nominal speed
``omega_0 = 2 pi f_n``, as ANDES's ``omega``; the angle ``theta`` is the rotor angle
divided by ``omega_0`` (seconds), ``theta = delta / omega_0``, so that ``dtheta' =
domega`` holds as in the benchmark (ANDES: ``delta' = omega_0 (omega - 1)``). With these
units the swing equation ``2 H domega' = dPm - dPe - D domega`` is ANDES's own (``M =
2 H``), and a tie carrying ``S (ddelta_i - ddelta_j)`` has ``P_ij = omega_0 S``.

Aggregation of an area (its machines g and governors k on the system base):

* ``H = sum_g M_g / 2``, every machine (with or without a governor): the inertia of the
  area's centre of inertia, the machines swinging together (Kundur, *Power System
  Stability and Control*, sec. 11.1, units of an area on a common base; Saadat, *Power
  System Analysis*, ch. 12, load frequency control).
* ``D = sum_g D_g + sum_k Dt_k``: the machines' damping (ANDES's swing equation
  ``M omega' = tm - te - D (omega - 1)``, GENCLS/GENROU docs) and the TGOV1 turbine
  damping ``Dt`` (``tm = LL_y - Dt (omega - 1)``). ANDES's ``PQ`` loads do not depend on
  frequency, so no load damping is added.
* ``1/R = sum_k 1/R_k``: the composite droop of governors in parallel (Kundur sec. 11.1,
  the composite regulating characteristic; Saadat ch. 12). ``1/R_k`` is ``1/R`` of
  TGOV1/TGOV1N and ``K`` of IEEEG1, converted by ANDES to the system base (so the sum is
  rating-weighted: ``1/R_k = (S_k / S_b) / R_k,machine``).
* ``Tg``, ``Tt``: fitted (:func:`experiments.andes.governor.fit_cascade`) so that the
  benchmark cascade ``1 / ((1 + s Tg)(1 + s Tt))`` with the area's ``H``, ``D``, ``R``
  reproduces the area's isolated primary frequency response computed with each
  governor's own linearized transfer function (TGOV1/TGOV1N valve lag and reheat
  lead-lag; IEEEG1 speed lead-lag, servo and turbine stages), from the gain-weighted
  first moments (the area's system frequency response, after Anderson & Mirheydar,
  IEEE Trans. Power Systems 5(3), 1990, fitted by least squares). The residual of the
  fit is ``AreaMembers.cascade.residual`` (14.5 % on Kundur's reheat units, whose
  immediate share a cascade of lags cannot give; 3-7 % on IEEE 39).
* ``u_max = sum_k max(P_max,k - P0_k, 0)``: the governors' headroom, ``P_max`` being the
  valve limit (``VMAX``; IEEEG1 ``PMAX``) capped by the turbine rating ``S_k / S_b`` and
  ``P0`` the machines' mechanical power at the power flow. A unit dispatched above its
  rating is an equivalent of a larger plant (NPCC's external areas): its valve limit
  alone applies. Kundur's ``VMAX = 33`` p.u. makes the rating the limit there.
* ``theta_max = angle_max / omega_0``: a COI angle excursion of ``angle_max`` radians
  (default pi/6, 30 degrees: a plausible bound on an area's angle excursion, well inside
  the 90 degrees of a tie's steady-state limit) in the theta unit.
* Ties: one per pair of areas joined by a branch, ``P_ij = omega_0 (S_ij + S_ji) / 2``
  with ``S`` the synchronizing coefficients between the areas' machines
  (:mod:`experiments.andes.synchronizing`: loads as admittances, machines behind
  ``x'_d``, Kron reduction). Coupling between areas with no branch between them is
  dropped; its share is ``Reduction.dropped_coupling_share``.

Exciters and stabilizers are not represented (:mod:`experiments.andes.case`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from kvxopt import matrix

from experiments.andes.case import GOVERNOR_MODELS, MACHINE_MODELS, load_case, resolve_case
from experiments.andes.errors import AndesCaseError
from experiments.andes.governor import CascadeFit, fit_cascade, ieeeg1_response, tgov1_response
from experiments.andes.synchronizing import (
    area_coupling,
    internal_voltages,
    kron_reduce,
    synchronizing_coefficients,
    unlinked_share,
)
from pnsmpc.errors import NetworkError
from pnsmpc.network.network import Area, Network, TieLine

__all__ = [
    "ANGLE_MAX",
    "AreaMembers",
    "BoundaryBranch",
    "GovernorData",
    "MachineData",
    "Reduction",
    "reduce_case",
]

ANGLE_MAX = math.pi / 6


@dataclass(frozen=True)
class MachineData:
    """One synchronous machine (system base).

    Attributes
    ----------
    model, idx : str, object
        ANDES model (``GENROU``/``GENCLS``) and idx.
    bus : object
        Idx of its bus.
    rating : float
        ``Sn`` [MVA].
    M, D : float
        ``2 H`` [s] and damping [p.u.], system base.
    impedance : complex
        ``r_a + j x'_d`` [p.u.], system base.
    p0 : float
        Mechanical power at the power flow [p.u.] (electrical power plus armature loss).
    emf : complex
        Internal voltage behind ``impedance`` at the power flow [p.u.].
    """

    model: str
    idx: object
    bus: object
    rating: float
    M: float
    D: float
    impedance: complex
    p0: float
    emf: complex


@dataclass(frozen=True)
class GovernorData:
    """One turbine governor and its benchmark equivalent (system base).

    Attributes
    ----------
    model, idx : str, object
        ANDES model (``TGOV1``/``TGOV1N``/``IEEEG1``) and idx.
    machines : tuple
        Idx of the machine(s) it drives (IEEEG1: ``syn`` and the optional ``syn2``).
    rating : float
        Turbine rating ``Sn`` [MVA] (``Tn``, else the machines').
    gain : float
        ``1/R`` [p.u. power per p.u. speed].
    response : tuple of (tuple, tuple)
        ``(num, den)`` of its linearized speed-to-power response ``G(s)``, ``G(0) = 1``
        (:mod:`experiments.andes.governor`).
    valve : float
        Valve time constant [s] (TGOV1/TGOV1N ``T1``, IEEEG1 ``T3``).
    Dt : float
        Turbine damping [p.u.] (TGOV1/TGOV1N ``Dt``; zero for IEEEG1).
    headroom : float
        ``max(P_max - P0, 0)`` [p.u.] (zero for a valve already at its limit).
    paux_per_power : float
        ``paux0`` that raises the valve position by one p.u. of power in steady state:
        ``R`` for TGOV1 (its ``paux`` is added before the gain ``1/R``), 1 for TGOV1N
        and IEEEG1 (added after it).
    """

    model: str
    idx: object
    machines: tuple
    rating: float
    gain: float
    response: tuple
    valve: float
    Dt: float
    headroom: float
    paux_per_power: float


@dataclass(frozen=True)
class AreaMembers:
    """The ANDES devices of one area.

    Attributes
    ----------
    id : int
        ANDES area id (= the pnsmpc area id).
    buses : tuple
        Bus idx.
    machines : tuple of MachineData
    governors : tuple of GovernorData
    loads : tuple
        ``PQ`` idx.
    load_p : tuple of float
        Active power of each load at the power flow [p.u.].
    cascade : CascadeFit
        The fitted ``Tg``, ``Tt`` and the fit's residual.
    """

    id: int
    buses: tuple
    machines: tuple[MachineData, ...]
    governors: tuple[GovernorData, ...]
    loads: tuple
    load_p: tuple[float, ...]
    cascade: CascadeFit

    @property
    def load(self) -> float:
        """The area's load at the power flow [p.u.]."""
        return float(sum(self.load_p))


@dataclass(frozen=True)
class BoundaryBranch:
    """A ``Line`` between buses of two areas (the tie flow is measured on it).

    Attributes
    ----------
    idx : object
        ANDES ``Line`` idx.
    bus1, bus2 : object
        Its from and to buses.
    area1, area2 : int
        Their areas.
    """

    idx: object
    bus1: object
    bus2: object
    area1: int
    area2: int


@dataclass(frozen=True, eq=False)
class Reduction:
    """An ANDES case reduced to the benchmark model, with what it was built from.

    Attributes
    ----------
    network : Network
        The benchmark network (areas in ascending ANDES area id).
    case : str
        The case as given; ``path`` the file read, ``addfile`` its dynamic data or None.
    path : str
    addfile : str or None
    base_mva : float
        System base ``S_b`` [MVA].
    frequency : float
        Nominal frequency ``f_n`` [Hz] (``omega_0 = 2 pi f_n``).
    areas : tuple of AreaMembers
        In the network's area order.
    boundary : tuple of BoundaryBranch
        Every in-service line between two areas.
    bus_idx : tuple
        Bus idx, in ANDES's bus order.
    bus_voltage : complex ndarray, shape (nb,)
        The power-flow point: bus voltages [p.u.].
    machine_idx : tuple of (str, object)
        ``(model, idx)`` of the in-service machines, the order of ``synchronizing``.
    synchronizing : ndarray, shape (n, n)
        Machine synchronizing coefficients ``K`` [p.u./rad].
    area_synchronizing : ndarray, shape (M, M)
        ``S[i, j] = sum_{g in i, h in j} K[g, h]`` [p.u./rad], not symmetrized.
    dropped_coupling_share : float
        ``sum |S_ij + S_ji|`` over pairs of areas with no branch between them, divided by
        that sum over all pairs: the share of the coupling the tie list leaves out.
    """

    network: Network
    case: str
    path: str
    addfile: str | None
    base_mva: float
    frequency: float
    areas: tuple[AreaMembers, ...]
    boundary: tuple[BoundaryBranch, ...]
    bus_idx: tuple
    bus_voltage: np.ndarray
    machine_idx: tuple
    synchronizing: np.ndarray
    area_synchronizing: np.ndarray
    dropped_coupling_share: float

    @property
    def omega0(self) -> float:
        """Nominal angular speed ``2 pi f_n`` [rad/s]."""
        return 2 * math.pi * self.frequency


def reduce_case(case: str | Path, addfile: str | Path | None = None, *, Ts: float = 1.0, Tsim: int = 100,
                angle_max: float = ANGLE_MAX, name: str | None = None) -> Reduction:
    """Reduce an ANDES case to the benchmark's multi-area model.

    Parameters
    ----------
    case : str or path
        A case file or the name of a case bundled with ANDES (``kundur/kundur_full.xlsx``).
    addfile : str or path, optional
        Dynamic data (``.dyr``) of a PSS/E ``.raw`` case.
    Ts : float
        Sampling time of the network [s].
    Tsim : int
        Simulation length of the network [samples].
    angle_max : float
        COI angle excursion [rad] that sets ``theta_max = angle_max / omega_0``.
    name : str, optional
        Network name; default the case file's stem.

    Returns
    -------
    Reduction

    Raises
    ------
    pnsmpc.errors.NetworkError
        For a non-positive ``Ts`` or ``angle_max`` or a ``Tsim`` below 1 (before loading).
    AndesCaseError
        A case that does not load or solve; buses without an area or a single area; an
        area without a governor or without headroom; machines of different nominal
        frequencies; a non-positive tie coefficient.
    UnsupportedDeviceError
        A device the reduction does not represent (:func:`experiments.andes.case.check_devices`).
    """
    _check_settings(Ts, Tsim, angle_max)
    ss = load_case(case, addfile)
    label = str(case)
    area_of_bus = _bus_areas(ss, label)
    area_ids = tuple(sorted(set(area_of_bus.values())))
    v_bus = ss.Bus.v.v * np.exp(1j * ss.Bus.a.v)
    bus_pos = {b: k for k, b in enumerate(ss.Bus.idx.v)}
    machines = _machines(ss, v_bus, bus_pos)
    frequency = _frequency(ss, label)
    governors = _governors(ss, {m.idx: m for m in machines}, area_of_bus, label)
    loads = _loads(ss, v_bus, bus_pos)
    k = _synchronizing(ss, machines, loads, bus_pos)
    s = area_coupling(k, np.array([area_of_bus[m.bus] for m in machines]), area_ids)
    boundary = _boundary(ss, area_of_bus)
    members = tuple(_members(a, area_of_bus, machines, governors, loads, v_bus, bus_pos, label) for a in area_ids)
    omega0 = 2 * math.pi * frequency
    linked = sorted({tuple(sorted((b.area1, b.area2))) for b in boundary})
    path = resolve_case(case)
    network = _network(name or path.stem, tuple(_area(m, omega0, angle_max, label) for m in members),
                       tuple(_tie(s, area_ids, pair, omega0, label) for pair in linked), Ts, Tsim, label)
    return Reduction(network=network, case=label, path=str(path),
                     addfile=None if addfile is None else str(addfile), base_mva=float(ss.config.mva),
                     frequency=frequency, areas=members, boundary=boundary, bus_idx=tuple(ss.Bus.idx.v),
                     bus_voltage=v_bus, machine_idx=tuple((m.model, m.idx) for m in machines), synchronizing=k,
                     area_synchronizing=s, dropped_coupling_share=unlinked_share(s, area_ids, linked))


def _check_settings(Ts: float, Tsim: int, angle_max: float) -> None:
    for name, value in (("Ts", Ts), ("angle_max", angle_max)):
        if not (math.isfinite(value) and value > 0):
            raise NetworkError(name, f"expected a finite number > 0, found {value!r}")
    if not (isinstance(Tsim, int) and Tsim >= 1):
        raise NetworkError("Tsim", f"expected an integer >= 1, found {Tsim!r}")


def _synchronizing(ss, machines, loads: dict, bus_pos: dict) -> np.ndarray:
    """Machine synchronizing coefficients: loads as admittances, machines behind x'_d, Kron-reduced."""
    y_bus = np.array(matrix(ss.build_ybus()))
    np.add.at(y_bus, ([bus_pos[b] for b, _ in loads.values()],) * 2, [y for _, y in loads.values()])
    y_red = kron_reduce(y_bus, np.array([bus_pos[m.bus] for m in machines]),
                        1 / np.array([m.impedance for m in machines]))
    return synchronizing_coefficients(y_red, np.array([m.emf for m in machines]))


def _bus_areas(ss, label: str) -> dict:
    areas = dict(zip(ss.Bus.idx.v, ss.Bus.area.v))
    missing = [b for b, a in areas.items() if a is None or _is_nan(a)]
    if missing:
        raise AndesCaseError(label, f"expected an area (Bus.area) on every bus, found none on bus {missing[0]!r} "
                                    f"and {len(missing) - 1} more")
    areas = {b: int(a) for b, a in areas.items()}
    if len(set(areas.values())) < 2:
        raise AndesCaseError(label, f"expected at least two areas (Bus.area), found {sorted(set(areas.values()))}")
    return areas


def _online(model) -> np.ndarray:
    return np.flatnonzero(np.asarray(model.u.v) == 1)


def _machines(ss, v_bus: np.ndarray, bus_pos: dict) -> list[MachineData]:
    out = []
    for name in MACHINE_MODELS:
        model = getattr(ss, name)
        for i in _online(model):
            gen = model.gen.v[i]
            s = complex(ss.StaticGen.get(src="p", idx=gen, attr="v") * model.gammap.v[i],
                        ss.StaticGen.get(src="q", idx=gen, attr="v") * model.gammaq.v[i])
            v = v_bus[bus_pos[model.bus.v[i]]]
            z = complex(model.ra.v[i], model.xd1.v[i])
            current = np.conj(s / v)
            out.append(MachineData(model=name, idx=model.idx.v[i], bus=model.bus.v[i], rating=float(model.Sn.v[i]),
                                   M=float(model.M.v[i]), D=float(model.D.v[i]), impedance=z,
                                   p0=float(s.real + z.real * abs(current) ** 2),
                                   emf=complex(internal_voltages(np.array([v]), np.array([s]), np.array([z]))[0])))
    return out


def _frequency(ss, label: str) -> float:
    values = {float(getattr(ss, name).fn.v[i]) for name in MACHINE_MODELS for i in _online(getattr(ss, name))}
    if len(values) != 1:
        raise AndesCaseError(label, f"expected machines of one nominal frequency, found {sorted(values)} Hz")
    return values.pop()


def _governors(ss, machines: dict, area_of_bus: dict, label: str) -> list[GovernorData]:
    out = []
    for name in GOVERNOR_MODELS:
        model = getattr(ss, name)
        for i in _online(model):
            syn = [model.syn.v[i]]
            if name == "IEEEG1" and model.syn2.v[i] is not None and not _is_nan(model.syn2.v[i]):
                syn.append(model.syn2.v[i])
            drive = [machines.get(g) for g in syn]
            if any(m is None for m in drive):
                raise AndesCaseError(label, f"expected {name} {model.idx.v[i]!r} to drive in-service machines, "
                                            f"found {syn}")
            if len({area_of_bus[m.bus] for m in drive}) > 1:
                raise AndesCaseError(label, f"expected {name} {model.idx.v[i]!r} to drive machines of one area, "
                                            f"found machines {syn} in areas {[area_of_bus[m.bus] for m in drive]}")
            out.append(_governor(ss, name, i, tuple(syn), sum(m.p0 for m in drive)))
    return out


def _is_nan(value) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _governor(ss, name: str, i: int, syn: tuple, p0: float) -> GovernorData:
    model = getattr(ss, name)
    rating = float(model.Sn.v[i])
    cap = rating / ss.config.mva
    T = {f"T{n}": float(getattr(model, f"T{n}").v[i]) for n in range(1, 8) if hasattr(model, f"T{n}")}
    if name in ("TGOV1", "TGOV1N"):
        R = float(model.R.v[i])
        return GovernorData(model=name, idx=model.idx.v[i], machines=syn, rating=rating, gain=1 / R,
                            response=tgov1_response(T["T1"], T["T2"], T["T3"]), valve=T["T1"],
                            Dt=float(model.Dt.v[i]), headroom=_headroom(float(model.VMAX.v[i]), cap, p0),
                            paux_per_power=R if name == "TGOV1" else 1.0)
    K = np.array([getattr(model, f"K{n}").v[i] for n in range(1, 9)], float)
    return GovernorData(model=name, idx=model.idx.v[i], machines=syn, rating=rating, gain=float(model.K.v[i]),
                        response=ieeeg1_response(T, K), valve=T["T3"], Dt=0.0,
                        headroom=_headroom(float(model.PMAX.v[i]), cap, p0), paux_per_power=1.0)


def _headroom(limit: float, rating: float, p0: float) -> float:
    """``max(P_max - P0, 0)`` with ``P_max`` the valve limit capped by the rating, unless the unit already
    runs above its rating (an equivalent machine, whose rating is not its capacity)."""
    p_max = limit if p0 >= rating else min(limit, rating)
    return max(p_max - p0, 0.0)


def _loads(ss, v_bus: np.ndarray, bus_pos: dict) -> dict:
    """``{PQ idx: (bus, equivalent admittance)}`` at the power flow (``pq2z`` limits applied)."""
    pq = ss.PQ
    out = {}
    for i in _online(pq):
        v = abs(v_bus[bus_pos[pq.bus.v[i]]])
        if pq.config.pq2z:
            v = min(max(v, pq.vmin.v[i]), pq.vmax.v[i])
        out[pq.idx.v[i]] = (pq.bus.v[i], complex(pq.p0.v[i], -pq.q0.v[i]) / v ** 2)
    return out


def _boundary(ss, area_of_bus: dict) -> tuple[BoundaryBranch, ...]:
    line = ss.Line
    return tuple(BoundaryBranch(idx=line.idx.v[i], bus1=line.bus1.v[i], bus2=line.bus2.v[i],
                                area1=area_of_bus[line.bus1.v[i]], area2=area_of_bus[line.bus2.v[i]])
                 for i in _online(line) if area_of_bus[line.bus1.v[i]] != area_of_bus[line.bus2.v[i]])


def _members(area: int, area_of_bus: dict, machines, governors, loads, v_bus, bus_pos, label: str) -> AreaMembers:
    mine = tuple(m for m in machines if area_of_bus[m.bus] == area)
    names = {m.idx for m in mine}
    drives = tuple(g for g in governors if g.machines[0] in names)
    if not drives:
        raise AndesCaseError(label, f"area {area}: expected at least one governor ({'/'.join(GOVERNOR_MODELS)}), "
                                    f"found none on its {len(mine)} machines")
    load_idx = tuple(idx for idx, (bus, _) in loads.items() if area_of_bus[bus] == area)
    cascade = fit_cascade(sum(m.M for m in mine) / 2, _damping(mine, drives), [g.gain for g in drives],
                          [g.response for g in drives], [g.valve for g in drives])
    return AreaMembers(id=area, buses=tuple(b for b, a in area_of_bus.items() if a == area), machines=mine,
                       governors=drives, loads=load_idx,
                       load_p=tuple(float(loads[idx][1].real * abs(v_bus[bus_pos[loads[idx][0]]]) ** 2)
                                    for idx in load_idx), cascade=cascade)


def _damping(machines, governors) -> float:
    return float(sum(m.D for m in machines) + sum(g.Dt for g in governors))


def _area(m: AreaMembers, omega0: float, angle_max: float, label: str) -> Area:
    headroom = float(sum(g.headroom for g in m.governors))
    if headroom <= 0:
        raise AndesCaseError(label, f"area {m.id}: expected governor headroom > 0, found none (the valve limits "
                                    f"or ratings of its {len(m.governors)} governors are at or below the dispatch)")
    return Area(id=m.id, H=float(sum(g.M for g in m.machines) / 2),
                R=float(1 / sum(g.gain for g in m.governors)), D=_damping(m.machines, m.governors),
                Tt=m.cascade.Tt, Tg=m.cascade.Tg, u_max=headroom, theta_max=angle_max / omega0)


def _tie(s: np.ndarray, area_ids: tuple, pair: tuple, omega0: float, label: str) -> TieLine:
    i, j = area_ids.index(pair[0]), area_ids.index(pair[1])
    mean = (s[i, j] + s[j, i]) / 2
    if mean <= 0:
        raise AndesCaseError(label, f"areas {pair}: expected a positive synchronizing coefficient, found {mean:g}")
    return TieLine(between=pair, P=float(omega0 * mean))


def _network(name: str, areas, ties, Ts: float, Tsim: int, label: str) -> Network:
    try:
        return Network(name=name, areas=areas, ties=ties, Ts=Ts, Tsim=Tsim)
    except NetworkError as exc:
        raise AndesCaseError(label, f"expected a valid reduced network, found {exc}") from exc
