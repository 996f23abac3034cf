"""Decentralized MPC: each area predicts with its own model only; no communication.

Area i measures its own state ``x_i``, its load and its tie-line flow
``f_i = sum_j P_ij (theta_i - theta_j)`` (as real AGC does). Its MPC predicts with its own
model and holds ``f_i`` at the measured value over the horizon
(:func:`pnsmpc.distributed.partition.decentralized_area_model`, the exact zero-order hold
with the flow as a held input); cost and constraints are area i's part of P^N
(:mod:`pnsmpc.distributed.local_qp`). Terminal ``zero`` (x_i(N) = x_i^O) or ``diag`` (the
area's block S_i of the certified MPCdiag design as terminal weight, local ellipsoid of
level 1/M). The closed loop has no stability guarantee (the flow does change).

Status ``"optimal"``: every area's LOCAL QP was solved and verified (it is not P^N);
otherwise ``"solver_failed"`` and an area without a verified plan applies its equilibrium
input clipped to its bounds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pnsmpc.distributed.common import (
    check_measurement,
    clipped_equilibrium,
    distributed_spec,
    equilibrium_outside,
    local_settings,
    make_mailbox,
    plain_local_solver,
    step_result,
)
from pnsmpc.distributed.local_qp import LocalModel
from pnsmpc.distributed.partition import decentralized_area_model
from pnsmpc.errors import ControllerConfigError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.network.layout import STATES_PER_AREA as NX
from pnsmpc.network.network import Network

__all__ = ["DecentralizedOptions", "DecentralizedArea", "DecentralizedMpc"]


@dataclass(frozen=True)
class DecentralizedOptions:
    """Settings of :class:`DecentralizedMpc`: ``tol``, the verification tolerance."""

    tol: float = 1e-8

    def __post_init__(self) -> None:
        if not (isinstance(self.tol, (int, float)) and np.isfinite(self.tol) and self.tol > 0):
            raise ControllerConfigError(f"options.tol: expected a finite number > 0, found {self.tol!r}")


class DecentralizedArea:
    """Area i's local MPC on its own model with the tie-line flow held."""

    def __init__(self, network: Network, i: int, tol: float, S: np.ndarray | None, level: float) -> None:
        self.index = i
        settings = local_settings(network)
        A, b, l, g = decentralized_area_model(continuous_model(network), network, i, network.Ts)
        self.ties = network.neighbours(i)
        self.S, self.level = S, level
        self.u_max = settings.u_max[i]
        self.solver = plain_local_solver(LocalModel(A=A, b=b, l=l, E=g[:, None]), settings, i,
                                         np.ones((settings.N, 1)), 1, S, tol)
        self.p = np.zeros(6)

    def measured_flow(self, xs: np.ndarray) -> float:
        """``f_i = sum_j P_ij (theta_i - theta_j)`` (a local measurement)."""
        return float(sum(P * (xs[self.index, 0] - xs[j, 0]) for j, P in self.ties))

    def control(self, x_i: np.ndarray, load_i: float, flow: float) -> tuple[bool, float]:
        self.p[:NX], self.p[NX], self.p[5] = x_i, load_i, flow
        ok, y, _ = self.solver.solve_terminal(self.p, self.S, self.level)
        return ok, (float(y[0]) if ok else clipped_equilibrium(load_i, self.u_max))


class DecentralizedMpc:
    """Decentralized MPC (see the module docstring).

    Parameters
    ----------
    network : Network
    model : DiscreteModel
        The network's Dss model (recorded in :attr:`spec`; each area predicts with its own
        model with the tie-line flow held).
    options : DecentralizedOptions, optional
    design : lmi.TerminalDesign, optional
        Block-diagonal terminal ingredients (``diag``); None for ``zero``.
    design_time : float
        Wall time the design took [s], recorded in :attr:`spec`.
    """

    def __init__(self, network: Network, model: DiscreteModel, options: DecentralizedOptions | None = None,
                 design=None, *, design_time: float = 0.0) -> None:
        self.options = DecentralizedOptions() if options is None else options
        self.spec = distributed_spec("decentralized", network, model, design, design_time, "none", "own model")
        M = network.n_areas
        self.mailbox = make_mailbox(network)
        self._u_max, self._ids = network.u_max, network.area_ids  # never used to send: counts stay zero
        self.areas = []
        for i in range(M):
            rows = slice(NX * i, NX * (i + 1))
            S = None if design is None else design.S[rows, rows]
            self.areas.append(DecentralizedArea(network, i, self.options.tol, S, 1.0 / M))

    def reset(self) -> None:
        self.mailbox.clear()

    def step(self, x, load):
        t0 = time.perf_counter()
        M = len(self.areas)
        xs, load = check_measurement(x, load, M)
        self.mailbox.reset_step()
        u, times, failed = np.zeros(M), np.zeros(M), []
        for area in self.areas:
            t = time.thread_time()
            ok, u[area.index] = area.control(xs[area.index], load[area.index], area.measured_flow(xs))
            times[area.index] = time.thread_time() - t
            if not ok:
                failed.append(area.index)
        status = "optimal" if not failed else "solver_failed"
        extras = {"reason": "local_qp_failed", "failed_areas": failed} if failed else {}
        outside = equilibrium_outside(load, self._u_max, self._ids)
        if outside:
            status, extras["reason"] = "infeasible_load", outside
        return step_result(u, status, t0, time.perf_counter(), "decentralized", iterations=1,
                           mailbox=self.mailbox, area_times=times, stop="single_solve", extras=extras)
