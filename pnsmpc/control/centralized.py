"""Fast, exact centralized MPC: a thin MPC wrapper on the verified parametric QP layer.

Per call ``step(x, load, w=None)`` with theta = (x, load, w(0..N-1)):

1. the equilibrium check: when uO = Eu @ load (or xO) violates the bounds, P^N is
   infeasible: status ``"infeasible_load"``, u from the soft re-solve;
2. the condensed QP (:func:`pnsmpc.mpc.condensed.build_condensed`) is solved by
   :class:`pnsmpc.qp.verified.VerifiedQpSolver`: cached affine active-set laws (path
   ``active_set_map``), else DAQP, polished by the law of its active set (path ``qp``) or,
   failing that, accepted only when it passes the KKT conditions with DAQP's own
   multipliers (path ``qp_unpolished``);
3. terminal "ellipsoid": when x(N) of the QP optimum leaves X_f, the SOCP (Clarabel) is
   solved and polished (path ``socp``).

Statuses of :class:`ControlStep` (u is always within the input bounds):

* ``"optimal"``: verified optimum of P^N (to ``tol``, :data:`pnsmpc.settings.VERIFY_TOL`);
* ``"infeasible_load"``: the equilibrium violates the bounds; u from the soft re-solve
  (:mod:`pnsmpc.qp.soft`), path ``soft_qp``;
* ``"infeasible"``: P^N has no feasible point: DAQP says so, or the phase-1 LP
  (least total slack, :meth:`pnsmpc.qp.soft.SoftQp.min_violation`) needs slack; u from the
  soft re-solve;
* ``"solver_failed"``: no verified answer; u from the soft re-solve;
* ``"fallback_shifted"``: the soft re-solve failed too; u is the previous plan shifted by
  one step (path ``shifted_plan``);
* ``"fallback_clipped"``: nothing else available: u = uO clipped to the bounds.

Each step carries the plan (``u_plan``, ``x_plan``) and, for a verified QP/SOCP answer, the
multipliers. ``extras`` holds ``reason`` (why the step is not optimal), ``kkt`` (worst
verified residual), ``polished`` and, for soft re-solves, ``max_slack``, ``soft_verified``
and ``soft_path`` (``"daqp_soft"`` or ``"clarabel"``).

:meth:`CentralizedMpc.reset` is a real reset: no cached law (but the unconstrained one),
no warm start, no previous plan, zero counters.
"""

from __future__ import annotations

import time

import numpy as np

from pnsmpc.control.protocol import ControllerSpec, ControlStep, StepPath
from pnsmpc.errors import ModelError
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.mpc.socp import EllipsoidSocp
from pnsmpc.qp.backend import check_solver_name
from pnsmpc.qp.soft import SoftQp
from pnsmpc.qp.verified import VerifiedQpSolver
from pnsmpc.settings import (
    LAW_CACHE_SIZE,
    MAX_LAW_TRIES,
    SOFT_VERIFIED_MAX_VARIABLES,
    TERMINAL_LEVEL_RTOL,
    VERIFY_TOL,
)

__all__ = ["PATHS", "CentralizedMpc"]

PATHS: tuple[StepPath, ...] = ("active_set_map", "qp", "qp_unpolished", "socp", "soft_qp", "shifted_plan",
                               "clipped_equilibrium")
"""The paths of a :class:`CentralizedMpc` step (counted in ``path_counts``)."""


class CentralizedMpc:
    """Centralized MPC controller for an :class:`MpcProblem` (any network size).

    Parameters
    ----------
    problem : MpcProblem
    solver : str
        ``"auto"`` or ``"daqp"`` (the QP solver; others are refused with
        :class:`~pnsmpc.errors.ControllerConfigError` before any work).
    cache_size, max_map_tries, tol
        Of the :class:`~pnsmpc.qp.verified.VerifiedQpSolver`.
    spec : ControllerSpec, optional
        What the controller was built from (:func:`pnsmpc.make_controller` gives it);
        :func:`pnsmpc.simulate_closed_loop` records it.

    Raises
    ------
    ModelError
        ``problem`` not an MpcProblem.
    ControllerConfigError
        A solver other than DAQP.
    """

    def __init__(self, problem: MpcProblem, solver: str = "auto", *, cache_size: int = LAW_CACHE_SIZE,
                 max_map_tries: int = MAX_LAW_TRIES, tol: float = VERIFY_TOL,
                 spec: ControllerSpec | None = None) -> None:
        if not isinstance(problem, MpcProblem):
            raise ModelError(f"problem should be an MpcProblem, not {type(problem).__name__}")
        check_solver_name(solver)
        self.problem = pb = problem
        self.spec = spec
        self.condensed = build_condensed(problem)
        self.qp = self.condensed.qp
        self.qp_solver = VerifiedQpSolver(self.qp, solver, cache_size=cache_size,
                                          max_law_tries=max_map_tries, tol=tol)
        self.solver_name = self.qp_solver.solver_name
        # equilibrium check in one mat-vec: [Eu; -Eu; Ex; -Ex] @ load <= [u_up; -u_lo; ...]
        # (finite bounds only)
        Eb = np.vstack((pb.Eu, -pb.Eu, pb.Ex, -pb.Ex))
        eb = np.concatenate((pb.u_upper, -pb.u_lower, pb.x_upper, -pb.x_lower))
        self._Eb, self._eb = Eb[np.isfinite(eb)], eb[np.isfinite(eb)]
        self._sizes = (pb.n, pb.p, pb.m, pb.N)
        self.socp = EllipsoidSocp(self.condensed) if problem.terminal == "ellipsoid" else None
        self._level = problem.level * (1.0 + TERMINAL_LEVEL_RTOL)  # x(N) inside X_f up to this
        self._soft: SoftQp | None = None
        self.tol_verify = float(tol)
        if self.qp.nz + self.qp.ng + self.qp.ne <= SOFT_VERIFIED_MAX_VARIABLES:
            # small enough for the verified soft path: DAQP and the soft re-solve are built
            # now, not in the first step that needs them (4-5 ms on scenario 2)
            self.qp_solver.backend  # noqa: B018 (the property builds it)
            self._soft_qp()
        self.path_counts: dict[str, int] = {k: 0 for k in PATHS}
        self.status_counts: dict[str, int] = {}
        self._plan: np.ndarray | None = None

    @property
    def map(self):
        """The law cache (:class:`pnsmpc.qp.active_set.ActiveSetMap`) of the QP solver."""
        return self.qp_solver.map

    @property
    def backend(self):
        """DAQP (:class:`pnsmpc.qp.backend.ConicBackend`) of the QP solver."""
        return self.qp_solver.backend

    def reset(self) -> None:
        """Forget everything learnt from earlier steps (see the module docstring)."""
        self.qp_solver.reset()
        self._plan = None
        for key in self.path_counts:
            self.path_counts[key] = 0
        self.status_counts.clear()

    # ------------------------------------------------------------------ solve paths
    def _optimum(self, theta):
        """(z, path, extras, multipliers) of a verified optimum, or (None, reason, extras, None)."""
        sol = self.qp_solver.solve(theta)
        if not sol.found:
            return None, sol.status, {"detail": sol.extras.get("solver_status", "")}, None
        z, path = sol.z, sol.path
        extras = {"polished": sol.extras["polished"], "kkt": sol.kkt}
        mult = {"lam_x": sol.lam_x, "lam_a": sol.lam_a}
        if self.socp is not None and self.socp.terminal_value(z, theta) > self._level:
            res = self.socp.solve(theta)
            if not res.ok:
                reason = "infeasible" if "infeas" in res.status.lower() else "solver_failed"
                return None, reason, {"detail": res.status}, None
            lam_x, lam_a = self.qp.multipliers(res.W, res.lam, np.zeros(self.qp.ne))
            z, path = res.z, "socp"
            extras = {"polished": res.polished, "kkt": res.residual}
            mult = {"lam_x": lam_x, "lam_a": lam_a, "mu": res.mu}
        return z, path, extras, mult

    def _soft_qp(self) -> SoftQp:
        """The soft re-solve, built on first need (at construction for small QPs)."""
        if self._soft is None:
            self._soft = SoftQp(self.qp, tol=self.tol_verify)
        return self._soft

    def _fallback(self, theta, load, reason: str, detail: str):
        soft = self._soft_qp().solve(theta)
        extras = {"reason": reason, "detail": detail}
        if soft.found:
            z, max_slack = soft.z, soft.max_slack
            extras.update(max_slack=max_slack, soft_verified=soft.verified, soft_path=soft.path)
            if reason == "solver_failed" and max_slack > self.tol_verify:
                # the penalty needed slack: P^N is infeasible if even the phase-1 LP needs
                # slack (whatever the QP solver's own words for it, e.g. DAQP's bare "-1");
                # otherwise rho was too small and the step stays "solver_failed"
                extras["min_violation"] = self._soft.min_violation(theta, soft)
                if self.tol_verify < extras["min_violation"] < np.inf:
                    reason = extras["reason"] = "infeasible"
            return z, reason, "soft_qp", extras
        uO = self.problem.clipped_equilibrium_input(load)
        if self._plan is not None:
            z = np.concatenate((self._plan[self.problem.m:], uO))
            return z, "fallback_shifted", "shifted_plan", extras
        return np.tile(uO, self.problem.N), "fallback_clipped", "clipped_equilibrium", extras

    # ------------------------------------------------------------------ public API
    def step(self, x, load, w=None) -> ControlStep:
        """One sample: u(0) of P^N at (x, load) and, with an exogenous input, w (shape (N, q)).

        Raises
        ------
        ModelError
            x, load or w of the wrong shape or not finite (before any work).
        """
        t0 = time.perf_counter()
        pb = self.problem
        n, p, m, N = self._sizes
        theta = pb.theta(x, load, w)
        load = theta[n:n + p]
        mult = None
        if not (self._Eb @ load <= self._eb).all():
            z, status, path, extras = self._fallback(theta, load, "infeasible_load",
                                                     "equilibrium (xO, uO) outside the bounds")
        else:
            z, path, extras, mult = self._optimum(theta)
            if z is not None:
                status = "optimal"
            else:
                z, status, path, extras = self._fallback(theta, load, path, extras["detail"])
        self._plan = z
        self.path_counts[path] += 1
        self.status_counts[status] = self.status_counts.get(status, 0) + 1
        u_plan = z.reshape(N, m)
        w_plan = None if w is None else np.array(w, dtype=float)
        return ControlStep(u=u_plan[0].copy(), status=status, solve_time=time.perf_counter() - t0,
                           path=path, extras=extras, u_plan=u_plan, multipliers=mult,
                           predict_states=lambda: pb.predict(theta[:n], load, u_plan, w_plan))
