"""ANDES as the plant of the closed loop: the nonlinear grid behind a :class:`Reduction`.

:class:`AndesPlant` implements :class:`pnsmpc.model.plant.Plant`. It loads the reduced
case again with constant-power loads, disables the case's timed events, initializes
ANDES's time-domain simulation once and then resumes it sample by sample (raising
``TDS.config.tf`` and calling ``TDS.run()`` again: no re-initialization, no output
files, nothing stored in ANDES's time series, ANDES's log kept silent).

Inputs. ``u_i`` (p.u. system base) is split over area i's governors in proportion to
their turbine ratings and written to each governor's auxiliary input ``paux0``. ANDES
works on the system base (it converts every per-unit parameter on input), so ``paux0``
is a system-base quantity, but not the same one for every model: TGOV1 adds ``paux``
before its gain ``1/R`` (``paux0 = R dP``), TGOV1N and IEEEG1 after it (``paux0 = dP``).

Loads. The area's load level ``dP_L_i`` is spread over its ``PQ`` loads in proportion to
their power-flow P and written to ``PQ.Ppf``, the constant-power part of the load in
time-domain simulation (``PQ.config.p2p = 1``, :func:`experiments.andes.case.load_case`;
ANDES's default ``p2z = 1`` makes the loads constant impedances whose P follows ``V^2``,
and ``Ppf`` then has no effect). Reactive power stays constant-impedance (``q2z = 1``).

Measurement (:meth:`AndesPlant.measure`), per area: the centre-of-inertia angle
deviation from t = 0 in the reduction's theta unit (``delta / omega_0``), the COI speed
deviation [p.u.], the sum of the machines' mechanical power deviations and the sum of
the governors' valve position deviations (TGOV1/TGOV1N ``LAG_y``, IEEEG1 ``IAW_y``),
system base.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from experiments.andes.case import andes_messages, disable_events, load_case
from experiments.andes.reduce import Reduction
from pnsmpc.errors import ModelError, PlantError

__all__ = ["DEFAULT_STEP", "AndesPlant", "PlantOutputs"]

DEFAULT_STEP = 1 / 32
_VALVE = {"TGOV1": "LAG_y", "TGOV1N": "LAG_y", "IEEEG1": "IAW_y"}


@dataclass(frozen=True)
class PlantOutputs:
    """What the reports need at one sample (system base powers).

    Attributes
    ----------
    time : float
        Simulation time [s].
    frequency : ndarray, shape (M,)
        Each area's COI frequency deviation [Hz].
    tie_flow : ndarray, shape (n_ties,)
        Flow deviation from its t = 0 value on each tie of the network (in tie order), from
        ``between[0]`` to ``between[1]``, summed over the boundary lines between the two
        areas and measured at their ends in ``between[0]`` [p.u.].
    interchange : ndarray, shape (M,)
        Each area's net export deviation over all its boundary lines, measured at its own
        ends [p.u.].
    ace : ndarray, shape (M,)
        Area control error ``interchange + bias * domega`` [p.u.], with ``bias = 1/R + D``
        of the reduced area (:attr:`AndesPlant.bias`) and ``domega`` the COI speed
        deviation [p.u.].
    """

    time: float
    frequency: np.ndarray
    tie_flow: np.ndarray
    interchange: np.ndarray
    ace: np.ndarray


class AndesPlant:
    """The ANDES time-domain simulation of a reduced case, advanced one sample at a time.

    Parameters
    ----------
    reduction : Reduction
        The reduced case (:func:`experiments.andes.reduce.reduce_case`); its case file is
        loaded again.
    Ts : float, optional
        Sample time [s]; default the reduced network's ``Ts``. A multiple of ``step``.
    tf_max : float, optional
        Longest simulated time [s]; default ``Tsim * Ts`` of the reduced network.
    step : float
        Fixed integration step [s] (``TDS.config.tstep``, trapezoidal method). Steps that
        are powers of two land exactly on integer sample times.

    Attributes
    ----------
    name : str
        ``"andes:<network name>"``.
    Ts, tf_max, step : float
        As given (defaults resolved).
    time : float
        Current simulation time [s].
    bias : ndarray, shape (M,)
        Frequency bias ``1/R + D`` of each reduced area [p.u. power per p.u. speed].

    Raises
    ------
    ModelError
        If ``Ts`` is not a positive multiple of ``step``, or ``tf_max < Ts``.
    AndesCaseError
        If the case no longer loads (:func:`experiments.andes.case.load_case`).
    PlantError
        If ANDES's initialization of the time-domain simulation fails (its message).
    """

    def __init__(self, reduction: Reduction, *, Ts: float | None = None, tf_max: float | None = None,
                 step: float = DEFAULT_STEP) -> None:
        net = reduction.network
        self.Ts = float(net.Ts if Ts is None else Ts)
        self.tf_max = float(net.Tsim * self.Ts if tf_max is None else tf_max)
        ratio = self.Ts / step if step > 0 else 0.0
        if step <= 0 or ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ModelError(f"AndesPlant: expected Ts a positive multiple of the step {step:g} s, "
                             f"found Ts = {self.Ts:g}")
        if self.tf_max < self.Ts:
            raise ModelError(f"AndesPlant: expected tf_max >= Ts = {self.Ts:g} s, found {self.tf_max:g}")
        self.name = f"andes:{net.name}"
        self.step = float(step)
        self.reduction = reduction
        self.time = 0.0
        self.bias = np.array([1 / a.R + a.D for a in net.areas])
        ss = load_case(reduction.path, reduction.addfile, constant_power=True)
        disable_events(ss)
        ss.TDS.config.fixt, ss.TDS.config.tstep, ss.TDS.config.save_every = 1, step, 0
        self._ss = ss
        with andes_messages() as messages:
            try:
                ss.TDS.init()
            except Exception as exc:  # an ANDES model's initialization raises what it raises
                raise PlantError(0.0, f"ANDES could not initialize the time-domain simulation: "
                                      f"{type(exc).__name__}: {exc}") from exc
        if not ss.TDS.initialized or not ss.TDS.test_ok:
            raise PlantError(0.0, f"ANDES could not initialize the time-domain simulation: "
                                  f"{messages[-1] if messages else 'initialization check failed'}")
        self._index()

    def _index(self) -> None:
        """Addresses and maps of the measured and written quantities (after TDS init: final addresses)."""
        ss, red = self._ss, self.reduction
        M = red.network.n_areas
        machines = [(k, m) for k, area in enumerate(red.areas) for m in area.machines]
        governors = [(k, g) for k, area in enumerate(red.areas) for g in area.governors]
        self._delta, self._omega, self._tm = (np.array([_address(ss, m.model, m.idx, var) for _, m in machines])
                                              for var in ("delta", "omega", "tm"))
        self._valve = np.array([_address(ss, g.model, g.idx, _VALVE[g.model]) for _, g in governors])
        self._machine_sum = _membership([k for k, _ in machines], M)
        self._governor_sum = _membership([k for k, _ in governors], M)
        inertia = self._machine_sum * np.array([m.M for _, m in machines])
        self._coi = inertia / inertia.sum(axis=1, keepdims=True)
        self._paux = self._input_maps(governors, M)
        self._ppf_uid, self._ppf0, self._load_map, self._loadless = self._load_maps(M)
        self._lines = _BoundaryFlows(ss, red)
        x, y = ss.dae.x, ss.dae.y
        self._coi0 = self._coi @ x[self._delta]
        self._tm0, self._valve0 = y[self._tm].copy(), x[self._valve].copy()

    def _input_maps(self, governors, M: int) -> list:
        """Per governor model: (``paux0`` array, uids, matrix from u to its ``paux0`` values)."""
        ratings = np.zeros(M)
        for k, g in governors:
            ratings[k] += g.rating
        maps = []
        for model_name in sorted({g.model for _, g in governors}):
            model = getattr(self._ss, model_name)
            rows = [(k, g) for k, g in governors if g.model == model_name]
            gain = np.zeros((len(rows), M))
            for r, (k, g) in enumerate(rows):
                gain[r, k] = g.rating / ratings[k] * g.paux_per_power
            maps.append((model.paux0.v, np.array([model.idx2uid(g.idx) for _, g in rows]), gain))
        return maps

    def _load_maps(self, M: int):
        """``PQ`` uids, their ``Ppf`` at t = 0, the ``(n_loads, M)`` map from load levels to ``Ppf`` changes
        and the mask of the areas without loads."""
        areas = self.reduction.areas
        uid = np.array([self._ss.PQ.idx2uid(idx) for area in areas for idx in area.loads], dtype=int)
        share = [p / area.load if area.load else 0.0 for area in areas for p in area.load_p]
        member = _membership([k for k, area in enumerate(areas) for _ in area.loads], M)
        loadless = np.array([not area.load for area in areas])
        return uid, self._ss.PQ.Ppf.v[uid].copy(), (member * np.array(share)).T, loadless

    def measure(self) -> np.ndarray:
        """The benchmark state ``(dtheta, domega, dPm, dPv)`` of every area, shape ``(4 M,)``."""
        x, y = self._ss.dae.x, self._ss.dae.y
        theta = (self._coi @ x[self._delta] - self._coi0) / self.reduction.omega0
        omega = self._coi @ x[self._omega] - 1.0
        pm = self._machine_sum @ (y[self._tm] - self._tm0)
        pv = self._governor_sum @ (x[self._valve] - self._valve0)
        return np.column_stack([theta, omega, pm, pv]).ravel()

    def advance(self, u: np.ndarray, load: np.ndarray) -> None:
        """Hold ``u`` over one sample with the areas' load levels ``load`` (both shape ``(M,)``, p.u.).

        Raises
        ------
        ModelError
            If ``u`` or ``load`` has another shape or non-finite entries, or a load level is
            asked of an area without loads.
        PlantError
            If ANDES stops before the next sample (its message), or the next sample is
            beyond ``tf_max``.
        """
        M = self.reduction.network.n_areas
        u, load = (_vector(name, value, M) for name, value in (("u", u), ("load", load)))
        if np.any(load[self._loadless] != 0):
            raise ModelError(f"AndesPlant.advance: expected no load level in areas without loads "
                             f"{[a.id for a, none in zip(self.reduction.areas, self._loadless) if none]}, "
                             f"found {load[self._loadless]}")
        t_next = self.time + self.Ts
        if t_next > self.tf_max + 1e-9:
            raise PlantError(self.time, f"expected to advance up to tf_max = {self.tf_max:g} s, "
                                        f"found a sample ending at {t_next:g} s")
        for values, uid, gain in self._paux:
            values[uid] = gain @ u
        self._ss.PQ.Ppf.v[self._ppf_uid] = self._ppf0 + self._load_map @ load
        tds = self._ss.TDS
        tds.config.tf = t_next
        with andes_messages() as messages:
            try:
                ok = tds.run(no_summary=True)
            except Exception as exc:  # a failure inside ANDES's integration
                raise PlantError(float(self._ss.dae.t), f"{type(exc).__name__}: {exc}") from exc
        if not ok or tds.busted:
            raise PlantError(float(self._ss.dae.t), tds.err_msg or (messages[-1] if messages else
                                                                    "ANDES did not reach the end of the sample"))
        self.time = t_next

    def outputs(self) -> PlantOutputs:
        """Frequency, tie flows and area control error at the current sample."""
        x = self._ss.dae.x
        domega = self._coi @ x[self._omega] - 1.0
        ties, interchange = self._lines.deviations(self._ss.dae.y)
        return PlantOutputs(time=self.time, frequency=domega * self.reduction.frequency, tie_flow=ties,
                            interchange=interchange, ace=interchange + self.bias * domega)


class _BoundaryFlows:
    """Active power on the boundary lines, from the bus voltages (ANDES's ``Line`` pi model)."""

    def __init__(self, ss, red: Reduction) -> None:
        line, bus = ss.Line, ss.Bus
        uid = np.array([line.idx2uid(b.idx) for b in red.boundary], dtype=int)
        y12 = 1 / (line.r.v[uid] + 1j * line.x.v[uid])
        ysh = (line.g.v[uid] + 1j * line.b.v[uid]) / 2
        tap = line.tap.v[uid] * np.exp(1j * line.phi.v[uid])
        self._y = np.array([(y12 + line.g1.v[uid] + 1j * line.b1.v[uid] + ysh) / np.abs(tap) ** 2,
                            -y12 / np.conj(tap), -y12 / tap,
                            y12 + line.g2.v[uid] + 1j * line.b2.v[uid] + ysh])
        ends = [bus.idx2uid(b.bus1) for b in red.boundary], [bus.idx2uid(b.bus2) for b in red.boundary]
        self._a = [np.asarray(bus.a.a)[e] for e in ends]
        self._v = [np.asarray(bus.v.a)[e] for e in ends]
        ids = red.network.area_ids
        M, n = len(ids), len(red.boundary)
        self._tie = np.zeros((len(red.network.ties), 2 * n))
        for r, tie in enumerate(red.network.ties):
            for c, b in enumerate(red.boundary):
                if (b.area1, b.area2) == tie.between:
                    self._tie[r, c] = 1.0
                elif (b.area2, b.area1) == tie.between:
                    self._tie[r, n + c] = 1.0
        self._area = np.zeros((M, 2 * n))
        for c, b in enumerate(red.boundary):
            self._area[ids.index(b.area1), c] = 1.0
            self._area[ids.index(b.area2), n + c] = 1.0
        self._p0 = self.flows(ss.dae.y)

    def flows(self, y: np.ndarray) -> np.ndarray:
        """``(P from bus1 into each line, P from bus2 into each line)``, shape ``(2 n,)``."""
        v1 = y[self._v[0]] * np.exp(1j * y[self._a[0]])
        v2 = y[self._v[1]] * np.exp(1j * y[self._a[1]])
        y11, y12, y21, y22 = self._y
        s1 = v1 * np.conj(y11 * v1 + y12 * v2)
        s2 = v2 * np.conj(y21 * v1 + y22 * v2)
        return np.concatenate([s1.real, s2.real])

    def deviations(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tie flow and net export deviations from t = 0 (:class:`PlantOutputs`)."""
        dp = self.flows(y) - self._p0
        return self._tie @ dp, self._area @ dp


def _address(ss, model: str, idx, var: str) -> int:
    """Position of ``model.var`` of device ``idx`` in ANDES's ``dae.x`` or ``dae.y``."""
    instance = getattr(ss, model)
    return int(getattr(instance, var).a[instance.idx2uid(idx)])


def _membership(areas: list[int], M: int) -> np.ndarray:
    """``(M, n)`` matrix with a one in row ``areas[c]`` of each column c."""
    out = np.zeros((M, len(areas)))
    out[areas, np.arange(len(areas))] = 1.0
    return out


def _vector(name: str, value, M: int) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (M,) or not np.all(np.isfinite(array)):
        raise ModelError(f"AndesPlant.advance: expected {name} of shape ({M},) with finite entries, "
                         f"found shape {array.shape}")
    return array
