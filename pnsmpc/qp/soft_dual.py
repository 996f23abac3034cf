"""The exact-penalty soft QP of :mod:`pnsmpc.qp.soft` by a dual active-set method in z.

The soft problem (:func:`pnsmpc.qp.soft.soften`) of a QP with H positive definite::

    min  1/2 z'H z + g(theta)'z + sum_i (rho s_i + c/2 s_i^2)
    s.t. lbz <= z <= ubz                              (hard)
         a_k'z - s_sigma(k) <= b_k(theta)             (soft rows: the two sides of a general
         s >= 0                                         row, of an equality, share one slack)

is solved by Goldfarb & Idnani's dual active-set method on the *full* problem in v = (z, s),
but with the slack bounds s_i >= 0 eliminated from the working set: a slack is either
*fixed* (its bound active, s_i = 0, multiplier mu_i = rho - sum of the multipliers of its
active rows, >= 0) or *free* (s_i = -(rho - sum ...)/c, >= 0). All slacks fixed and no row
active is dual feasible (mu = rho): the cold start. A warm start ``(W, free)`` (an earlier
answer's, or DAQP's active set) is made dual feasible first (rows with a negative multiplier
dropped, fixed slacks with a negative mu_i freed). The working set W holds only the active z
bounds and soft rows (30-70 on scenario 2; with the ~90 zero-slack bounds in it, as in a
generic dual active-set method, the updates cost 4x more and left residuals ~1e-5 at the
multipliers ~rho = 1e6).

With the free slacks F, the dual Hessian of the rows is ``M_F = A H^-1 A' + (1/c) sum_{i in
F} u_i u_i'`` (u_i: the rows of slack i): freeing or fixing a slack is a rank-one change of
M_F, applied to the Schur complement's inverse by Sherman-Morrison. Each step adds the most
violated constraint (a row, or the bound of a free slack that went negative) along the dual
path; a row whose multiplier reaches zero is dropped, a fixed slack whose mu_i reaches zero
is freed. The Schur complement updates by bordering are those of the sparse MPC's solver
(:class:`pnsmpc.qp.sparse_box.SchurWorkingSet`).

The final working set's multipliers are recomputed from scratch with one refinement step,
mapped to v = (z, s, t) and CasADi's convention of the soft QP, and verified by its
:meth:`~pnsmpc.qp.parametric.ParametricQp.kkt_residual`: only a verified answer is
``"optimal"``.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from pnsmpc.errors import ModelError
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.solution import QpSolution
from pnsmpc.qp.sparse_box import DEPENDENCE_TOL, FEASIBILITY_TOL, SchurWorkingSet
from pnsmpc.settings import ACTIVE_MULTIPLIER_TOL, SOFT_DUAL_DRIFT_TOL, VERIFY_TOL

__all__ = ["SoftDualSolver"]


class SoftDualSolver:
    """Dual active-set solver of the soft QP of ``qp`` (see the module docstring).

    Parameters
    ----------
    qp : ParametricQp
        The hard QP, H positive definite (:class:`ModelError` otherwise).
    soft : ParametricQp
        Its soft QP ``soften(qp, rho, quadratic)`` (the answer is verified on it).
    rho, quadratic : float
        The penalty rho and c > 0 of ``soft``.
    tol : float
        Verification tolerance.
    max_iterations : int, optional
        Steps per solve; default ``2 * (rows + slacks) + 50``.
    """

    def __init__(self, qp: ParametricQp, soft: ParametricQp, rho: float, quadratic: float,
                 tol: float = VERIFY_TOL, max_iterations: int | None = None) -> None:
        if not quadratic > 0:
            raise ModelError(f"quadratic is {quadratic} but should be > 0")
        chol = qp.cholesky()
        self.qp, self.soft, self.tol = qp, soft, float(tol)
        self.rho, self.c = float(rho), float(quadratic)
        A, b0, bth, self.slack, self._n_hard, self._bound_var, self._bound_sign = _soft_rows(qp)
        self.n_rows, self.n_slack = b0.size, qp.ng + qp.ne
        self._A, self._b0, self._bth = A, b0, bth
        self._HiAt = sla.cho_solve(chol, A.T, check_finite=False)  # H^-1 A'
        Mz = A @ self._HiAt
        self._Mz = 0.5 * (Mz + Mz.T)
        self._Z0 = -sla.cho_solve(chol, np.hstack((qp.F, qp.f[:, None])), check_finite=False)
        self._Y0 = A @ self._Z0 - np.hstack((bth, b0[:, None]))  # a_k'z0 - b_k, of theta1
        soft_rows = np.flatnonzero(self.slack >= 0)
        self._members = [soft_rows[self.slack[soft_rows] == i] for i in range(self.n_slack)]
        self.max_iterations = (2 * (self.n_rows + self.n_slack) + 50 if max_iterations is None
                               else int(max_iterations))

    # ------------------------------------------------------------------ the working set
    def _column(self, k: int, free: np.ndarray) -> np.ndarray:
        """Column k of M_F at every row."""
        col = self._Mz[:, k].copy()
        i = self.slack[k]
        if i >= 0 and free[i]:
            col[self._members[i]] += 1.0 / self.c
        return col

    def _rank_one(self, ws: SchurWorkingSet, i: int, sign: float) -> None:
        """Free (sign +1) or fix (sign -1) slack i: M_F += sign/c u_i u_i' in the columns of
        ws and in the inverse of its Schur complement."""
        rows = self._members[i]
        pos = [n for n, k in enumerate(ws.ks) if self.slack[k] == i]
        if not pos:
            return
        delta = sign / self.c
        for n in pos:
            ws.Yb[rows, n] += delta
        if ws.Sinv is None:  # not formed yet (see _inverse)
            return
        w = np.zeros(len(ws.ks))
        w[pos] = 1.0
        sw = ws.Sinv @ w
        ws.Sinv = ws.Sinv - np.outer(sw, sw) * (delta / (1.0 + delta * (w @ sw)))

    def _per_slack(self, sl: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Sum of ``values`` (one per active row, whose slacks are ``sl``; -1: hard) over the
        rows of each slack."""
        on = sl >= 0
        return np.bincount(sl[on], weights=values[on], minlength=self.n_slack)

    def _q(self, ws: SchurWorkingSet, ks: np.ndarray | None = None) -> np.ndarray:
        """rho - (multipliers of the active rows of each slack): mu_i of a fixed slack, -c s_i
        of a free one (``ks``: ws.ks as an array, when at hand)."""
        ks = np.array(ws.ks, dtype=np.intp) if ks is None else ks
        return self.rho - self._per_slack(self.slack[ks], ws.mu)

    # ------------------------------------------------------------------ iterations
    def _blocking(self, ws: SchurWorkingSet, sl: np.ndarray, free: np.ndarray, a: np.ndarray, i_p: int,
                  mu_p: float):
        """Step lengths to the first active row whose multiplier reaches 0 (multipliers move by
        -a per unit step) and to the first fixed slack whose mu_i reaches 0: (t, row position,
        t, slack). ``sl``: the slacks of the active rows (-1: hard)."""
        t_r, r_blk = np.inf, -1
        if a.size:
            ratio = np.divide(ws.mu, a, out=np.full(a.size, np.inf), where=a > 0)
            r_blk = int(np.argmin(ratio))
            t_r = float(ratio[r_blk])
        dq = self._per_slack(sl, a)
        if i_p >= 0:
            dq[i_p] -= 1.0
        blocks = (dq < 0) & ~free
        if not blocks.any():
            return t_r, r_blk, np.inf, -1
        q = self.rho - self._per_slack(sl, ws.mu)
        if i_p >= 0:
            q[i_p] -= mu_p
        ratio = np.divide(np.maximum(q, 0.0), -dq, out=np.full(self.n_slack, np.inf), where=blocks)
        s_blk = int(np.argmin(ratio))
        return t_r, r_blk, float(ratio[s_blk]), s_blk

    def _mark_free(self, free: np.ndarray, y0F: np.ndarray, i: int, value: bool) -> None:
        """Free (or fix) slack i in ``free`` and in the row values y0F (its rows move by rho/c)."""
        free[i] = value
        y0F[self._members[i]] += (self.rho if value else -self.rho) / self.c

    def _set_free(self, ws: SchurWorkingSet, free: np.ndarray, y0F: np.ndarray, i: int, value: bool) -> None:
        self._mark_free(free, y0F, i, value)
        self._rank_one(ws, i, 1.0 if value else -1.0)

    def _step(self, ws: SchurWorkingSet, free: np.ndarray, y0F: np.ndarray, p: int, value: float) -> bool:
        """Add constraint p (a row k >= 0, or the bound of free slack ~p) along the dual path."""
        if not self._inverse(ws):
            return False
        is_row = p >= 0
        i_p = int(self.slack[p]) if is_row else ~p
        mu_p = 0.0
        inv_c = 1.0 / self.c
        while True:
            sl = self.slack[np.array(ws.ks, dtype=np.intp)]
            if is_row:
                m = ws.Yb[p, :]
                m_pp = self._Mz[p, p] + (inv_c if i_p >= 0 and free[i_p] else 0.0)
            else:
                m = (sl == i_p) * inv_c
                m_pp = inv_c
            a = ws.Sinv @ m
            sigma = float(m_pp - m @ a)
            dep = sigma <= DEPENDENCE_TOL * m_pp
            t_full = np.inf if dep else value / sigma
            t_r, r_blk, t_s, s_blk = self._blocking(ws, sl, free, a, i_p, mu_p)
            t = min(t_full, t_r, t_s)
            if not np.isfinite(t):
                return False
            ws.mu = ws.mu - t * a
            mu_p += t
            if not dep:
                value -= t * sigma
            if t_r == t < t_full:
                ws.drop(r_blk)
            elif t_s == t < t_full:
                self._set_free(ws, free, y0F, s_blk, True)
            elif is_row:
                ws.append(p, 1, 0.0, self._column(p, free), mu_p, a, sigma)
                return True
            else:
                self._set_free(ws, free, y0F, i_p, False)
                return True

    def _most_violated(self, ws: SchurWorkingSet, free: np.ndarray, y0F: np.ndarray) -> tuple[int, float, float]:
        """(constraint, violation, drift): a row k >= 0 (value > 0) or ~i for a free slack
        i < 0; drift is the largest |value| of the active rows (zero in exact arithmetic)."""
        ks = np.array(ws.ks, dtype=np.intp)
        y = y0F - ws.Yb @ ws.mu if ks.size else y0F.copy()
        drift = float(np.abs(y[ks]).max(initial=0.0))
        y[ks] = -np.inf
        k = int(np.argmax(y))
        if free.any():
            neg = np.where(free, self._q(ws, ks=ks) / self.c, -np.inf)  # -s_i of the free slacks
            i = int(np.argmax(neg))
            if neg[i] > y[k]:
                return ~i, float(neg[i]), drift
        return k, float(y[k]), drift

    @staticmethod
    def _factor(ws: SchurWorkingSet):
        """Cholesky factor of the Schur complement S_W (LAPACK), or None when not positive definite."""
        S = ws.Yb[ws.ks, :]
        c, info = lapack.dpotrf(0.5 * (S + S.T), lower=1)
        return (c, S) if info == 0 else None

    def _refresh(self, ws: SchurWorkingSet, y0F: np.ndarray) -> bool:
        """The multipliers mu = S_W^-1 y0F_W from scratch (Cholesky solve, one refinement
        step: the updated inverse alone leaves residuals ~cond(S) eps |mu|); the inverse is
        formed only when a step needs it (:meth:`_inverse`). False when S_W is not positive
        definite (dependent rows)."""
        fac = self._factor(ws)
        if fac is None:
            return False
        c, S = fac
        rhs = y0F[ws.ks]
        mu = lapack.dpotrs(c, rhs, lower=1)[0]
        ws.mu = mu + lapack.dpotrs(c, rhs - S @ mu, lower=1)[0]
        ws.Sinv = None
        return True

    def _inverse(self, ws: SchurWorkingSet) -> bool:
        """Form S_W^-1 (for the bordering updates of the steps) if it is not there."""
        if ws.Sinv is not None or not ws.ks:
            if not ws.ks:
                ws.Sinv = np.zeros((0, 0))
            return True
        fac = self._factor(ws)
        if fac is None:
            return False
        # S^-1 = L^-T L^-1 by the triangular inverse: LAPACK's dpotri took ~6 ms per call
        # (against 0.07 ms) with OpenBLAS's default threads on the loaded 2-core machine
        Linv, info = lapack.dtrtri(np.tril(fac[0]), lower=1)
        if info != 0:
            return False
        ws.Sinv = Linv.T @ Linv
        return True

    def _restore(self, ws: SchurWorkingSet, free: np.ndarray, y0F: np.ndarray) -> int:
        """Multipliers of ws afresh, then dual feasibility: drop every row with a negative
        multiplier and free every fixed slack with a negative mu_i, rebuild, until none is
        negative. Returns the number of changes."""
        changes = 0
        while ws.ks:
            if not self._refresh(ws, y0F):
                return -1
            bad_rows = ws.mu < 0.0
            bad_slacks = np.flatnonzero(~free & (self._q(ws) < 0.0))
            if not bad_rows.any() and not bad_slacks.size:
                break
            changes += int(bad_rows.sum()) + bad_slacks.size
            for i in bad_slacks:
                self._mark_free(free, y0F, i, True)
            self._rebuild(ws, free, [k for k, bad in zip(ws.ks, bad_rows) if not bad])
        return changes

    def _rebuild(self, ws: SchurWorkingSet, free: np.ndarray, W) -> None:
        """ws holding the rows W (its columns for the free slacks ``free``; no inverse yet)."""
        ws.side[ws.ks] = 0
        ws.ks = [int(k) for k in W]
        ws.side[ws.ks], ws.target[ws.ks] = 1, 0.0
        idx = np.asarray(ws.ks, dtype=int)
        ws.Yb = self._Mz[:, idx]  # a copy (fancy indexing)
        sl = self.slack[idx]
        on = sl >= 0
        on[on] = free[sl[on]]
        if on.any():  # columns of free-slack rows: + 1/c at the rows sharing the slack
            ws.Yb[:, on] += (self.slack[:, None] == sl[None, on]) / self.c
        ws.Sinv, ws.mu = None, np.zeros(idx.size)

    def _load(self, ws: SchurWorkingSet, free: np.ndarray, y0F: np.ndarray, W, F) -> int:
        """Start from the rows W (linearly independent) and free slacks F of an earlier answer."""
        for i in np.flatnonzero(F):
            self._mark_free(free, y0F, i, True)
        self._rebuild(ws, free, W)
        return self._restore(ws, free, y0F)

    def working_set_of(self, sol: QpSolution) -> tuple[tuple[int, ...], np.ndarray]:
        """``(W, free)`` of a verified answer of the soft QP (e.g. DAQP's): the rows whose
        multiplier is positive (beyond ACTIVE_MULTIPLIER_TOL * max(1, max|multiplier|)) and
        the slacks above FEASIBILITY_TOL; a warm start for :meth:`solve`."""
        nz, nb = self.qp.nz, self._n_hard
        lam_x, lam_a = sol.lam_x, sol.lam_a
        cut = ACTIVE_MULTIPLIER_TOL * max(1.0, float(np.abs(lam_x).max(initial=0.0)),
                                          float(np.abs(lam_a).max(initial=0.0)))
        hard = np.flatnonzero(self._bound_sign * lam_x[self._bound_var] > cut)
        soft = nb + np.flatnonzero(lam_a > cut)
        return tuple(int(k) for k in np.concatenate((hard, soft))), sol.z[nz:] > FEASIBILITY_TOL

    def start_violations(self, theta: np.ndarray) -> np.ndarray:
        """Rows violated at the unconstrained optimum with all slacks zero (boolean)."""
        return self._Y0 @ np.append(theta, 1.0) > FEASIBILITY_TOL

    def solve(self, theta: np.ndarray, warm: tuple | None = None) -> QpSolution:
        """The verified optimum of the soft QP at ``theta`` (QpSolution in v = (z, s, t)).

        ``warm``: ``(W, free)`` of an earlier answer (its ``extras["working_set"]``) to start
        from (made dual feasible first); by default all slacks fixed and no row active.
        """
        t0 = time.perf_counter()
        theta1 = np.append(theta, 1.0)
        y0F = self._Y0 @ theta1  # row values at the unconstrained z, all slacks fixed
        free = np.zeros(self.n_slack, dtype=bool)
        ws = SchurWorkingSet(self.n_rows)
        its, fresh = 0, warm is not None
        if warm is not None:
            its = self._load(ws, free, y0F, *warm)
            if its < 0:  # dependent warm rows: a cold start
                its, fresh, free[:], y0F = 0, False, False, self._Y0 @ theta1
                ws = SchurWorkingSet(self.n_rows)
        status = "max_iterations"
        drift_tol = SOFT_DUAL_DRIFT_TOL * max(1.0, float(np.abs(y0F).max()))
        while its < self.max_iterations:
            p, viol, drift = self._most_violated(ws, free, y0F)
            if drift > drift_tol and not fresh:  # the updated inverse lost accuracy: afresh
                changes = self._restore(ws, free, y0F)
                if changes < 0:
                    status = "singular"
                    break
                its, fresh = its + changes + 1, True
                continue
            if viol <= FEASIBILITY_TOL:
                status = "optimal"
                break
            its += 1
            fresh = False
            if not self._step(ws, free, y0F, p, viol):
                status = "infeasible"
                break
        return self._answer(theta, theta1, ws, free, y0F, status, its, t0, fresh)

    def _answer(self, theta, theta1, ws, free, y0F, status, its, t0, fresh) -> QpSolution:
        """Multipliers of the final set afresh (unless just computed) and refined on the
        original rows, the soft QP's (v, lam), KKT check."""
        W = np.asarray(ws.ks, dtype=int)
        z0 = self._Z0 @ theta1
        lam = np.zeros(0)
        fac = self._factor(ws) if W.size else None
        if fac is not None:
            if not fresh:
                self._refresh(ws, y0F)
            lam = ws.mu
            A_W, b_W = self._A[W], self._b0[W] + self._bth[W] @ theta
            soft_W = np.flatnonzero(self.slack[W] >= 0)
            soft_W = soft_W[free[self.slack[W[soft_W]]]]  # active rows of free slacks
            for _ in range(2):  # Newton on the active rows' residuals, from the original data
                z, s = self._primal(z0, W, lam, free)
                res = A_W @ z - b_W
                res[soft_W] -= s[self.slack[W[soft_W]]]
                lam = lam + lapack.dpotrs(fac[0], res, lower=1)[0]
        ws.mu = lam
        z, s = self._primal(z0, W, lam, free)
        q = self._q(ws)
        v = np.concatenate((z, np.where(free, np.maximum(s, 0.0), 0.0)))
        soft, nz = self.soft, self.qp.nz
        lam_x = np.zeros(soft.nz)
        is_hard = self.slack[W] < 0
        np.add.at(lam_x, self._bound_var[W[is_hard]], self._bound_sign[W[is_hard]] * lam[is_hard])
        lam_x[nz:] = np.where(free, 0.0, -np.maximum(q, 0.0))
        lam_a = np.zeros(soft.ng)
        rows_soft = W[self.slack[W] >= 0]
        lam_a[rows_soft - self._n_hard] = lam[self.slack[W] >= 0]
        kkt = soft.kkt_residual(theta, v, lam_x, lam_a)
        found = status == "optimal" and kkt <= self.tol
        extras = {"solver_status": f"soft dual active set: {status} (KKT residual {kkt:.2e})",
                  "iterations": its, "polished": False, "free_slacks": int(free.sum()),
                  "working_set": (tuple(int(k) for k in W), free & (s > FEASIBILITY_TOL))}
        return QpSolution(found, "optimal" if found else "solver_failed", v, lam_x, lam_a, None,
                          kkt if found else np.inf, "dual_active_set" if found else None,
                          time.perf_counter() - t0, extras)

    def _primal(self, z0, W, lam, free):
        """z = z0 - H^-1 A_W' lam and the slacks s_i = -(rho - sum lam of its rows)/c."""
        z = z0 - self._HiAt[:, W] @ lam if W.size else z0.copy()
        on = self.slack[W] >= 0
        tot = np.bincount(self.slack[W][on], weights=lam[on], minlength=self.n_slack)
        return z, (tot - self.rho) / self.c


def _soft_rows(qp: ParametricQp):
    """(A, b0, bth, slack, n_bound, bound variable, bound sign) of the one-sided rows: the
    hard bound rows of :attr:`ParametricQp.rows` (slack -1), then the general rows' sides
    and the equalities' two sides in the order of ``soften``'s rows (slack i for general
    row i, ng + j for equality j)."""
    rows, nz, ne = qp.rows, qp.nz, qp.ne
    nb = rows.n_bound
    src, sign = rows.source, rows.sign
    A = np.vstack((np.zeros((nb, nz)), sign[nb:, None] * qp.A[src[nb:] - nz], qp.Aeq, -qp.Aeq))
    A[np.arange(nb), src[:nb]] = sign[:nb]
    bth = np.vstack((np.zeros((nb, qp.nth)), sign[nb:, None] * qp.Ath[src[nb:] - nz], qp.Eeq, -qp.Eeq))
    b0 = np.concatenate((rows.b0, qp.beq, -qp.beq))
    slack = np.concatenate((np.full(nb, -1), src[nb:] - nz, qp.ng + np.arange(ne), qp.ng + np.arange(ne)))
    return A, b0, bth, slack.astype(int), nb, src[:nb].astype(int), sign[:nb].astype(float)
