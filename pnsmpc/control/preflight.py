"""What a run will need, checked before it starts: memory, numerics, overloads.

A network can be valid data and still not be runnable: ``Tsim = 1000000000`` needs 22 GiB
of trajectories, ``[mpc] N = 100000`` a condensed QP of terabytes, ``R = 1e-12`` or
``H = 1e-300`` a discretization that overflows, ``level = 1e308`` a load no arithmetic
carries. :func:`check_network` refuses these in milliseconds with a
:class:`~pnsmpc.errors.NetworkError` that names the field (``Tsim``, ``mpc.N``,
``area[2].R``, ``load_step[3].level``), the limit and the value. :func:`overload_notes`
lists the load steps beyond an area's ``u_max``: a legitimate overload experiment that
still runs, stated up front.

Memory estimates (:func:`controller_memory`) count the dominant arrays of what a run
allocates, from their shapes: the closed loop's trajectories, and the controller's, by
formulation. The condensed centralized QP: its Hessian and rows, the QP plugin's copies, the
build's Gram blocks and, for a terminal ellipsoid, the SOCP's dense rows and Clarabel's KKT
factor; the sparse centralized QP: its KKT matrix, copies and LDL' factor, and the cache of
KKT columns; the distributed controllers: each area's local QP, its affine laws and plugin.
They are within a factor 2 of the measured peak RSS (``tests/test_memory.py`` measures three
sizes of each in a child process). The limit is half the machine's physical memory.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass

import numpy as np

from pnsmpc.errors import NetworkError
from pnsmpc.network.events import load_step_notes
from pnsmpc.network.layout import STATES_PER_AREA
from pnsmpc.network.network import Network
from pnsmpc.settings import LAW_CACHE_SIZE, SOFT_VERIFIED_MAX_VARIABLES, THETA_MAX_PLAUSIBLE

__all__ = ["LOAD_LEVEL_MAX", "LOCAL_SHAPES", "MemoryEstimate", "check_memory", "check_network", "check_trajectories",
           "controller_memory", "memory_limit", "network_notes", "overload_notes", "trace_nonfinite",
           "trajectory_bytes"]

LOAD_LEVEL_MAX = 1e6
"""Largest ``|load_step.level|`` [p.u.]: squared deviations over a run stay far from overflow."""

RATE_CHECK = 1e6
"""Areas whose largest rate times Ts exceeds this are discretized alone in the check."""

_GIB = 2.0 ** 30


def memory_limit() -> int:
    """Half the physical memory of this machine [bytes] (the limit of the estimates)."""
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")) // 2


def trajectory_bytes(network: Network) -> int:
    """Estimated memory of one closed loop's trajectories [bytes].

    x, xO (Tsim+1 or Tsim rows of 4M), u, uO, load (Tsim rows of M) and the per-step
    status/path/time (about 3 words per sample), in float64.
    """
    T, n, M = network.Tsim, network.n_states, network.n_areas
    return 8 * ((T + 1) * n + T * n + 3 * T * M + 3 * T)


def _gib(value: float) -> str:
    return f"{value / _GIB:.3g} GiB"


def _limit(limit: int | None) -> tuple[int, str]:
    if limit is None:
        limit = memory_limit()
        return limit, f"the limit is {_gib(limit)}, half the memory"
    return limit, f"the limit is {_gib(limit)}"


def check_trajectories(network: Network, limit: int | None = None) -> None:
    """Refuse a run whose trajectories cannot be held in memory (field ``Tsim``).

    Raises
    ------
    NetworkError
        Naming ``Tsim``, the largest length within ``limit`` (default :func:`memory_limit`)
        and the estimate.
    """
    limit, said = _limit(limit)
    need = trajectory_bytes(network)
    if need > limit:
        per_sample = need / max(network.Tsim, 1)
        raise NetworkError("Tsim", f"expected at most {int(limit // per_sample)} samples for "
                                   f"{network.n_areas} areas (trajectories need about {_gib(need)}, "
                                   f"{said}), found {network.Tsim}")


F8, NNZ, CASADI_NNZ = 8, 12, 16
"""Bytes per float64 entry, per nonzero of a scipy CSC/CSR matrix (value and int32 index) and
per nonzero of a CasADi matrix (value and int64 index)."""

CLARABEL_FACTOR = 12.0
"""Clarabel's copies of P and A, its KKT matrix, equilibration and LDL' factor, in units of
the nonzeros of P and A it is given (calibrated on the ellipsoid SOCP of the condensed QP,
nz = 800, 1600, 2100)."""

LIBRARIES = 20 * 2**20
"""What the first build and solve of a controller load besides its arrays (CasADi's QP plugin,
Clarabel, qdldl): measured 15-25 MB on the smallest problems."""

SPARSE_FILL = (2.7, 7.0)
"""The LDL' factor of the sparse KKT matrix (qdldl, AMD ordering), nonzeros per stage: at
most ``2.7 n^2`` (measured 2.66-2.72 n^2 with the dense A of ``D``, every size); with the
neighbour-only A of ``Dss`` it grows with the horizon as ``7 N M max(1, ln sqrt(M))``
(measured 6-8 for grids of 10-100 areas, N = 10-60) until it reaches that bound."""


@dataclass(frozen=True)
class MemoryEstimate:
    """What building and running one controller allocates, by its dominant arrays [bytes].

    Attributes
    ----------
    path : str
        ``"condensed"`` (centralized, condensed QP), ``"sparse"`` (centralized, sparse
        KKT) or ``"local"`` (one local QP per area, :mod:`pnsmpc.distributed`).
    steady : dict of str to int
        Arrays that live from the build on (the first step's solver instances included).
    transient : dict of str to int
        Arrays of one stage of the build, freed after it (the largest one counts).
    growth : dict of str to int
        What the controller's caches can add during the run, at most (cached affine laws,
        cached KKT columns).
    """

    path: str
    steady: dict[str, int]
    transient: dict[str, int]
    growth: dict[str, int]

    @property
    def build(self) -> int:
        """Peak of the build and first step: the steady arrays plus the largest transient."""
        return sum(self.steady.values()) + max(self.transient.values(), default=0)

    @property
    def total(self) -> int:
        """Peak over a run: :attr:`build` plus :attr:`growth`."""
        return self.build + sum(self.growth.values())


def _condensed(M: int, N: int, ellipsoid: bool) -> MemoryEstimate:
    """:class:`~pnsmpc.control.centralized.CentralizedMpc` on the condensed QP (:mod:`pnsmpc.mpc.condensed`)."""
    n, nz = STATES_PER_AREA * M, N * M
    ng, ne, nth = max(N - 1, 0) * M, 0 if ellipsoid else n, n + M  # angle rows k = 1..N-1
    r = 2 * nz + 2 * ng  # one-sided rows
    steady = {"Hessian H": F8 * nz * nz, "state-bound rows": F8 * ng * (nz + nth),
              "gradient map F, prediction and terminal maps": F8 * nz * (nth + 2 * n),
              "QP plugin's copies of H and the rows (casadi.conic)": CASADI_NNZ * nz * (nz + ng + ne)}
    transient = {"Gram blocks and their sums (build)": F8 * 3 * nz * nz,
                 "unconstrained law: KKT matrix and LU": F8 * 2 * (nz + ne) ** 2}
    if ellipsoid:
        nnz_a = 2 * nz + ng * nz // 2  # bounds, and the angle rows (each on the inputs before its step)
        steady |= {"SOCP: dense one-sided rows and their stacked copy": F8 * 2 * r * nz,
                   "SOCP: upper triangle of H and T'ST": F8 * 2 * nz * nz,
                   "SOCP: Clarabel (sparse P and A, KKT matrix, factor)":
                       int(CLARABEL_FACTOR * NNZ * (nz * nz // 2 + nnz_a))}
    growth = {f"affine laws ({LAW_CACHE_SIZE} cached)": LAW_CACHE_SIZE * F8 * (2 * nz + ne + r) * (nth + 1)}
    soft = nz + ng + ne  # the soft re-solve's variables: z and one slack per state row and equality
    soft_terms = {"soft re-solve: penalty and phase-1 QPs": F8 * 2 * soft * soft,
                  "soft re-solve: DAQP's soft rows, or Clarabel's KKT": CASADI_NNZ * nz * soft}
    (steady if soft <= SOFT_VERIFIED_MAX_VARIABLES else growth).update(soft_terms)  # built at once when small
    return MemoryEstimate("condensed", steady | {"libraries": LIBRARIES}, transient, growth)


def _sparse(network: Network, N: int, dense_A: bool, ellipsoid: bool) -> MemoryEstimate:
    """:class:`~pnsmpc.control.sparse.SparseMpc` (``"schur"``): its KKT matrix and factor."""
    M, n = network.n_areas, network.n_states
    # D: dense A and B; Dss: each area's own 4 x 4 block and B_i, and 4 entries per neighbour's angle
    nnz_AB = n * (n + M) if dense_A else sum(16 + 4 + 4 * len(network.neighbours(i)) for i in range(M))
    nz = N * M + max(N - 1, 0) * n + (n if ellipsoid else 0)
    n_kkt, nnz_C = nz + N * n, N * (nnz_AB + n)
    nnz_K = nz + 2 * nnz_C + (n * n if ellipsoid else 0)
    ceiling = SPARSE_FILL[0] * n * n * N
    nnz_L = ceiling if dense_A else min(ceiling, SPARSE_FILL[1] * N * N * M * max(1.0, math.log(math.sqrt(M))))
    columns = max(64, min(1024, 2**26 // max(n_kkt, 1)))
    steady = {"KKT matrix (CSC, CSR, regularized copy, qdldl's copy)": 4 * NNZ * nnz_K,
              "H, C and C' (CSR)": NNZ * (nz + 2 * nnz_C),
              "LDL' factor": int(NNZ * nnz_L)}
    transient = {"assembly (COO blocks, concatenation)": 2 * 3 * F8 * nnz_K}
    bounded = N * M + max(N - 1, 0) * M  # inputs and angles: a column keeps its entries there too
    growth = {f"cached KKT columns ({columns})": columns * F8 * (n_kkt + bounded)}
    return MemoryEstimate("sparse", steady | {"libraries": LIBRARIES}, transient, growth)


LOCAL_SHAPES = {  # kind: (decision entries, parameter entries) of a local QP, N steps, area of degree d
    "decentralized": lambda N, d: (N, 5 + N),
    "jacobi": lambda N, d: (N, 5 + d * N),
    "admm": lambda N, d: (N + d * (N - 1), 4 + (d + 1) * N),
    "pnp-dempc": lambda N, d: (N, 5),
}
"""The condensed local QP of each area (:func:`pnsmpc.distributed.common.local_problem`;
pnp-dempc's tube QP): its decision (the area's inputs; ADMM: and its copies of the neighbours'
angles) and its parameter (state and load; decentralized: its tie flow held over the horizon;
Jacobi: the neighbours' plans; ADMM: consensus targets and duals). Checked against the built
controllers by ``tests/test_memory.py``."""


def _local(network: Network, N: int, kind: str, zero: bool) -> MemoryEstimate:
    """One :class:`~pnsmpc.mpc.socp.CondensedSolver` per area."""
    ne, r = (STATES_PER_AREA if zero else 0), 4 * N - 2
    steady = transient = growth = 0
    for i in range(network.n_areas):
        ny, npar = LOCAL_SHAPES[kind](N, len(network.neighbours(i)))
        law = F8 * (ny + ne + r) * (npar + 1)
        steady += (F8 * (ny * ny + (ny + 4 * N + 2 * r) * (npar + ny)) + law
                   + CASADI_NNZ * ny * (ny + r // 2 + ne))
        transient = max(transient, F8 * 2 * (ny + ne) ** 2)
        growth += (LAW_CACHE_SIZE - 1) * law
    return MemoryEstimate("local", {"local QPs: data, rows, unconstrained law, QP plugin": steady,
                                    "libraries": LIBRARIES},
                          {"a local law's KKT matrix and LU": transient},
                          {f"local affine laws ({LAW_CACHE_SIZE} per area)": growth})


def controller_memory(network: Network, controller: str = "centralized", discretization: str = "D",
                      mpc: str = "zero", N: int | None = None) -> MemoryEstimate | None:
    """Estimate what building and running a controller of ``network`` allocates.

    Parameters
    ----------
    network : Network
    controller : str
        ``"centralized"`` or a distributed kind (a user's ``"module:factory"``: None, only
        its author knows).
    discretization : {"D", "Dss"}
        The model (its sparsity sets the sparse formulation's factor).
    mpc : {"full", "diag", "zero"}
    N : int, optional
        Horizon; default the network's ``mpc.N``.

    Returns
    -------
    MemoryEstimate or None
        By the dominant arrays' shapes (module docstring); None for another controller.
    """
    from pnsmpc.control.sparse import choose_formulation

    N = network.mpc.N if N is None else int(N)
    ellipsoid = mpc != "zero"
    if controller == "centralized":
        if choose_formulation(network.n_states, N, mpc) == "condensed":
            return _condensed(network.n_areas, N, ellipsoid)
        return _sparse(network, N, discretization == "D", ellipsoid)
    if controller in LOCAL_SHAPES:
        return _local(network, N, controller, not ellipsoid)
    return None


def check_memory(network: Network, controller: str = "centralized", discretization: str = "D",
                 mpc: str = "zero", limit: int | None = None) -> MemoryEstimate | None:
    """Refuse a horizon whose controller cannot be held in memory (field ``mpc.N``).

    The trajectories (:func:`trajectory_bytes`) and the controller's peak over the run
    (:attr:`MemoryEstimate.total` of :func:`controller_memory`) must fit in ``limit``
    (default :func:`memory_limit`).

    Returns
    -------
    MemoryEstimate or None
        The estimate (None for a user's controller).

    Raises
    ------
    NetworkError
        Naming ``mpc.N``, the formulation, the largest horizon within the limit and the estimate.
    """
    limit, said = _limit(limit)
    estimate = controller_memory(network, controller, discretization, mpc)
    base = trajectory_bytes(network)
    if estimate is None or base + estimate.total <= limit:
        return estimate
    N = network.mpc.N
    lo, hi = 0, N  # the largest horizon within the limit, by bisection (the estimate grows with N)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        fits = base + controller_memory(network, controller, discretization, mpc, mid).total <= limit
        lo, hi = (mid, hi) if fits else (lo, mid)
    what = "the centralized controller" if controller == "centralized" else f"controller {controller!r}"
    fits = f"a horizon of at most {lo}" if lo else "a network or limit where some horizon fits (N = 1 does not)"
    raise NetworkError("mpc.N", f"expected {fits} for {what} ({estimate.path} formulation, "
                                f"{discretization}, MPC{mpc}) of {network.n_areas} areas (it needs about "
                                f"{_gib(base + estimate.total)}, {said}), found {N}")


def _check_levels(network: Network) -> None:
    for k, step in enumerate(network.load_steps, start=1):
        if abs(step.level) > LOAD_LEVEL_MAX:
            raise NetworkError(f"load_step[{k}].level",
                               f"expected |level| <= {LOAD_LEVEL_MAX:g} p.u. (larger loads overflow the "
                               f"squared deviations of the run), found {step.level!r}")


def _ties_of(network: Network) -> list[list[tuple[int, object]]]:
    """For each area (state order), its ties as (tie number from 1, tie)."""
    out: list[list[tuple[int, object]]] = [[] for _ in network.areas]
    for k, t in enumerate(network.ties, start=1):
        for end in t.between:
            out[network.area_index(end)].append((k, t))
    return out


def _rates(network: Network, index: int, ties: list | None = None) -> dict[str, float]:
    """Each field's largest rate [1/s] in area ``index``'s dynamics (paper eq. 1-2).

    A rate a/b is charged to the more extreme factor: 1/(R Tg) to the smaller of R and
    Tg, D/(2H) and P_ij/(2H) to H unless D (or the tie's P) exceeds 1/(2H).
    """
    a, tag = network.areas[index], f"area[{index + 1}]"
    with np.errstate(over="ignore", divide="ignore"):
        inv_h, R, Tg = 1.0 / (np.float64(2.0) * a.H), np.float64(a.R), np.float64(a.Tg)
        out = {f"{tag}.H": inv_h, f"{tag}.D": 0.0, f"{tag}.Tt": 1.0 / np.float64(a.Tt),
               f"{tag}.Tg": 1.0 / Tg, f"{tag}.R": 0.0}
        governor = f"{tag}.R" if R < Tg else f"{tag}.Tg"
        out[governor] = max(out[governor], 1.0 / (R * Tg))
        ties = _ties_of(network)[index] if ties is None else ties
        numerators = [(f"{tag}.D", a.D)] + [(f"tie[{k}].P", t.P) for k, t in ties]
        for name, value in numerators:
            field = name if value > inv_h else f"{tag}.H"
            out[field] = max(out.get(field, 0.0), value * inv_h)
    return {k: float(v) for k, v in out.items()}


def _area_discretization_is_finite(cont, index: int, Ts: float) -> bool:
    from pnsmpc.model.discretize import zoh

    n = cont.A.shape[0]
    rows = cont.area_slice(index)
    off = np.ones(n, dtype=bool)
    off[rows] = False
    coupling = cont.A[rows][:, off]
    if not (np.all(np.isfinite(cont.A[rows, rows])) and np.all(np.isfinite(coupling))):
        return False
    # the neighbours' states only (zero columns add nothing): a small expm per area, O(M) in all
    coupling = coupling[:, np.any(coupling != 0.0, axis=0)]
    G = np.hstack([cont.B[rows, index:index + 1], cont.L[rows, index:index + 1], coupling])
    if not np.all(np.isfinite(G)):
        return False
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # an overflow inside expm is a failure here
        try:
            Ad, Gd = zoh(cont.A[rows, rows], G, Ts)
        except (RuntimeWarning, ArithmeticError, ValueError, np.linalg.LinAlgError):
            return False
    return bool(np.all(np.isfinite(Ad)) and np.all(np.isfinite(Gd)))


def _blame(network: Network, index: int) -> NetworkError:
    rates = _rates(network, index)
    field = max(rates, key=lambda k: rates[k])
    a = network.areas[index]
    value = {f"area[{index + 1}].{f}": getattr(a, f) for f in ("H", "D", "Tt", "Tg", "R")}
    value |= {f"tie[{k}].P": t.P for k, t in enumerate(network.ties, start=1)}
    return NetworkError(field, f"expected a value whose rate in area {a.id}'s dynamics stays within what "
                               f"float64 can discretize over Ts = {network.Ts:g} s (the exact "
                               f"discretization of area {a.id} is not finite: rate {rates[field]:.3g} /s), "
                               f"found {value[field]!r}")


def _check_areas(network: Network, every: bool = False) -> None:
    """Discretize, alone, each area with a rate above :data:`RATE_CHECK` (``every``: each
    area) and blame a field if it is not finite. With positive parameters an area's
    dynamics are stable, so moderate rates cannot overflow: the benchmark's and usual
    networks need no expm here, which keeps the check O(M)."""
    from pnsmpc.model.continuous import continuous_model

    ties = _ties_of(network)
    suspects = [i for i in range(network.n_areas)
                if every or not max(_rates(network, i, ties[i]).values()) * network.Ts <= RATE_CHECK]
    if not suspects:
        return
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        cont = continuous_model(network)
    for i in suspects:
        if not _area_discretization_is_finite(cont, i, network.Ts):
            raise _blame(network, i)


def trace_nonfinite(network: Network) -> None:
    """Trace a non-finite discretization back to an area's fields.

    Raises
    ------
    NetworkError
        Always: naming the field (e.g. ``area[2].R``) of the first area whose own exact
        discretization is not finite, or ``area`` if every area alone is finite.
    """
    _check_areas(network, every=True)
    worst = max(((k, v) for i in range(network.n_areas) for k, v in _rates(network, i).items()),
                key=lambda t: t[1])
    raise NetworkError("area", f"expected a finite discretization of the whole network; each area alone "
                               f"is finite, the largest rate is {worst[0]} ({worst[1]:.3g} /s)")


def check_network(network: Network, *, controller: str = "centralized", discretization: str = "D",
                  mpc: str = "zero", limit: int | None = None) -> None:
    """Refuse what cannot run, before any work (one small expm per area: its own states, input,
    load and its neighbours' states).

    Parameters
    ----------
    network : Network
    controller, discretization, mpc
        The controller to be built, whose memory is checked (:func:`check_memory`).
    limit : int, optional
        Memory limit in bytes; default :func:`memory_limit`.

    Raises
    ------
    NetworkError
        Naming the field (``Tsim``, ``mpc.N``, ``load_step[k].level``, ``area[i].R``, ...),
        the limit and the value.
    """
    check_trajectories(network, limit)
    check_memory(network, controller, discretization, mpc, limit)
    _check_levels(network)
    _check_areas(network)


def overload_notes(network: Network) -> list[str]:
    """One line per load step beyond its area's ``u_max`` (the run goes on: an overload test).

    At such a load the equilibrium input u^O = dP_L violates the input bound, so P^N is
    infeasible from then on (status ``infeasible_load``, the soft re-solve's input).
    """
    notes = []
    for k, step in enumerate(network.load_steps, start=1):
        i = network.area_index(step.area)
        u_max = network.areas[i].u_max
        if abs(step.level) > u_max:
            notes.append(f"load_step[{k}].level = {step.level:g} in area {step.area} exceeds "
                         f"area[{i + 1}].u_max = {u_max:g}: from sample {step.time} on the load cannot be "
                         "balanced (steps 'infeasible_load', soft re-solve)")
    return notes


def network_notes(network: Network) -> list[str]:
    """Everything that runs but may not be what was meant, one line each naming the field:
    overloads (:func:`overload_notes`), load steps of areas out of the network at their time
    (:func:`pnsmpc.network.events.load_step_notes`) and a ``theta_max`` above
    :data:`pnsmpc.settings.THETA_MAX_PLAUSIBLE` rad (degrees given by mistake?)."""
    notes = overload_notes(network) + load_step_notes(network)
    for k, area in enumerate(network.areas, start=1):
        if area.theta_max > THETA_MAX_PLAUSIBLE:
            notes.append(f"area[{k}].theta_max = {area.theta_max:g} rad is above the plausible range "
                         f"(0, {THETA_MAX_PLAUSIBLE:.3g}] rad of the linear model (the benchmark's is 0.1 rad; "
                         f"{area.theta_max:g} degrees would be {math.radians(area.theta_max):.3g} rad)")
    return notes
