"""Explicit (affine) solution of the condensed QP for a fixed active set.

For an active set W (indices of one-sided rows held as equalities) the KKT system::

    [ H    C' ] [ z   ]   [ -F theta               ]
    [ C    0  ] [ mult] = [ Eeq theta ; b0_W + bth_W theta ],   C = [Aeq; Ain_W]

has a solution that is affine in theta1 = (theta, 1).  It is factorized once per
active set (with one step of iterative refinement) and kept in a small LRU cache;
one matrix-vector product then gives z, the slacks of *all* rows and the multipliers.
The point is the optimum exactly when the slacks are >= 0 and the inequality
multipliers are >= 0 (H is positive definite, so the optimum is unique).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from pnsmpc.condensed import CondensedQp


@dataclass
class AffineLaw:
    """The affine KKT solution of one active set."""

    W: tuple[int, ...]
    P: np.ndarray  # (nz + r + ne + |W|, nth + 1): stacked [z; slack; nu; lam_W] maps
    C: np.ndarray  # (ne + |W|, nz) active constraint matrix (for the verification)
    idx: np.ndarray  # W as an index array
    Pc: np.ndarray  # rows [z; nu; slack; lam_W] of the law, for the per-step check
    res_bound: float  # max-norm of the law's KKT residual matrix (stationarity/h, equalities)


@dataclass
class KktCheck:
    """Residuals of a candidate optimum (all >= 0; 0 is exact)."""

    primal: float  # max violation of the inequality rows
    equality: float  # max |Aeq z - Eeq theta|
    dual: float  # max(-lam)
    stationarity: float  # max |H z + F theta + C' mult|
    complementarity: float  # max |lam_i * slack_i|

    def ok(self, tol_primal: float, tol_dual: float, tol_stat: float) -> bool:
        return (self.primal <= tol_primal and self.equality <= tol_primal
                and self.dual <= tol_dual and self.stationarity <= tol_stat
                and self.complementarity <= tol_stat)

    def worst(self) -> float:
        return max(self.primal, self.equality, self.dual, self.stationarity, self.complementarity)


class ActiveSetMap:
    """LRU cache of affine laws with a cheap feasibility / optimality check."""

    def __init__(self, qp: CondensedQp, cache_size: int = 8, tol_primal: float = 1e-9,
                 tol_dual: float = 1e-9) -> None:
        self.qp = qp
        self.cache_size = int(cache_size)
        self.tol_primal = tol_primal
        self.tol_dual = tol_dual
        self._cache: OrderedDict[tuple[int, ...], AffineLaw | None] = OrderedDict()
        nz, ne = qp.nz, qp.Aeq.shape[0]
        self._sl_z = slice(0, nz)
        self._sl_s = slice(nz, nz + qp.n_rows)
        self._sl_nu = slice(nz + qp.n_rows, nz + qp.n_rows + ne)
        self._lam0 = nz + qp.n_rows + ne
        self._c0 = nz + ne  # start of [slack; lam_W] in the rows of AffineLaw.Pc

    def law(self, W: tuple[int, ...]) -> AffineLaw | None:
        """The affine law of W (None when the active rows are linearly dependent)."""
        if W in self._cache:
            self._cache.move_to_end(W)
            return self._cache[W]
        law = self._build(W)
        self._cache[W] = law
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return law

    def recent(self) -> list[tuple[int, ...]]:
        """Cached active sets, most recently used first."""
        return [W for W in reversed(self._cache) if self._cache[W] is not None]

    def _build(self, W: tuple[int, ...]) -> AffineLaw | None:
        qp = self.qp
        nz, nth = qp.nz, qp.nth
        idx = np.array(W, dtype=int)
        C = np.vstack((qp.Aeq, qp.Ain[idx]))
        nc = C.shape[0]
        if nc > nz or (nc and np.linalg.matrix_rank(C) < nc):
            return None
        K = np.block([[qp.H, C.T], [C, np.zeros((nc, nc))]])
        rhs = np.zeros((nz + nc, nth + 1))
        rhs[:nz, :nth] = -qp.F
        ne = qp.Aeq.shape[0]
        rhs[nz:nz + ne, :nth] = qp.Eeq
        rhs[nz + ne:, :nth] = qp.bth[idx]
        rhs[nz + ne:, nth] = qp.b0[idx]
        try:
            lu = sla.lu_factor(K, check_finite=False)
        except (ValueError, np.linalg.LinAlgError):
            return None
        sol = sla.lu_solve(lu, rhs)
        sol += sla.lu_solve(lu, rhs - K @ sol)  # one step of iterative refinement
        if not np.all(np.isfinite(sol)):
            return None
        Mz = sol[:nz]
        Ms = np.hstack((qp.bth, qp.b0[:, None])) - qp.Ain @ Mz
        P = np.vstack((Mz, Ms, sol[nz:]))
        # KKT residual of the law as a matrix, from the original (unfactorized) data: the
        # residual at any theta is bounded by res_bound * max|theta1|
        h = max(1.0, np.abs(qp.H).max())
        Rs = qp.H @ Mz + np.hstack((qp.F, np.zeros((nz, 1)))) + C.T @ sol[nz:]
        Re = C @ Mz - rhs[nz:]
        res_bound = max(np.abs(Rs).sum(axis=1).max() / h,
                        np.abs(Re).sum(axis=1).max(initial=0.0))
        Pc = np.vstack((Mz, sol[nz:nz + ne], Ms, sol[nz + ne:]))
        return AffineLaw(W=W, P=np.ascontiguousarray(P), C=np.ascontiguousarray(C), idx=idx,
                         Pc=np.ascontiguousarray(Pc), res_bound=float(res_bound))

    def check(self, law: AffineLaw, theta1: np.ndarray, tol: float):
        """Evaluate and verify the law at theta1: (ok, z, worst residual).

        One mat-vec gives z, the slacks of all rows and the multipliers; ok when every
        slack and inequality multiplier is >= -tol and the KKT residual bound
        res_bound * max|theta1| (stationarity scaled by max|H|, equalities) is <= tol.
        """
        v = law.Pc @ theta1
        nz = self.qp.nz
        neg = -v[self._c0:].min(initial=0.0)
        kkt = law.res_bound * np.abs(theta1).max()
        worst = max(neg, kkt, 0.0)
        return worst <= tol, v[:nz], worst

    def evaluate(self, law: AffineLaw, theta1: np.ndarray):
        """Return (ok, z, slack, nu, lam_W) of ``law`` at ``theta1 = (theta, 1)``."""
        v = law.P @ theta1
        z = v[self._sl_z]
        slack = v[self._sl_s]
        lam = v[self._lam0:]
        ok = (slack.min(initial=np.inf) >= -self.tol_primal
              and lam.min(initial=np.inf) >= -self.tol_dual)
        return ok, z, slack, v[self._sl_nu], lam

    def try_sets(self, sets, theta1: np.ndarray):
        """First active set of ``sets`` whose law is optimal at theta1, else None."""
        for W in sets:
            law = self.law(W)
            if law is None:
                continue
            ok, z, slack, nu, lam = self.evaluate(law, theta1)
            if ok:
                return law, z, slack, nu, lam
        return None


def check_kkt(qp: CondensedQp, theta: np.ndarray, z: np.ndarray, W, mult: np.ndarray,
              C: np.ndarray | None = None) -> KktCheck:
    """Independent residuals of (z, mult) with mult = (nu, lam_W) for the active rows W."""
    idx = np.asarray(W, dtype=int)
    if C is None:
        C = np.vstack((qp.Aeq, qp.Ain[idx]))
    slack = qp.b0 + qp.bth @ theta - qp.Ain @ z
    ne = qp.Aeq.shape[0]
    lam = mult[ne:]
    grad = qp.H @ z + qp.F @ theta + C.T @ mult
    eq = qp.Aeq @ z - qp.Eeq @ theta
    scale = 1.0 + np.abs(qp.F @ theta).max(initial=0.0)
    return KktCheck(
        primal=max(0.0, -slack.min(initial=0.0)),
        equality=np.abs(eq).max(initial=0.0),
        dual=max(0.0, -lam.min(initial=0.0)),
        stationarity=np.abs(grad).max(initial=0.0) / scale,
        complementarity=np.abs(lam * slack[idx]).max(initial=0.0) if idx.size else 0.0,
    )

