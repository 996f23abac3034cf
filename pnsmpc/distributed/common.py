"""Pieces shared by the local controllers: an area's blocks and local problem, the step's extras.

The closed loop hands a controller the whole state ``x``; the local controllers take
from it only what area i measures: its own ``x_i``, its load, and (decentralized) its
tie-line flow ``sum_j P_ij (theta_i - theta_j)``. Everything else reaches area i through
the :class:`~pnsmpc.distributed.mailbox.Mailbox`.

Area i's local problem is an :class:`~pnsmpc.mpc.problem.MpcProblem` of the area alone
(its part of the cost and constraints of P^N) whose exogenous input ``W w`` carries what
its neighbours do (:func:`local_problem`), condensed by
:func:`pnsmpc.mpc.condensed.build_condensed`; ``docs/theory/local_problems.md`` says what
``w`` is for each scheme.

``extras["area_times"]`` is each area's compute time in the step, measured as the CPU time
of the thread doing that area's work (:func:`time.thread_time`), so that time the process
spends descheduled on a loaded machine does not count as an area's computation; the
step's ``solve_time`` stays wall-clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from pnsmpc.control.protocol import ControllerSpec, ControlStep
from pnsmpc.distributed.mailbox import Mailbox
from pnsmpc.errors import ModelError
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.model.partitioned import AreaBlocks, PartitionedModel
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.network.layout import STATES_PER_AREA
from pnsmpc.network.network import Network

__all__ = ["check_measurement", "clipped_equilibrium", "distributed_spec", "dss_blocks", "equilibrium_outside",
           "local_problem", "make_mailbox", "same_local_model", "shift", "step_result"]


def distributed_spec(kind: str, network: Network, model: DiscreteModel, design, design_time: float,
                     guarantee: str, design_scope: str) -> ControllerSpec:
    """The :class:`ControllerSpec` of a local controller with block-diagonal terminal ``design`` (or None).

    ``design`` is an ``lmi.TerminalDesign`` of the whole network (its ``S``; the design scope
    is then ``"whole network"``) or a :class:`pnsmpc.mpc.distributed_terminal.DistributedTerminal`
    (``S_i`` by area id, assembled block-diagonally in state order).
    """
    if design is None:
        S = None
    elif isinstance(design.S, dict):
        S = scipy.linalg.block_diag(*(np.asarray(design.S[a], float) for a in network.area_ids))
    else:
        S, design_scope = design.S, "whole network"
    s = network.mpc
    return ControllerSpec(kind=kind, mpc="zero" if design is None else "diag", model=model, N=int(s.N),
                          Q=tuple(float(q) for q in s.Q), R=float(s.R), S=S, guarantee=guarantee,
                          design_scope=design_scope, terminal=design, design_time=float(design_time))


def dss_blocks(model: DiscreteModel, network: Network) -> PartitionedModel:
    """The per-area blocks of a ``Dss`` model of ``network``, checked.

    The model's own :attr:`~pnsmpc.model.discretize.DiscreteModel.partition`, or for a model
    without one the blocks cut from its dense matrices
    (:meth:`~pnsmpc.model.partitioned.PartitionedModel.from_dense`).

    Raises
    ------
    ModelError
        When the model is not Dss, its shapes do not match the network, an area is coupled
        to a non-neighbour or through more than its neighbours' angles, or its areas are
        not the network's.
    """
    if model.scheme != "Dss":
        raise ModelError(f"model.scheme is {model.scheme!r}, expected 'Dss' (with D every area "
                         "is coupled to every other)")
    pm = model.partition
    if pm is None:
        pm = PartitionedModel.from_dense(model.A, model.B, model.L, network.graph, "Dss", model.Ts)
    if pm.area_ids != network.area_ids:
        raise ModelError(f"model.partition has areas {list(pm.area_ids)} but the network has "
                         f"{list(network.area_ids)}")
    if not pm.angle_only():
        raise ModelError("model.partition: an A_ij block depends on a neighbour's states other than its angle")
    for i in range(pm.n_areas):
        ties = tuple(j for j, _ in network.neighbours(i))
        if pm.neighbours(i) != ties:
            raise ModelError(f"model.partition: area {pm.area_ids[i]} is coupled to positions "
                             f"{list(pm.neighbours(i))} but its tie-line neighbours are {list(ties)}")
    return pm


def same_local_model(a: AreaBlocks, ids_a: Sequence[int], b: AreaBlocks, ids_b: Sequence[int]) -> bool:
    """Whether two areas' blocks are equal, bit for bit, their couplings matched by the
    neighbours' ids (``ids_a``, ``ids_b``: the area ids by position of each network)."""
    if a.area_id != b.area_id or not all(np.array_equal(x, y) for x, y in
                                         ((a.A_ii, b.A_ii), (a.B_i, b.B_i), (a.L_i, b.L_i))):
        return False
    ca = {ids_a[j]: Aij for j, Aij in a.A_ij.items()}
    cb = {ids_b[j]: Aij for j, Aij in b.A_ij.items()}
    return ca.keys() == cb.keys() and all(np.array_equal(ca[k], cb[k]) for k in ca)


def local_problem(network: Network, i: int, A: np.ndarray, B: np.ndarray, L: np.ndarray, W: np.ndarray,
                  S: np.ndarray | None = None, level: float = 1.0) -> MpcProblem:
    """Area i's part of P^N with the model ``x(k+1) = A x + B u + L dP_L + W w(k)``.

    The horizon and weights of ``network.mpc``, the area's ``theta_max`` and ``u_max``;
    terminal x(N) = xO when ``S`` is None, else the ellipsoid of ``S`` and ``level``.
    """
    s, area = network.mpc, network.areas[i]
    return MpcProblem.for_power_network(A, np.reshape(B, (STATES_PER_AREA, 1)), np.reshape(L, (STATES_PER_AREA, 1)),
                                        theta_max=area.theta_max, u_max=area.u_max, N=s.N, q_diag=s.Q, r=s.R,
                                        terminal="zero" if S is None else "ellipsoid", S=S, level=level, W=W)


def check_measurement(x: np.ndarray, load: np.ndarray, M: int) -> tuple[np.ndarray, np.ndarray]:
    """``x`` as (M, 4) and ``load`` as (M,), checked before any work."""
    x = np.asarray(x, dtype=float)
    load = np.asarray(load, dtype=float)
    if x.shape != (STATES_PER_AREA * M,):
        raise ModelError(f"x has shape {x.shape} but should be ({STATES_PER_AREA * M},)")
    if load.shape != (M,):
        raise ModelError(f"load has shape {load.shape} but should be ({M},)")
    if not (math.isfinite(x.sum()) and math.isfinite(load.sum())):
        raise ModelError("x and load should be finite")
    return x.reshape(M, STATES_PER_AREA), load


def make_mailbox(network: Network) -> Mailbox:
    """The mailbox of the network's tie-line graph."""
    return Mailbox([[j for j, _ in network.neighbours(i)] for i in range(network.n_areas)])


def shift(traj: np.ndarray) -> np.ndarray:
    """Drop the first entry along the last axis and repeat the last one (warm start)."""
    out = np.empty_like(traj)
    out[..., :-1] = traj[..., 1:]
    out[..., -1] = traj[..., -1]
    return out


def step_result(u: np.ndarray, status: str, t0: float, t1: float, path: str, *, iterations: int,
                mailbox: Mailbox, area_times: np.ndarray, stop: str, extras: dict) -> ControlStep:
    """A :class:`ControlStep` with the extras every distributed controller reports."""
    extras = dict(extras)
    extras.update(iterations=int(iterations), rounds=int(mailbox.rounds),
                  messages=mailbox.messages.copy(), floats=mailbox.floats.copy(),
                  area_times=np.asarray(area_times, dtype=float).copy(), stop=stop)
    return ControlStep(u=u, status=status, solve_time=t1 - t0, path=path, extras=extras)


def equilibrium_outside(load: np.ndarray, u_max: np.ndarray, area_ids) -> str:
    """Why P^N is infeasible for this load (an area's u_i^O = dP_L_i beyond its bound), or "".

    Each area checks its own load against its own bound: no communication.
    """
    bad = np.flatnonzero(np.abs(load) > u_max)
    if not bad.size:
        return ""
    return "equilibrium input u_i^O = dP_L_i outside the input bound in area(s) " + ", ".join(
        f"{area_ids[i]} (|{load[i]:.4g}| > {u_max[i]:.4g})" for i in bad)


def clipped_equilibrium(load_i: float, u_max_i: float) -> float:
    """The equilibrium input u_i^O = dP_L_i clipped to the area's bound (fallback)."""
    return min(max(float(load_i), -u_max_i), u_max_i)
