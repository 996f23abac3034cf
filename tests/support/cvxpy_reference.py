"""P^N in cvxpy + Clarabel, built once with parameters: benchmark baseline and the
high-accuracy check of the tests (independent of :mod:`pnsmpc.mpc.condensed`).

Sparse formulation (states and inputs as variables); the ellipsoid is a second-order
cone via ``quad_form``; x0 and load are cvxpy ``Parameter``s (DPP-compliant).
"""

from __future__ import annotations

import time
import warnings

import cvxpy as cp
import numpy as np

from pnsmpc.errors import ModelError
from pnsmpc.mpc.problem import MpcProblem, dense

HIGH_ACCURACY = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12,
                 "tol_ktratio": 1e-10, "max_iter": 400}


def _sqrt_psd(M: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(M)
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


class ClarabelMpc:
    """``step(x, load)`` like :class:`pnsmpc.control.centralized.CentralizedMpc`."""

    def __init__(self, problem: MpcProblem, solver_options: dict | None = None) -> None:
        pb = problem
        if pb.q:
            raise ModelError(f"ClarabelMpc does not take an exogenous input; W has shape {pb.W.shape} "
                                  f"but should be ({pb.n}, 0)")
        self.problem = pb
        n, m, p, N = pb.n, pb.m, pb.p, pb.N
        self.x0 = cp.Parameter(n)
        self.load = cp.Parameter(p)
        X = cp.Variable((N + 1, n))
        U = cp.Variable((N, m))
        xO = pb.Ex @ self.load
        uO = pb.Eu @ self.load
        Qh, Rh, Sh = _sqrt_psd(dense(pb.Q)), _sqrt_psd(dense(pb.R)), _sqrt_psd(dense(pb.S))
        cost = 0
        cons = [X[0] == self.x0]
        for k in range(N):
            cost += cp.sum_squares(Qh @ (X[k] - xO)) + cp.sum_squares(Rh @ (U[k] - uO))
            cons.append(X[k + 1] == pb.A @ X[k] + pb.B @ U[k] + pb.L @ self.load)
        cost += cp.sum_squares(Sh @ (X[N] - xO))
        ulo, uup = np.isfinite(pb.u_lower), np.isfinite(pb.u_upper)
        xlo, xup = np.isfinite(pb.x_lower), np.isfinite(pb.x_upper)
        if ulo.any():
            cons.append(U[:, ulo] >= np.tile(pb.u_lower[ulo], (N, 1)))
        if uup.any():
            cons.append(U[:, uup] <= np.tile(pb.u_upper[uup], (N, 1)))
        if N > 1 and xlo.any():
            cons.append(X[1:N][:, xlo] >= np.tile(pb.x_lower[xlo], (N - 1, 1)))
        if N > 1 and xup.any():
            cons.append(X[1:N][:, xup] <= np.tile(pb.x_upper[xup], (N - 1, 1)))
        if pb.terminal == "zero":
            cons.append(X[N] == xO)
        else:
            cons.append(cp.norm(Sh @ (X[N] - xO)) <= np.sqrt(pb.level))
        self.U = U
        self.prob = cp.Problem(cp.Minimize(cost), cons)
        self.options = dict(HIGH_ACCURACY, **(solver_options or {}))

    def reset(self) -> None:
        pass

    def plan(self, x, load) -> np.ndarray | None:
        """The optimal input sequence (N, m), or None when not solved."""
        self.x0.value = np.asarray(x, float)
        self.load.value = np.asarray(load, float)
        with warnings.catch_warnings():  # an inaccurate solve is a status here, not a warning
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            self.prob.solve(solver=cp.CLARABEL, **self.options)
        if self.prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return None
        return np.array(self.U.value)

    def step(self, x, load):
        from pnsmpc.control.protocol import ControlStep

        t0 = time.perf_counter()
        try:
            plan = self.plan(x, load)
        except cp.error.SolverError as exc:
            plan, detail = None, str(exc)
        else:
            detail = str(self.prob.status)
        pb = self.problem
        if plan is None:
            u = np.clip(pb.Eu @ np.asarray(load, float), pb.u_lower, pb.u_upper)
            return ControlStep(u=u, status="solver_failed", solve_time=time.perf_counter() - t0,
                               path="clarabel", extras={"detail": detail})
        # "optimal" only for Clarabel's Solved; an inaccurate answer keeps its u but not the word
        status = "optimal" if self.prob.status == cp.OPTIMAL else "solver_failed"
        return ControlStep(u=plan[0].copy(), status=status,
                           solve_time=time.perf_counter() - t0, path="clarabel",
                           extras={"detail": detail})
