"""Decentralized MPC: each area predicts with its own model only; no communication.

Area i measures its own state ``x_i``, its load and its tie-line flow
``f_i = sum_j P_ij (theta_i - theta_j)`` (as real AGC does). Its MPC predicts with its own
model with ``f_i`` as a held input (:func:`decentralized_area_model`), held at the measured
value over the horizon (the exogenous input ``w(k) = f_i`` of its local problem,
:func:`pnsmpc.distributed.common.local_problem`); cost and constraints are area i's part of
P^N. Terminal ``zero`` (x_i(N) = x_i^O) or ``diag`` (the area's block S_i of the certified
MPCdiag design as terminal weight, local ellipsoid of level 1/M). The closed loop has no
stability guarantee (the flow does change).

Status ``"optimal"``: every area's LOCAL problem was solved and verified (it is not P^N);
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
    local_problem,
    make_mailbox,
    step_result,
)
from pnsmpc.errors import ControllerConfigError
from pnsmpc.model.continuous import ContinuousModel, continuous_model
from pnsmpc.model.discretize import DiscreteModel, zoh
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.socp import CondensedSolver
from pnsmpc.network.layout import STATES_PER_AREA, THETA
from pnsmpc.network.network import Network
from pnsmpc.settings import VERIFY_TOL

__all__ = ["DecentralizedArea", "DecentralizedMpc", "DecentralizedOptions", "decentralized_area_model"]


@dataclass(frozen=True)
class DecentralizedOptions:
    """Settings of :class:`DecentralizedMpc`: ``tol``, the verification tolerance."""

    tol: float = VERIFY_TOL

    def __post_init__(self) -> None:
        if not (isinstance(self.tol, (int, float)) and np.isfinite(self.tol) and self.tol > 0):
            raise ControllerConfigError(f"options.tol: expected a finite number > 0, found {self.tol!r}")


def decentralized_area_model(cont: ContinuousModel, network: Network, i: int,
                             Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Area i's own model with its tie-line flow held over each sample.

    In continuous time the neighbours enter area i only through the tie-line flow
    ``f_i = sum_j P_ij (theta_i - theta_j)``; with ``c`` the sum of the angle columns of
    its ``A^c_ij`` the area's right-hand side is ``(A^c_ii + c e_theta') x_i + b u_i +
    l dP_L_i - (c / P_i) f_i`` (``P_i = sum_j P_ij``; ``docs/theory/local_problems.md``).
    Its exact zero-order hold with ``f_i`` held is returned; an area without ties has
    ``g = 0``.

    Returns
    -------
    A, b, l, g : ndarrays, shapes (4, 4), (4,), (4,), (4,)
        ``x_i(k+1) = A x_i(k) + b u_i(k) + l dP_L_i(k) + g f_i(k)``.
    """
    blocks = cont.partition.blocks[i]
    P_i = sum(P for _, P in network.neighbours(i))
    c = sum(blocks.theta_coupling().T, np.zeros(STATES_PER_AREA))
    Ac = blocks.A_ii.copy()
    Ac[:, THETA] += c
    g = -c / P_i if P_i > 0 else np.zeros(STATES_PER_AREA)
    G = np.column_stack((blocks.B_i[:, 0], blocks.L_i[:, 0], g))
    Ad, Gd = zoh(Ac, G, Ts)
    return Ad, Gd[:, 0].copy(), Gd[:, 1].copy(), Gd[:, 2].copy()


class DecentralizedArea:
    """Area i's local MPC on its own model with the tie-line flow held; parameter ``p = (x_i, dP_L_i, f_i 1_N)``."""

    def __init__(self, network: Network, cont: ContinuousModel, i: int, tol: float, S: np.ndarray | None,
                 level: float) -> None:
        self.index = i
        A, b, l, g = decentralized_area_model(cont, network, i, network.Ts)
        self.ties = network.neighbours(i)
        self.u_max = float(network.areas[i].u_max)
        self.solver = CondensedSolver(build_condensed(local_problem(network, i, A, b, l, g[:, None], S, level)),
                                      tol=tol)
        self.p = np.zeros(STATES_PER_AREA + 1 + network.mpc.N)

    def measured_flow(self, xs: np.ndarray) -> float:
        """``f_i = sum_j P_ij (theta_i - theta_j)`` (a local measurement)."""
        return float(sum(P * (xs[self.index, THETA] - xs[j, THETA]) for j, P in self.ties))

    def control(self, x_i: np.ndarray, load_i: float, flow: float) -> tuple[bool, float]:
        n = STATES_PER_AREA
        self.p[:n], self.p[n], self.p[n + 1:] = x_i, load_i, flow
        sol = self.solver.solve(self.p)
        return sol.found, (float(sol.z[0]) if sol.found else clipped_equilibrium(load_i, self.u_max))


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
        cont = continuous_model(network)
        self.areas = []
        for i in range(M):
            rows = slice(STATES_PER_AREA * i, STATES_PER_AREA * (i + 1))
            S = None if design is None else design.S[rows, rows]
            self.areas.append(DecentralizedArea(network, cont, i, self.options.tol, S, 1.0 / M))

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
