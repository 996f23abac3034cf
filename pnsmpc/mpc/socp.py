"""Exact handling of the ellipsoidal terminal set X_f = {x : (x-xO)'S(x-xO) <= level}.

:class:`CondensedSolver` first solves the QP without the ellipsoid (verified,
:class:`~pnsmpc.qp.verified.VerifiedQpSolver`); when its x(N) lies in X_f that point is the
optimum of the full problem (a relaxation's optimum that is feasible). Otherwise the
ellipsoid is active and :class:`EllipsoidSocp` solves the second-order-cone problem with
Clarabel (native API, condensed data), then *polishes* it: Newton's method
on the KKT equations of the active set (linear rows W held with equality, ellipsoid
held with equality, multipliers lam_W and mu)::

    H z + F th + Ain_W' lam + 2 mu T'S d = 0,   Ain_W z = b_W(th),   d'S d = level,
    d = T z + Tth th,

followed by a full KKT check (signs of lam and mu, all slacks).  The polished point is
exact to ~1e-12.  Clarabel's point (``Solved`` or ``AlmostSolved``) is only the start of the
polish: when polishing fails, no point is returned (the controller falls back and says so).
The level may change from one solve to the next (a distributed controller's local levels).
Why the relaxation's optimum is the optimum when it lies in X_f, and why the ellipsoid is
active otherwise: ``docs/theory/ellipsoid_socp.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from pnsmpc.mpc.condensed import CondensedQp
from pnsmpc.qp.clarabel_solver import clarabel_settings, clarabel_solve
from pnsmpc.qp.solution import QpSolution
from pnsmpc.qp.verified import VerifiedQpSolver
from pnsmpc.settings import (
    LAW_CACHE_SIZE,
    MAX_LAW_TRIES,
    POLISH_ACCEPT_TOL,
    POLISH_ITERATIONS,
    POLISH_TOL,
    SIGN_TOL,
    TERMINAL_LEVEL_RTOL,
    TIGHT_SLACK_TOL,
    VERIFY_TOL,
)

__all__ = ["CondensedSolver", "EllipsoidSocp", "SocpResult"]


@dataclass
class SocpResult:
    """Answer of :meth:`EllipsoidSocp.solve`: ``z`` verified when ``ok``; ``lam`` (rows ``W``)
    and ``mu`` (ellipsoid) are the multipliers of the polished point."""

    ok: bool
    z: np.ndarray | None
    polished: bool
    status: str
    W: tuple[int, ...] = ()
    lam: np.ndarray | None = None
    mu: float = 0.0
    residual: float = np.inf


class EllipsoidSocp:
    """SOCP of the condensed problem with the ellipsoidal terminal set."""

    def __init__(self, condensed: CondensedQp) -> None:
        pb = condensed.problem
        self.condensed = condensed
        self.qp = qp = condensed.qp
        rows = qp.rows
        self.S = pb.S
        self.level = pb.level
        self.Lc = np.linalg.cholesky(pb.S + 1e-300 * np.eye(pb.n))  # S = Lc Lc'
        nz, r = qp.nz, rows.count
        A = np.vstack((rows.Ain, np.zeros((1, nz)), -self.Lc.T @ condensed.T))
        self._A = sp.csc_matrix(A)
        self._P = sp.csc_matrix(np.triu(qp.H))
        self._cones = [clarabel.NonnegativeConeT(r), clarabel.SecondOrderConeT(pb.n + 1)]
        self._settings = clarabel_settings()
        # built once, on the data at theta = 0 (its equilibration is then representative);
        # each solve only updates q and b (P, A and the cones never change)
        b0 = np.concatenate((rows.b0, [np.sqrt(self.level)], np.zeros(pb.n)))
        self._solver = clarabel.DefaultSolver(self._P, np.zeros(nz), self._A, b0, self._cones, self._settings)
        self.TST = condensed.T.T @ pb.S @ condensed.T

    def terminal_value(self, z: np.ndarray, theta: np.ndarray) -> float:
        """(x(N) - xO)' S (x(N) - xO) of the plan z at theta."""
        d = self.condensed.T @ z + self.condensed.Tth @ theta
        return float(d @ self.S @ d)

    def solve(self, theta: np.ndarray, level: float | None = None) -> SocpResult:
        """Clarabel, then polishing; ``ok`` only for a verified polished point.

        ``level``: of the ellipsoid at this solve (default the problem's).
        """
        qp, rows = self.qp, self.qp.rows
        level = self.level if level is None else float(level)
        b = np.concatenate((rows.b0 + rows.bth @ theta, [np.sqrt(level)],
                            self.Lc.T @ (self.condensed.Tth @ theta)))
        sol = clarabel_solve(self._solver, self._P, qp.gradient(theta), self._A, b, self._cones,
                             self._settings)
        status = str(sol.status)
        # an AlmostSolved point is only a starting point: it is accepted after polishing,
        # which verifies the KKT conditions itself, never as it stands
        if sol.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
            return SocpResult(False, None, False, status)
        z = np.array(sol.x)
        y = np.array(sol.z)
        r = rows.count
        slack = rows.b0 + rows.bth @ theta - rows.Ain @ z
        W = tuple(int(i) for i in np.flatnonzero((slack <= TIGHT_SLACK_TOL) & (y[:r] > SIGN_TOL)))
        mu0 = y[r] / (2.0 * np.sqrt(level))
        res = self.polish(theta, z, W, y[list(W)] if W else np.zeros(0), mu0, level=level)
        if res is not None:
            return res
        # Polishing failed: the interior-point point is feasible at best, not verified optimal,
        # so it is not accepted (the controller falls back and says so).
        primal = max(0.0, -slack.min(initial=0.0), self.terminal_value(z, theta) - level)
        return SocpResult(False, z, False, status + " (polishing failed)", W, residual=primal)

    def polish(self, theta, z, W, lam, mu, iters: int = POLISH_ITERATIONS, tol: float = POLISH_TOL,
               level: float | None = None):
        """Newton on the active-set KKT equations; None unless the result verifies."""
        qp, rows, cq = self.qp, self.qp.rows, self.condensed
        level = self.level if level is None else float(level)
        idx = np.array(W, dtype=int)
        Aw = rows.Ain[idx]
        nz, nw = qp.nz, idx.size
        g0 = qp.gradient(theta)
        lam = np.array(lam, dtype=float)
        for _ in range(iters):
            d = cq.T @ z + cq.Tth @ theta
            Sd = self.S @ d
            gq = 2.0 * (cq.T.T @ Sd)
            r1 = qp.H @ z + g0 + Aw.T @ lam + mu * gq
            r2 = Aw @ z - (rows.b0[idx] + rows.bth[idx] @ theta)
            r3 = d @ Sd - level
            res = max(np.abs(r1).max() / (1.0 + np.abs(g0).max()), np.abs(r2).max(initial=0.0),
                      abs(r3) / level)
            if res <= tol:
                break
            K = np.zeros((nz + nw + 1, nz + nw + 1))
            K[:nz, :nz] = qp.H + 2.0 * mu * self.TST
            K[:nz, nz:nz + nw] = Aw.T
            K[nz:nz + nw, :nz] = Aw
            K[:nz, -1] = gq
            K[-1, :nz] = gq
            try:
                step = np.linalg.solve(K, -np.concatenate((r1, r2, [r3])))
            except np.linalg.LinAlgError:
                return None
            z = z + step[:nz]
            lam = lam + step[nz:nz + nw]
            mu = mu + step[-1]
        slack = rows.b0 + rows.bth @ theta - rows.Ain @ z
        if not (res <= POLISH_ACCEPT_TOL and slack.min(initial=0.0) >= -SIGN_TOL
                and lam.min(initial=0.0) >= -SIGN_TOL and mu >= -SIGN_TOL):
            return None
        return SocpResult(True, z, True, "polished", W, lam, float(mu), float(res))


class CondensedSolver:
    """Verified optimum of a condensed problem, its ellipsoidal terminal set included.

    The QP (without the ellipsoid) by :class:`~pnsmpc.qp.verified.VerifiedQpSolver`; for
    the terminal "ellipsoid", when its x(N) leaves X_f (by more than
    :data:`~pnsmpc.settings.TERMINAL_LEVEL_RTOL`), :class:`EllipsoidSocp` (built on first
    need).

    Parameters
    ----------
    condensed : CondensedQp
    solver : str
        The QP solver, ``"auto"`` or ``"daqp"`` (DAQP, :data:`pnsmpc.qp.backend.QP_SOLVER`).
    tol, cache_size, max_law_tries
        Of the :class:`~pnsmpc.qp.verified.VerifiedQpSolver`.
    """

    def __init__(self, condensed: CondensedQp, solver: str = "auto", *, tol: float = VERIFY_TOL,
                 cache_size: int = LAW_CACHE_SIZE, max_law_tries: int = MAX_LAW_TRIES) -> None:
        self.condensed = condensed
        self.qp_solver = VerifiedQpSolver(condensed.qp, solver, cache_size=cache_size,
                                          max_law_tries=max_law_tries, tol=tol)
        self._socp: EllipsoidSocp | None = None

    @property
    def socp(self) -> EllipsoidSocp:
        """The SOCP of the terminal ellipsoid (built on first use)."""
        if self._socp is None:
            self._socp = EllipsoidSocp(self.condensed)
        return self._socp

    def reset(self) -> None:
        """Forget the cached laws and the plugin's warm start (:meth:`VerifiedQpSolver.reset`)."""
        self.qp_solver.reset()

    def terminal_value(self, z: np.ndarray, theta: np.ndarray) -> float:
        """(x(N) - xO)' S (x(N) - xO) of the plan z at theta."""
        d = self.condensed.T @ z + self.condensed.Tth @ theta
        return float(d @ self.condensed.problem.S @ d)

    def solve(self, theta: np.ndarray, level: float | None = None) -> QpSolution:
        """The verified optimum at ``theta`` with the ellipsoid of ``level`` (default the
        problem's); ``path`` is the QP's or ``"socp"`` (``extras["mu"]``: the ellipsoid's
        multiplier). Not found: ``status`` ``"infeasible"`` or ``"solver_failed"``,
        ``extras["detail"]`` the solver's words."""
        sol = self.qp_solver.solve(theta)
        if not sol.found:
            return QpSolution(False, sol.status, None, extras={"detail": sol.extras.get("solver_status", "")})
        pb = self.condensed.problem
        level = pb.level if level is None else float(level)
        if pb.terminal != "ellipsoid" or self.terminal_value(sol.z, theta) <= level * (1.0 + TERMINAL_LEVEL_RTOL):
            return sol
        if not level > 0.0:
            return QpSolution(False, "solver_failed", None, extras={"detail": f"terminal level {level!r} is not > 0"})
        res = self.socp.solve(theta, level)
        if not res.ok:
            status = "infeasible" if "infeas" in res.status.lower() else "solver_failed"
            return QpSolution(False, status, None, extras={"detail": res.status})
        qp = self.condensed.qp
        lam_x, lam_a = qp.multipliers(res.W, res.lam, np.zeros(qp.ne))
        return QpSolution(True, "optimal", res.z, lam_x, lam_a, res.W, res.residual, "socp",
                          extras={"polished": res.polished, "mu": res.mu})
