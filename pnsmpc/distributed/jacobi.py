"""Non-cooperative distributed MPC: Jacobi rounds on the neighbours' angle plans.

Each area predicts with its Dss blocks (:func:`pnsmpc.distributed.common.dss_blocks`),
taking its neighbours' angle trajectories theta_j(0..N-1) as given (their last plans: the
exogenous input ``w`` of its local problem, :func:`pnsmpc.distributed.common.local_problem`),
and minimizes its OWN part of the P^N cost. Per step:

* round 1: every area sends ``(theta_i(0), its previous plan's angles shifted)`` (N
  floats) to each neighbour (at the first step the plan is theta_i(0) held);
* then ``rounds`` local solves; after each solve but the last, every area sends its new
  plan ``theta_i(0..N-1)`` (N floats) to each neighbour.

The input applied is u_i(0) of the last solve. There is no convergence or stability
guarantee (a Nash-type iteration; compare the cooperative scheme of Stewart, Venkat &
Rawlings 2010). Status ``"optimal"``: every LOCAL QP of the step was solved and verified
(it is not P^N); otherwise ``"solver_failed"`` and an area without a verified plan applies
its equilibrium input clipped to its bounds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pnsmpc.distributed.common import (
    check_measurement,
    clipped_equilibrium,
    distributed_spec,
    dss_blocks,
    equilibrium_outside,
    local_problem,
    make_mailbox,
    shift,
    step_result,
)
from pnsmpc.errors import ControllerConfigError
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.model.partitioned import AreaBlocks
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.socp import CondensedSolver
from pnsmpc.network.layout import STATES_PER_AREA, THETA
from pnsmpc.network.network import Network
from pnsmpc.settings import VERIFY_TOL

__all__ = ["JacobiArea", "JacobiMpc", "JacobiOptions"]


@dataclass(frozen=True)
class JacobiOptions:
    """Settings of :class:`JacobiMpc`: local solves per step, verification tolerance."""

    rounds: int = 2
    tol: float = VERIFY_TOL

    def __post_init__(self) -> None:
        if isinstance(self.rounds, bool) or not isinstance(self.rounds, int) or self.rounds < 1:
            raise ControllerConfigError(f"options.rounds: expected an integer >= 1, found {self.rounds!r}")
        if not (isinstance(self.tol, (int, float)) and np.isfinite(self.tol) and self.tol > 0):
            raise ControllerConfigError(f"options.tol: expected a finite number > 0, found {self.tol!r}")


class JacobiArea:
    """Area i: its local QP given its neighbours' angle plans, and its own last plan.

    Parameter ``p = (x_i(0), dP_L_i, w(0..N-1))``, ``w(k)[r]`` the angle theta(k) of neighbour r.
    """

    def __init__(self, index: int, blocks: AreaBlocks, network: Network, tol: float, S: np.ndarray | None,
                 level: float) -> None:
        self.index, self.neighbours = index, blocks.neighbours
        self.N, self.d = network.mpc.N, len(blocks.neighbours)
        problem = local_problem(network, index, blocks.A_ii, blocks.B_i, blocks.L_i, blocks.theta_coupling(),
                                S, level)
        condensed = build_condensed(problem)
        self.solver = CondensedSolver(condensed, tol=tol)
        self.u_max = float(network.areas[index].u_max)
        self._th_z, self._th_p = condensed.predicted(range(1, self.N), [THETA])
        self.p = np.zeros(problem.n_theta)
        self.reset()

    def reset(self) -> None:
        self.plan = None  # own angles theta_i(1..N-1) of the last solve

    def first_message(self, x_i: np.ndarray, load_i: float) -> np.ndarray:
        self.p[:STATES_PER_AREA], self.p[STATES_PER_AREA] = x_i, load_i
        tail = np.full(self.N - 1, x_i[THETA]) if self.plan is None else shift(self.plan)
        self.ok = True
        return np.concatenate(([x_i[THETA]], tail))

    def solve(self, plans: list[np.ndarray]) -> np.ndarray:
        """Best response to the neighbours' plans; return the new plan theta_i(0..N-1)."""
        if self.d:
            self.p[STATES_PER_AREA + 1:] = np.array(plans).T.ravel()
        sol = self.solver.solve(self.p)
        if sol.found:
            self.u0 = float(sol.z[0])
            self.plan = self._th_z @ sol.z + self._th_p @ self.p
        else:
            self.ok = False
            self.u0 = clipped_equilibrium(self.p[STATES_PER_AREA], self.u_max)
        theta0 = self.p[THETA]
        return np.concatenate(([theta0], self.plan if self.plan is not None else np.full(self.N - 1, theta0)))


class JacobiMpc:
    """Non-cooperative Jacobi distributed MPC (see the module docstring).

    Parameters
    ----------
    network : Network
    model : DiscreteModel
        The Dss model.
    options : JacobiOptions, optional
    design : lmi.TerminalDesign, optional
        Block-diagonal terminal ingredients (``diag``); None for ``zero``.
    design_time : float
        Wall time the design took [s], recorded in :attr:`spec`.
    """

    def __init__(self, network: Network, model: DiscreteModel, options: JacobiOptions | None = None,
                 design=None, *, design_time: float = 0.0) -> None:
        self.options = JacobiOptions() if options is None else options
        self.spec = distributed_spec("jacobi", network, model, design, design_time, "none", "neighbours")
        M = network.n_areas
        self.mailbox = make_mailbox(network)
        self._u_max, self._ids = network.u_max, network.area_ids
        self.areas = []
        for i, b in enumerate(dss_blocks(model, network).blocks):
            rows = slice(STATES_PER_AREA * i, STATES_PER_AREA * (i + 1))
            S = None if design is None else design.S[rows, rows]
            self.areas.append(JacobiArea(i, b, network, self.options.tol, S, 1.0 / M))

    def reset(self) -> None:
        for area in self.areas:
            area.reset()
        self.mailbox.clear()

    def _send_all(self, messages: list[np.ndarray]) -> None:
        for area in self.areas:
            for j in area.neighbours:
                self.mailbox.send(area.index, j, messages[area.index])
        self.mailbox.new_round()

    def step(self, x, load):
        t0 = time.perf_counter()
        M, box = len(self.areas), self.mailbox
        xs, load = check_measurement(x, load, M)
        box.reset_step()
        times = np.zeros(M)
        self._send_all([a.first_message(xs[a.index], load[a.index]) for a in self.areas])
        for r in range(self.options.rounds):
            received = [[box.receive(a.index, j) for j in a.neighbours] for a in self.areas]
            plans = []
            for area in self.areas:
                t = time.thread_time()
                plans.append(area.solve(received[area.index]))
                times[area.index] += time.thread_time() - t
            if r < self.options.rounds - 1:
                self._send_all(plans)
        u = np.array([a.u0 for a in self.areas])
        failed = [a.index for a in self.areas if not a.ok]
        status = "optimal" if not failed else "solver_failed"
        extras = {"reason": "local_qp_failed", "failed_areas": failed} if failed else {}
        outside = equilibrium_outside(load, self._u_max, self._ids)
        if outside:
            status, extras["reason"] = "infeasible_load", outside
        return step_result(u, status, t0, time.perf_counter(), "jacobi", iterations=self.options.rounds,
                           mailbox=box, area_times=times, stop="rounds", extras=extras)
