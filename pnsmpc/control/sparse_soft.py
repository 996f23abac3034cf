"""The exact-penalty soft re-solve of the sparse (multiple-shooting) MPC QP.

The soft problem of :mod:`pnsmpc.qp.soft` in the variables of :mod:`pnsmpc.control.sparse`::

    min  1/2 z'H z + g'z + sum_j (rho s_j + c/2 s_j^2) + sum_r (rho t_r + c/2 t_r^2)
    s.t. C_D z = d_D                                    (dynamics: hard)
         lb_j - s_j <= z_j <= ub_j + s_j,  s_j >= 0     (state bounds: soft, one slack each)
         |C_T z - d_T|_r <= t_r,  t_r >= 0              (terminal rows x(N) = xO: soft)
         u_lower <= u(k) <= u_upper                      (input bounds: hard)

The same problem as the condensed one (z = the inputs, the states eliminated): for the same
rho and c both give the same optimum (``tests/test_sparse_mpc.py`` compares it with the
condensed controller's verified soft answer). It is always feasible. It is solved by
Clarabel (interior point, native API, a fresh setup per solve: the updated setup took twice
as long at 100 areas), to its tolerance and **not** KKT-verified, as the condensed
controller's soft re-solve above :data:`pnsmpc.settings.SOFT_VERIFIED_MAX_VARIABLES`
variables; its point is accepted only when it keeps the hard constraints (dynamics and
input bounds) to :data:`pnsmpc.settings.VERIFY_TOL`. About 0.5 s at 100 areas (10 000 variables), 6-7 ms on scenario 2.
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

from pnsmpc.errors import ModelError
from pnsmpc.qp.clarabel_solver import clarabel_settings
from pnsmpc.qp.soft import SoftSolution
from pnsmpc.settings import SOFT_CLARABEL_TOL, SOFT_PENALTY, SOFT_QUADRATIC, VERIFY_TOL

__all__ = ["SparseSoftQp"]


class SparseSoftQp:
    """The soft re-solve of ``min 1/2 z'Hz + g'z, C z = d, lb <= z <= ub`` (module docstring).

    Parameters
    ----------
    H, C : sparse matrices, shapes (nz, nz), (ne, nz)
    lb, ub : ndarray, shape (nz,)
    soft_entries : array of int
        The entries of z whose bounds are soft (the states); the other bounds stay hard.
    terminal_rows : array of int
        The rows of C made soft (x(N) = xO); the other rows stay hard.
    rho : float
        Exact penalty (:data:`pnsmpc.settings.SOFT_PENALTY`).
    quadratic : float, optional
        c; default ``SOFT_QUADRATIC * max(1, max|H|)``.

    Raises
    ------
    ModelError
        ``soft_entries`` or ``terminal_rows`` outside z or the rows of C.
    """

    def __init__(self, H, C, lb, ub, soft_entries, terminal_rows, rho: float = SOFT_PENALTY,
                 quadratic: float | None = None) -> None:
        H, C = sp.csr_matrix(H), sp.csr_matrix(C)
        nz, ne = H.shape[0], C.shape[0]
        S = np.unique(np.asarray(soft_entries, dtype=int))  # sorted: the slack of entry S[i] is i
        T = np.unique(np.asarray(terminal_rows, dtype=int))
        for name, idx, n in (("soft_entries", S, nz), ("terminal_rows", T, ne)):
            if idx.size and not (0 <= idx[0] and idx[-1] < n):
                raise ModelError(f"{name} should index [0, {n}) but holds {idx[0]}..{idx[-1]}")
        D = np.setdiff1d(np.arange(ne), T)
        hard = np.setdiff1d(np.arange(nz), S)
        self.rho = float(rho)
        self.c = SOFT_QUADRATIC * max(1.0, float(abs(H).max())) if quadratic is None else float(quadratic)
        self.nz = nz
        nS, nT = S.size, T.size
        hard_up, hard_lo = hard[np.isfinite(ub[hard])], hard[np.isfinite(lb[hard])]
        soft_up, soft_lo = S[np.isfinite(ub[S])], S[np.isfinite(lb[S])]
        zeros = sp.csr_matrix
        eye_T = sp.identity(nT, format="csr")
        blocks = [
            [C[D], zeros((D.size, nS)), zeros((D.size, nT))],                           # dynamics (zero cone)
            [_select(soft_up, nz), -_select(np.searchsorted(S, soft_up), nS), zeros((soft_up.size, nT))],
            [-_select(soft_lo, nz), -_select(np.searchsorted(S, soft_lo), nS), zeros((soft_lo.size, nT))],
            [C[T], zeros((nT, nS)), -eye_T],                                            # C_T z - t <= d_T
            [-C[T], zeros((nT, nS)), -eye_T],                                           # -C_T z - t <= -d_T
            [zeros((nS + nT, nz)), -sp.identity(nS + nT, format="csr")],               # s, t >= 0
            [_select(hard_up, nz), zeros((hard_up.size, nS + nT))],                    # hard bounds
            [-_select(hard_lo, nz), zeros((hard_lo.size, nS + nT))],
        ]  # rows 2-3: z_j - s_j <= ub_j and -z_j - s_j <= -lb_j
        self._A = sp.vstack([sp.hstack(row, format="csr") for row in blocks], format="csc")
        self._P = sp.triu(sp.block_diag((H, self.c * sp.identity(nS + nT)), format="csc"), format="csc")
        self._cones = [clarabel.ZeroConeT(D.size), clarabel.NonnegativeConeT(self._A.shape[0] - D.size)]
        self._b_fixed = (ub[soft_up], -lb[soft_lo], np.zeros(nS + nT), ub[hard_up], -lb[hard_lo])
        self._D, self._T, self._nS = D, T, nS
        self._C_D, self._hard, self._lb_hard, self._ub_hard = C[D], hard, lb[hard], ub[hard]
        self._settings = clarabel_settings(tol=SOFT_CLARABEL_TOL)

    def solve(self, g: np.ndarray, d: np.ndarray) -> SoftSolution:
        """The soft optimum for the linear term ``g`` and right-hand side ``d`` of the hard QP:
        ``z`` (its hard bounds' round-off clipped) and ``max_slack``. Not KKT-verified; found
        only when Clarabel says ``Solved`` and the point keeps the dynamics and the hard
        bounds (:meth:`_hard_ok`)."""
        b = np.concatenate((d[self._D], self._b_fixed[0], self._b_fixed[1], d[self._T], -d[self._T],
                            *self._b_fixed[2:]))
        q = np.concatenate((g, np.full(self._nS + self._T.size, self.rho)))
        res = clarabel.DefaultSolver(self._P, q, self._A, b, self._cones, self._settings).solve()
        v = np.array(res.x)
        if res.status != clarabel.SolverStatus.Solved or not np.all(np.isfinite(v)) or not self._hard_ok(v, d):
            return SoftSolution(False, None, np.inf, False)
        z = v[:self.nz].copy()
        z[self._hard] = np.clip(z[self._hard], self._lb_hard, self._ub_hard)
        return SoftSolution(True, z, float(v[self.nz:].max(initial=0.0)), False)

    def _hard_ok(self, v: np.ndarray, d: np.ndarray) -> bool:
        """Clarabel's point keeps the hard constraints (dynamics, hard bounds) to VERIFY_TOL
        (times max(1, max|d|) for the dynamics): measured 1e-14 at 100 areas."""
        z = v[:self.nz]
        dyn = float(np.abs(self._C_D @ z - d[self._D]).max(initial=0.0))
        zh = z[self._hard]
        out = max(float(np.max(zh - self._ub_hard, initial=0.0)), float(np.max(self._lb_hard - zh, initial=0.0)))
        return dyn <= VERIFY_TOL * max(1.0, float(np.abs(d).max(initial=0.0))) and out <= VERIFY_TOL


def _select(idx: np.ndarray, n: int) -> sp.csr_matrix:
    """Rows e_k' (k in ``idx``) of the n x n identity."""
    return sp.csr_matrix((np.ones(idx.size), (np.arange(idx.size), idx)), shape=(idx.size, n))
