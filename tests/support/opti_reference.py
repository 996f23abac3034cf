"""Readable reference formulation of P^N with ``casadi.Opti`` (tests compare against it).

Written plainly from the problem statement, built once and called through
``to_function``.  ``shooting="single"`` (default) keeps the inputs as variables and the
states as expressions of them; ``shooting="multiple"`` makes the states variables too
(measured: qpOASES then takes seconds per solve, single shooting ~25 ms).
The "zero" terminal is a QP and uses qpOASES by default; the "ellipsoid" terminal is a
quadratically constrained problem and uses IPOPT with tight tolerances. An exogenous input
(``problem.W``, q > 0) is a parameter w of shape (q, N): ``step(x, load, w)`` takes it as
(N, q), like the centralized controller.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from pnsmpc.io.native import native_stdout_silenced
from pnsmpc.mpc.problem import MpcProblem, dense


class OptiReferenceMpc:
    """``step(x, load)`` like :class:`pnsmpc.control.centralized.CentralizedMpc` (slow, plain)."""

    def __init__(self, problem: MpcProblem, solver: str | None = None,
                 shooting: str = "single", solver_options: dict | None = None) -> None:
        pb = problem
        self.problem = pb
        n, m, p, N = pb.n, pb.m, pb.p, pb.N
        opti = ca.Opti() if solver != "qpoases" and pb.terminal == "ellipsoid" \
            else ca.Opti("conic")
        U = opti.variable(m, N)
        x0 = opti.parameter(n)
        load = opti.parameter(p)
        w = opti.parameter(pb.q, N) if pb.q else ca.DM.zeros(0, N)
        drift = [pb.L @ load + (pb.W @ w[:, k] if pb.q else 0) for k in range(N)]
        xO = ca.mtimes(pb.Ex, load)
        uO = ca.mtimes(pb.Eu, load)
        if shooting == "multiple":
            X = opti.variable(n, N + 1)
            opti.subject_to(X[:, 0] == x0)
            for k in range(N):
                opti.subject_to(X[:, k + 1] == pb.A @ X[:, k] + pb.B @ U[:, k] + drift[k])
        else:
            cols = [x0]
            for k in range(N):
                cols.append(pb.A @ cols[-1] + pb.B @ U[:, k] + drift[k])
            X = ca.horzcat(*cols)
        cost = 0
        for k in range(N):
            cost += ca.bilin(pb.Q, X[:, k] - xO, X[:, k] - xO)
            cost += ca.bilin(pb.R, U[:, k] - uO, U[:, k] - uO)
        cost += ca.bilin(dense(pb.S), X[:, N] - xO, X[:, N] - xO)
        opti.minimize(cost)
        for k in range(N):
            for j in range(m):
                if np.isfinite(pb.u_lower[j]):
                    opti.subject_to(U[j, k] >= pb.u_lower[j])
                if np.isfinite(pb.u_upper[j]):
                    opti.subject_to(U[j, k] <= pb.u_upper[j])
        for k in range(1, N):  # x(0) is given data: not constrained
            for i in range(n):
                if np.isfinite(pb.x_lower[i]):
                    opti.subject_to(X[i, k] >= pb.x_lower[i])
                if np.isfinite(pb.x_upper[i]):
                    opti.subject_to(X[i, k] <= pb.x_upper[i])
        if pb.terminal == "zero":
            opti.subject_to(X[:, N] == xO)
        else:
            opti.subject_to(ca.bilin(pb.S, X[:, N] - xO, X[:, N] - xO) <= pb.level)
        if pb.terminal == "zero" or solver == "qpoases":
            self.solver_name = "qpoases"
            opti.solver("qpoases", {"printLevel": "none", "error_on_fail": False,
                                    **(solver_options or {})})
        else:
            self.solver_name = solver or "ipopt"
            opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                    "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12,
                    "ipopt.acceptable_iter": 0}
            opti.solver(self.solver_name, {**opts, **(solver_options or {})})
        self.opti = opti
        self._io = ([x0, load, w] if pb.q else [x0, load], [U[:, 0], U])
        self._build()

    def _build(self) -> None:
        """A fresh solver instance (qpOASES keeps its working set from call to call)."""
        pb = self.problem
        self.function = self.opti.to_function("opti_mpc", *self._io)
        with native_stdout_silenced():  # the solver (and qpOASES's banner) is created at first call
            self.function(*self._args(np.zeros(pb.n), np.zeros(pb.p), np.zeros((pb.N, pb.q))))

    def reset(self) -> None:
        pass

    def _args(self, x, load, w=None) -> list:
        args = [np.asarray(x, float), np.asarray(load, float)]
        if self.problem.q:
            args.append(np.asarray(w, float).T)  # (N, q) -> the parameter's (q, N)
        return args

    def plan(self, x, load, w=None) -> np.ndarray:
        """The optimal input sequence (m, N)."""
        return np.array(self.function(*self._args(x, load, w))[1])

    def _solve(self, x, load, w) -> np.ndarray:
        with native_stdout_silenced():  # qpOASES prints errors whatever printLevel says
            u = np.array(self.function(*self._args(x, load, w))[0]).ravel()
        if not self.function.stats().get("success", True):
            raise RuntimeError(str(self.function.stats().get("return_status")))
        return u

    def step(self, x, load, w=None):
        from pnsmpc.control.protocol import ControlStep

        t0 = time.perf_counter()
        try:
            try:
                u = self._solve(x, load, w)
            except RuntimeError:
                # qpOASES hot-starts from the previous call, also after a failed one; a
                # failure is only believed from a fresh instance
                self._build()
                u = self._solve(x, load, w)
            status = "optimal"
        except RuntimeError as exc:
            u = self.problem.clipped_equilibrium_input(load)
            status = "solver_failed"
            return ControlStep(u=u, status=status, solve_time=time.perf_counter() - t0,
                               path="opti", extras={"detail": str(exc)})
        return ControlStep(u=u, status=status, solve_time=time.perf_counter() - t0,
                           path="opti", extras={})
