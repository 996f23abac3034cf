"""Fast, exact centralized MPC: a thin MPC wrapper on the verified parametric QP layer.

Per call ``step(x, load, w=None)`` with theta = (x, load, w(0..N-1)):

1. the equilibrium check: when uO = Eu @ load (or xO) violates the bounds, P^N is
   infeasible: status ``"infeasible_load"``, u from the soft re-solve;
2. the condensed QP (:func:`pnsmpc.mpc.condensed.build_condensed`) is solved by
   :class:`pnsmpc.qp.verified.VerifiedQpSolver`: cached affine active-set laws (path
   ``active_set_map``), else the ``casadi.conic`` plugin (DAQP by default), polished by
   the law of its active set (path ``qp``) or, failing that, accepted only when it passes
   the KKT conditions with the plugin's own multipliers (path ``qp_unpolished``);
3. terminal "ellipsoid": when x(N) of the QP optimum leaves X_f, the SOCP (Clarabel) is
   solved and polished (path ``socp``).

Statuses of :class:`ControlStep` (u is always within the input bounds):

* ``"optimal"``: verified optimum of P^N (to ``tol``, :data:`pnsmpc.settings.VERIFY_TOL`);
* ``"infeasible_load"``: the equilibrium violates the bounds; u from the soft re-solve
  (:mod:`pnsmpc.qp.soft`), path ``soft_qp``;
* ``"infeasible"``: P^N has no feasible point: the QP plugin says so, or the phase-1 LP
  (least total slack, :meth:`pnsmpc.qp.soft.SoftQp.min_violation`) needs slack; u from the
  soft re-solve;
* ``"solver_failed"``: no verified answer; u from the soft re-solve;
* ``"fallback_shifted"``: the soft re-solve failed too; u is the previous plan shifted by
  one step (path ``shifted_plan``);
* ``"fallback_clipped"``: nothing else available: u = uO clipped to the bounds.

Each step carries the plan (``u_plan``, ``x_plan``) and, for a verified QP/SOCP answer, the
multipliers. ``extras`` holds ``reason`` (why the step is not optimal), ``kkt`` (worst
verified residual), ``polished`` and, for soft re-solves, ``max_slack``.

:meth:`CentralizedMpc.reset` is a real reset: no cached law (but the unconstrained one),
no warm start, a fresh qpOASES instance, no previous plan, zero counters.
"""

from __future__ import annotations

import time

import numpy as np

from pnsmpc.control.protocol import ControllerSpec, ControlStep
from pnsmpc.errors import ControllerConfigError, ModelError
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.mpc.socp import EllipsoidSocp
from pnsmpc.qp.soft import SOFT_METHODS, SoftQp
from pnsmpc.qp.verified import VerifiedQpSolver
from pnsmpc.settings import (
    DEFAULT_QP_SOLVER,
    LAW_CACHE_SIZE,
    MAX_LAW_TRIES,
    SOFT_VERIFIED_MAX_VARIABLES,
    TERMINAL_LEVEL_RTOL,
    VERIFY_TOL,
)

__all__ = ["CentralizedMpc", "DEFAULT_SOLVER", "PATHS"]

DEFAULT_SOLVER = DEFAULT_QP_SOLVER
PATHS = ("active_set_map", "qp", "qp_unpolished", "socp", "soft_qp", "shifted_plan",
         "clipped_equilibrium")


class CentralizedMpc:
    """Centralized MPC controller for an :class:`MpcProblem` (any network size).

    Parameters
    ----------
    problem : MpcProblem
    solver : str
        ``"auto"`` or a ``casadi.conic`` plugin (:data:`pnsmpc.settings.PLUGIN_OPTIONS`).
    cache_size, max_map_tries, tol, solver_options
        Of the :class:`~pnsmpc.qp.verified.VerifiedQpSolver`.
    soft_method : {"auto", "dual", "layer", "clarabel"}
        How the soft re-solve is solved (:class:`pnsmpc.qp.soft.SoftQp`).
    spec : ControllerSpec, optional
        What the controller was built from (:func:`pnsmpc.make_controller` gives it);
        :func:`pnsmpc.simulate_closed_loop` records it.

    Raises
    ------
    ModelError
        ``problem`` not an MpcProblem; ControllerConfigError (a ValueError too) for an
        unknown ``soft_method``, before any work.
    """

    def __init__(self, problem: MpcProblem, solver: str = "auto", *, cache_size: int = LAW_CACHE_SIZE,
                 max_map_tries: int = MAX_LAW_TRIES, tol: float = VERIFY_TOL,
                 solver_options: dict | None = None, soft_method: str = "auto",
                 spec: ControllerSpec | None = None) -> None:
        if not isinstance(problem, MpcProblem):
            raise ModelError(f"problem should be an MpcProblem, not {type(problem).__name__}")
        if soft_method not in SOFT_METHODS:
            raise ControllerConfigError(f"soft_method is {soft_method!r} but should be one of {SOFT_METHODS}")
        self.problem = pb = problem
        self.spec = spec
        self.condensed = build_condensed(problem)
        self.qp = self.condensed.qp
        self.qp_solver = VerifiedQpSolver(self.qp, solver, cache_size=cache_size,
                                          max_law_tries=max_map_tries, tol=tol, options=solver_options)
        self.solver_name = self.qp_solver.solver_name
        # equilibrium check in one mat-vec: [Eu; -Eu; Ex; -Ex] @ load <= [u_up; -u_lo; ...]
        self._Eb = np.vstack((pb.Eu, -pb.Eu, pb.Ex, -pb.Ex))
        self._eb = np.concatenate((pb.u_upper, -pb.u_lower, pb.x_upper, -pb.x_lower))
        self.socp = EllipsoidSocp(self.condensed) if problem.terminal == "ellipsoid" else None
        self._soft: SoftQp | None = None
        self.soft_method = soft_method
        self.tol_verify = float(tol)
        if self.qp.nz + self.qp.ng + self.qp.ne <= SOFT_VERIFIED_MAX_VARIABLES:
            # small enough for the verified soft path: the plugin and the soft re-solve are
            # built now, not in the first step that needs them (4-5 ms on scenario 2)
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
        """The ``casadi.conic`` plugin (:class:`pnsmpc.qp.backend.ConicBackend`) of the QP solver."""
        return self.qp_solver.backend

    def reset(self) -> None:
        """Forget everything learnt from earlier steps (see the module docstring)."""
        self.qp_solver.reset()
        if self._soft is not None:
            self._soft.reset()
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
        if self.socp is not None and self.socp.terminal_value(z, theta) \
                > self.problem.level * (1.0 + TERMINAL_LEVEL_RTOL):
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
            self._soft = SoftQp(self.qp, tol=self.tol_verify, method=self.soft_method)
        return self._soft

    def _fallback(self, theta, load, reason: str, detail: str):
        soft = self._soft_qp().solve(theta)
        extras = {"reason": reason, "detail": detail}
        if soft.found:
            z, max_slack = soft.z, soft.max_slack
            extras.update(max_slack=max_slack, soft_verified=soft.verified,
                          soft_path=soft.solution.path if soft.solution is not None else "clarabel")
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
        theta = pb.theta(x, load, w)
        load = theta[pb.n:pb.n + pb.p]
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
        u_plan = z.reshape(pb.N, pb.m)
        w_plan = None if w is None else np.array(w, dtype=float)
        return ControlStep(u=u_plan[0].copy(), status=status, solve_time=time.perf_counter() - t0,
                           path=path, extras=extras, u_plan=u_plan, multipliers=mult,
                           predict_states=lambda: pb.predict(theta[:pb.n], load, u_plan, w_plan))
