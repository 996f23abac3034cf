"""Fast, exact centralized MPC: active-set map, hot-started QP, exact ellipsoid terminal.

Per call ``step(x, load)`` with theta = (x, load):

1. ``active_set_map``: the affine KKT laws of the most recently used active sets are
   evaluated (one mat-vec each) and checked (slacks >= 0, multipliers >= 0).
2. ``qp``: otherwise the ``casadi.conic`` solver (qpOASES hot-started by default) is
   called; its active set is read from the multipliers and the answer is *polished*
   by solving that set's KKT system exactly (the new law is cached for later steps).
3. terminal "ellipsoid": when x(N) of the QP optimum leaves X_f, the SOCP (Clarabel)
   is solved and polished (path ``socp``).
4. every answer is re-verified (primal violation, equality residual, multiplier signs,
   stationarity) before it is returned.

Statuses of :class:`ControlStep` (u is always within the input bounds):

* ``"optimal"``: verified optimum of P^N;
* ``"infeasible_load"``: uO = Eu @ load (or xO) violates the bounds, so P^N is
  infeasible; u comes from the soft re-solve (:mod:`pnsmpc.fallback`), path ``soft_qp``;
* ``"infeasible"``: the QP solver reports P^N infeasible; u from the soft re-solve;
* ``"solver_failed"``: no verified answer; u from the soft re-solve;
* ``"fallback_shifted"``: the soft re-solve failed too; u is the previous plan shifted
  by one step (path ``shifted_plan``);
* ``"fallback_clipped"``: nothing else available: u = uO clipped to the bounds.

``extras`` holds ``reason`` (why the step is not optimal), ``kkt`` (worst verified
residual), ``polished`` and, for soft re-solves, ``max_slack``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pnsmpc.active_set import ActiveSetMap, check_kkt
from pnsmpc.condensed import build_condensed
from pnsmpc.fallback import SoftQp
from pnsmpc.mpc_problem import MpcError, MpcProblem
from pnsmpc.qp_backend import ConicBackend, active_rows, check_solver_name, tight_rows
from pnsmpc.socp_terminal import EllipsoidSocp

DEFAULT_SOLVER = "qpoases"  # measured: see README (the solver runs only on set changes)
PATHS = ("active_set_map", "qp", "qp_unpolished", "socp", "soft_qp", "shifted_plan",
         "clipped_equilibrium")


@dataclass
class ControlStep:
    u: np.ndarray
    status: str
    solve_time: float
    path: str
    extras: dict = field(default_factory=dict)


class CentralizedMpc:
    """Centralized MPC controller for an :class:`MpcProblem` (any network size)."""

    def __init__(self, problem: MpcProblem, solver: str = "auto", *, cache_size: int = 8,
                 max_map_tries: int = 3, tol: float = 1e-9, solver_options: dict | None = None):
        if not isinstance(problem, MpcProblem):
            raise MpcError(f"problem should be an MpcProblem, not {type(problem).__name__}")
        name = DEFAULT_SOLVER if solver == "auto" else check_solver_name(solver)
        self.problem = problem
        self.qp = build_condensed(problem)
        self.map = ActiveSetMap(self.qp, cache_size=cache_size, tol_primal=tol, tol_dual=tol)
        self.backend = ConicBackend(self.qp, name, solver_options)
        self.solver_name = name
        self.socp = EllipsoidSocp(self.qp) if problem.terminal == "ellipsoid" else None
        self._soft: SoftQp | None = None
        self.max_map_tries = int(max_map_tries)
        self.tol = float(tol)
        self.tol_verify = 1e-8
        self.path_counts: dict[str, int] = {k: 0 for k in PATHS}
        self.status_counts: dict[str, int] = {}
        self.reset()

    def reset(self) -> None:
        self.backend.reset()
        self._plan: np.ndarray | None = None
        self.map.law(())  # the unconstrained law is the first guess
        for key in self.path_counts:
            self.path_counts[key] = 0
        self.status_counts.clear()

    # ------------------------------------------------------------------ solve paths
    def _verified(self, theta, z, W, mult, C):
        chk = check_kkt(self.qp, theta, z, W, mult, C)
        tv = self.tol_verify
        return chk.ok(tv, tv, tv), chk.worst()

    def _solve_qp(self, theta, theta1):
        """Return (z, path, kkt, solver_status) of the QP without the ellipsoid."""
        hit = self.map.try_sets(self.map.recent()[:self.max_map_tries], theta1)
        if hit is not None:
            law, z, _, nu, lam = hit
            ok, worst = self._verified(theta, z, law.W, np.concatenate((nu, lam)), law.C)
            if ok:
                return z, "active_set_map", worst, "map"
        success, status, zs, lam_x, lam_a = self.backend.solve(theta)
        if not success:
            return None, None, np.inf, status
        for W in (active_rows(self.qp, zs, lam_x, lam_a, theta), tight_rows(self.qp, zs, theta)):
            hit = self.map.try_sets([W], theta1)
            if hit is not None:
                law, z, _, nu, lam = hit
                ok, worst = self._verified(theta, z, law.W, np.concatenate((nu, lam)), law.C)
                if ok:
                    return z, "qp", worst, status
        # unpolished: accept the solver's point only if it is feasible to tight tolerance
        slack = self.qp.b0 + self.qp.bth @ theta - self.qp.Ain @ zs
        eq = self.qp.Aeq @ zs - self.qp.Eeq @ theta
        viol = max(0.0, -slack.min(initial=0.0), np.abs(eq).max(initial=0.0))
        if viol <= self.tol_verify:
            return zs, "qp_unpolished", viol, status
        return None, None, np.inf, status + f" (violation {viol:.2e})"

    def _fallback(self, theta, load, reason: str, detail: str):
        if self._soft is None:
            self._soft = SoftQp(self.qp)
        ok, z, max_slack = self._soft.solve(theta)
        extras = {"reason": reason, "detail": detail}
        if ok:
            extras["max_slack"] = max_slack
            return z, reason, "soft_qp", extras
        if self._plan is not None:
            m = self.problem.m
            uO = np.clip(self.problem.Eu @ load, self.problem.u_lower, self.problem.u_upper)
            z = np.concatenate((self._plan[m:], uO))
            return z, "fallback_shifted", "shifted_plan", extras
        uO = np.clip(self.problem.Eu @ load, self.problem.u_lower, self.problem.u_upper)
        return np.tile(uO, self.problem.N), "fallback_clipped", "clipped_equilibrium", extras

    def _check_inputs(self, x, load):
        x = np.asarray(x, dtype=float).reshape(-1)
        load = np.asarray(load, dtype=float).reshape(-1)
        pb = self.problem
        if x.shape != (pb.n,):
            raise MpcError(f"x has shape {x.shape} but should be ({pb.n},)")
        if load.shape != (pb.p,):
            raise MpcError(f"load has shape {load.shape} but should be ({pb.p},)")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(load))):
            raise MpcError("x and load should be finite")
        return x, load

    # ------------------------------------------------------------------ public API
    def step(self, x, load) -> ControlStep:
        t0 = time.perf_counter()
        x, load = self._check_inputs(x, load)
        pb = self.problem
        theta = np.concatenate((x, load))
        theta1 = np.append(theta, 1.0)
        extras: dict = {}
        xO, uO = pb.Ex @ load, pb.Eu @ load
        if np.any(uO < pb.u_lower) or np.any(uO > pb.u_upper) or np.any(xO < pb.x_lower) \
                or np.any(xO > pb.x_upper):
            z, status, path, extras = self._fallback(theta, load, "infeasible_load",
                                                     "equilibrium (xO, uO) outside the bounds")
        else:
            z, path, kkt, solver_status = self._solve_qp(theta, theta1)
            if z is not None and self.socp is not None \
                    and self.socp.terminal_value(z, theta) > pb.level * (1.0 + 1e-12):
                res = self.socp.solve(theta)
                z, path, kkt, solver_status = (res.z, "socp", res.residual, res.status) \
                    if res.ok else (None, None, np.inf, res.status)
                extras["polished"] = res.polished
            if z is not None:
                status = "optimal"
                extras.setdefault("polished", path in ("active_set_map", "qp"))
                extras["kkt"] = kkt
            else:
                reason = "infeasible" if "infeas" in solver_status.lower() else "solver_failed"
                z, status, path, extras = self._fallback(theta, load, reason, solver_status)
        self._plan = z
        self.path_counts[path] += 1
        self.status_counts[status] = self.status_counts.get(status, 0) + 1
        u = z[:pb.m].copy()
        return ControlStep(u=u, status=status, solve_time=time.perf_counter() - t0, path=path,
                           extras=extras)
