"""Pieces shared by the local controllers: settings from the network, the step's extras.

The closed loop hands a controller the whole state ``x``; the local controllers take
from it only what area i measures: its own ``x_i``, its load, and (decentralized) its
tie-line flow ``sum_j P_ij (theta_i - theta_j)``. Everything else reaches area i through
the :class:`~pnsmpc.distributed.mailbox.Mailbox`.

``extras["area_times"]`` is each area's compute time in the step, measured as the CPU time
of the thread doing that area's work (:func:`time.thread_time`), so that time the process
spends descheduled on a loaded machine does not count as an area's computation; the
step's ``solve_time`` stays wall-clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from pnsmpc.control.protocol import ControllerSpec, ControlStep
from pnsmpc.distributed.local_qp import LocalModel, LocalSolver, build_local_qp
from pnsmpc.distributed.mailbox import Mailbox
from pnsmpc.errors import ModelError
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.network.layout import STATES_PER_AREA as NX
from pnsmpc.network.network import Network

__all__ = ["LocalSettings", "check_measurement", "clipped_equilibrium", "distributed_spec", "local_settings",
           "make_mailbox", "plain_local_solver", "shift", "step_result"]




@dataclass(frozen=True)
class LocalSettings:
    """What every area's local MPC shares: horizon, weights and each area's bounds."""

    N: int
    q_diag: tuple[float, ...]
    r: float
    theta_max: np.ndarray
    u_max: np.ndarray


def local_settings(network: Network) -> LocalSettings:
    """Horizon and weights from ``network.mpc``, bounds from the areas."""
    s = network.mpc
    return LocalSettings(N=int(s.N), q_diag=tuple(float(q) for q in s.Q), r=float(s.R),
                         theta_max=network.theta_max.astype(float), u_max=network.u_max.astype(float))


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


def check_measurement(x: np.ndarray, load: np.ndarray, M: int) -> tuple[np.ndarray, np.ndarray]:
    """``x`` as (M, 4) and ``load`` as (M,), checked before any work."""
    x = np.asarray(x, dtype=float)
    load = np.asarray(load, dtype=float)
    if x.shape != (NX * M,):
        raise ModelError(f"x has shape {x.shape} but should be ({NX * M},)")
    if load.shape != (M,):
        raise ModelError(f"load has shape {load.shape} but should be ({M},)")
    if not (math.isfinite(x.sum()) and math.isfinite(load.sum())):
        raise ModelError("x and load should be finite")
    return x.reshape(M, NX), load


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


def plain_local_solver(model: LocalModel, settings: LocalSettings, i: int, Wp_ext: np.ndarray, n_ext: int,
                       S: np.ndarray | None, tol: float) -> LocalSolver:
    """Verified solver of area i's local MPC with inputs only as decisions (``y = u_i``).

    ``p = (x_i(0), dP_L_i, ext)`` with ``n_ext`` exogenous entries; the stacked exogenous
    inputs are ``w = Wp_ext @ ext``. Terminal "zero" when ``S`` is None, else the terminal
    weight ``S`` (the ellipsoid level is the caller's).
    """
    N = settings.N
    Wp = np.zeros((Wp_ext.shape[0], 5 + n_ext))
    Wp[:, 5:] = Wp_ext
    qp = build_local_qp(model, N=N, q_diag=settings.q_diag, r=settings.r,
                        theta_max=settings.theta_max[i], u_max=settings.u_max[i],
                        Wy=np.zeros((Wp_ext.shape[0], N)), Wp=Wp,
                        terminal="zero" if S is None else "ellipsoid", S=S)
    return LocalSolver(qp, tol=tol)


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
