"""Exact handling of the ellipsoidal terminal set X_f = {x : (x-xO)'S(x-xO) <= level}.

The controller first solves the QP without the ellipsoid; when its x(N) lies in X_f
that point is the optimum of the full problem (a relaxation's optimum that is feasible).
Otherwise the ellipsoid is active and :class:`EllipsoidSocp` solves the second-order-cone
problem with Clarabel (native API, condensed data), then *polishes* it: Newton's method
on the KKT equations of the active set (linear rows W held with equality, ellipsoid
held with equality, multipliers lam_W and mu)::

    H z + F th + Ain_W' lam + 2 mu T'S d = 0,   Ain_W z = b_W(th),   d'S d = level,
    d = T z + Tth th,

followed by a full KKT check (signs of lam and mu, all slacks).  The polished point is
exact to ~1e-12.  Clarabel's point (``Solved`` or ``AlmostSolved``) is only the start of the
polish: when polishing fails, no point is returned (the controller falls back and says so).
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from pnsmpc.mpc.condensed import CondensedQp
from pnsmpc.qp.clarabel_solver import clarabel_settings, clarabel_solve
from pnsmpc.settings import POLISH_ACCEPT_TOL, POLISH_ITERATIONS, POLISH_TOL, SIGN_TOL, TIGHT_SLACK_TOL

__all__ = ["EllipsoidSocp", "SocpResult"]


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

    def solve(self, theta: np.ndarray) -> SocpResult:
        """Clarabel, then polishing; ``ok`` only for a verified polished point."""
        qp, rows = self.qp, self.qp.rows
        b = np.concatenate((rows.b0 + rows.bth @ theta, [np.sqrt(self.level)],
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
        mu0 = y[r] / (2.0 * np.sqrt(self.level))
        res = self.polish(theta, z, W, y[list(W)] if W else np.zeros(0), mu0)
        if res is not None:
            return res
        # Polishing failed: the interior-point point is feasible at best, not verified optimal,
        # so it is not accepted (the controller falls back and says so).
        primal = max(0.0, -slack.min(initial=0.0), self.terminal_value(z, theta) - self.level)
        return SocpResult(False, z, False, status + " (polishing failed)", W, residual=primal)

    def polish(self, theta, z, W, lam, mu, iters: int = POLISH_ITERATIONS, tol: float = POLISH_TOL):
        """Newton on the active-set KKT equations; None unless the result verifies."""
        qp, rows, cq = self.qp, self.qp.rows, self.condensed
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
            r3 = d @ Sd - self.level
            res = max(np.abs(r1).max() / (1.0 + np.abs(g0).max()), np.abs(r2).max(initial=0.0),
                      abs(r3) / self.level)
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
