"""What a run will need, checked before it starts: memory, numerics, overloads.

A network can be valid data and still not be runnable: ``Tsim = 1000000000`` needs 22 GiB
of trajectories, ``[mpc] N = 100000`` a condensed QP of terabytes, ``R = 1e-12`` or
``H = 1e-300`` a discretization that overflows, ``level = 1e308`` a load no arithmetic
carries. :func:`check_network` refuses these in milliseconds with a
:class:`~pnsmpc.errors.NetworkError` that names the field (``Tsim``, ``mpc.N``,
``area[2].R``, ``load_step[3].level``), the limit and the value. :func:`overload_notes`
lists the load steps beyond an area's ``u_max``: a legitimate overload experiment that
still runs, stated up front.

Memory estimates count the float64 arrays that are proportional to the problem size
(the closed loop's trajectories; the condensed QP's Hessian, constraint rows,
prediction blocks and one KKT matrix); they are estimates of the dominant terms, and the
limit is half the machine's physical memory.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from pnsmpc.errors import NetworkError
from pnsmpc.network.layout import STATES_PER_AREA
from pnsmpc.network.network import Network

__all__ = ["LOAD_LEVEL_MAX", "check_centralized", "check_network", "check_trajectories", "condensed_qp_bytes",
           "memory_limit", "overload_notes", "trace_nonfinite", "trajectory_bytes"]

LOAD_LEVEL_MAX = 1e6
"""Largest |load_step.level| [p.u.]: squared deviations over a run stay far from overflow."""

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


def condensed_qp_bytes(n_areas: int, N: int) -> int:
    """Estimated memory of building the centralized condensed QP [bytes].

    With nz = N M inputs: the Hessian and the Gram blocks (2 nz^2), the angle-bound rows
    (2 (N-1) M x nz), one KKT matrix of the active-set map ((nz + M N)^2 at most, taken
    as 2 nz^2), the prediction blocks ((N+1) n (n + M)), in float64.
    """
    n, nz = STATES_PER_AREA * n_areas, N * n_areas
    return 8 * (4 * nz * nz + 2 * max(N - 1, 0) * n_areas * nz + (N + 1) * n * (n + n_areas))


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


def check_centralized(network: Network, limit: int | None = None) -> None:
    """Refuse a horizon whose condensed QP cannot be held in memory (field ``mpc.N``).

    Parameters
    ----------
    network : Network
    limit : int, optional
        Bytes; default :func:`memory_limit`.

    Raises
    ------
    NetworkError
        Naming ``mpc.N``, the largest horizon within the limit and the estimate.
    """
    limit, said = _limit(limit)
    M, N = network.n_areas, network.mpc.N
    need = condensed_qp_bytes(M, N)
    if need > limit:
        n_max = N
        while n_max > 1 and condensed_qp_bytes(M, n_max) > limit:
            n_max = max(1, int(n_max * math.sqrt(limit / condensed_qp_bytes(M, n_max))) - 1)
        while condensed_qp_bytes(M, n_max + 1) <= limit:
            n_max += 1
        raise NetworkError("mpc.N", f"expected a horizon of at most {n_max} for the centralized "
                                    f"condensed QP of {M} areas (it needs about {_gib(need)}, {said}), "
                                    f"found {N}")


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


def check_network(network: Network, *, centralized: bool = True, limit: int | None = None) -> None:
    """Refuse what cannot run, before any work (one small expm per area: its own states, input,
    load and its neighbours' states).

    Parameters
    ----------
    network : Network
    centralized : bool
        Also check the centralized condensed QP's memory (:func:`check_centralized`).
    limit : int, optional
        Memory limit in bytes; default :func:`memory_limit`.

    Raises
    ------
    NetworkError
        Naming the field (``Tsim``, ``mpc.N``, ``load_step[k].level``, ``area[i].R``, ...),
        the limit and the value.
    """
    check_trajectories(network, limit)
    if centralized:
        check_centralized(network, limit)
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
