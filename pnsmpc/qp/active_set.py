"""Explicit (affine) solution of a parametric QP for a fixed active set.

For an active set W (indices of the one-sided rows :attr:`ParametricQp.rows` held as
equalities) the KKT system::

    [ H    C' ] [ z   ]   [ -F theta - f                        ]
    [ C    0  ] [ mult] = [ beq + Eeq theta ; b0_W + bth_W theta ],   C = [Aeq; Ain_W]

has a solution that is affine in theta1 = (theta, 1).  It is factorized once per
active set (with one step of iterative refinement) and kept in a small LRU cache;
one matrix-vector product then gives z, the slacks of *all* rows and the multipliers.
The point is an optimum exactly when the slacks are >= 0 and the inequality
multipliers are >= 0 (the unique one when H is positive definite).
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.settings import LAW_CACHE_SIZE, VERIFY_TOL

__all__ = ["ActiveSetMap", "AffineLaw"]


@dataclass
class AffineLaw:
    """The affine KKT solution of one active set W.

    Attributes
    ----------
    W : tuple of int
        The active one-sided rows (the cache's key).
    Pc : ndarray, shape (nz + ne + r + len(W), nth + 1)
        Rows ``[z; nu; slack of every row; lam_W]`` as affine maps of theta1 = (theta, 1).
    res_bound : float
        Max-norm of the law's KKT residual matrix (stationarity relative to ``max(1, max|H|)``,
        equalities): the residual at theta is at most ``res_bound * max|theta1|``.
    source, sign : ndarray
        Constraint (bound j < nz, general row nz + i) and side of each row of W, which place
        lam_W into CasADi's (lam_x, lam_a).
    """

    W: tuple[int, ...]
    Pc: np.ndarray
    res_bound: float
    source: np.ndarray
    sign: np.ndarray

    def __post_init__(self) -> None:
        self.unique = np.unique(self.source).size == self.source.size

    def multipliers(self, v: np.ndarray, nz: int, ng: int, ne: int) -> tuple[np.ndarray, np.ndarray]:
        """(lam_x, lam_a) in CasADi's convention from the law's value ``v = Pc @ theta1``."""
        lam = np.zeros(nz + ng + ne)
        lam[nz + ng:] = v[nz:nz + ne]
        if self.W:
            lam_W = self.sign * v[v.shape[0] - len(self.W):]
            if self.unique:
                lam[self.source] = lam_W
            else:  # both sides of one constraint (lower = upper bound) in W
                np.add.at(lam, self.source, lam_W)
        return lam[:nz], lam[nz:]


class ActiveSetMap:
    """LRU cache of affine laws with a cheap feasibility / optimality check."""

    def __init__(self, qp: ParametricQp, cache_size: int = LAW_CACHE_SIZE,
                 max_residual: float = VERIFY_TOL) -> None:
        self.qp = qp
        self.cache_size = int(cache_size)
        self.max_residual = float(max_residual)  # a law whose residual bound exceeds it is refused
        self._cache: OrderedDict[tuple[int, ...], AffineLaw | None] = OrderedDict()
        self._c0 = qp.nz + qp.ne  # start of [slack; lam_W] in the rows of AffineLaw.Pc

    def clear(self) -> None:
        """Forget every cached law."""
        self._cache.clear()

    def law(self, W: tuple[int, ...]) -> AffineLaw | None:
        """The affine law of W (None when the active rows are linearly dependent or the law's
        KKT residual bound exceeds ``max_residual``)."""
        if W in self._cache:
            self._cache.move_to_end(W)
            return self._cache[W]
        law = self._build(W)
        self._cache[W] = law
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return law

    def cached(self, W: tuple[int, ...]) -> AffineLaw | None:
        """The cached law of W, without changing the recency order."""
        return self._cache.get(W)

    def touch(self, W: tuple[int, ...]) -> None:
        """Mark W as the most recently used set."""
        self._cache.move_to_end(W)

    def recent(self) -> list[tuple[int, ...]]:
        """Cached active sets, most recently used first."""
        return [W for W, law in reversed(self._cache.items()) if law is not None]

    def recent_laws(self, count: int) -> list[AffineLaw]:
        """The ``count`` most recently used laws, most recent first."""
        out = []
        for law in reversed(self._cache.values()):
            if law is not None:
                out.append(law)
                if len(out) == count:
                    break
        return out

    def _build(self, W: tuple[int, ...]) -> AffineLaw | None:
        qp, rows = self.qp, self.qp.rows
        nz, nth, ne = qp.nz, qp.nth, qp.ne
        idx = np.array(W, dtype=int)
        Ain_W, bth_W = rows.take(idx)
        C = np.vstack((qp.Aeq, Ain_W))
        nc = C.shape[0]
        if nc > nz:
            return None
        K = np.block([[qp.H, C.T], [C, np.zeros((nc, nc))]])
        rhs = np.zeros((nz + nc, nth + 1))
        rhs[:nz, :nth] = -qp.F
        rhs[:nz, nth] = -qp.f
        rhs[nz:nz + ne, :nth] = qp.Eeq
        rhs[nz:nz + ne, nth] = qp.beq
        rhs[nz + ne:, :nth] = bth_W
        rhs[nz + ne:, nth] = rows.b0[idx]
        with warnings.catch_warnings():  # an exactly singular K (dependent rows) is refused below
            warnings.simplefilter("ignore", sla.LinAlgWarning)
            lu = sla.lu_factor(K, check_finite=False)
            sol = sla.lu_solve(lu, rhs, check_finite=False)
            with np.errstate(invalid="ignore", over="ignore"):
                sol += sla.lu_solve(lu, rhs - K @ sol, check_finite=False)  # one refinement step
        del K, lu  # the largest arrays of the build, before the law's own
        if not np.all(np.isfinite(sol)):
            return None
        Mz = sol[:nz]
        # KKT residual of the law as a matrix, from the original (unfactorized) data: the
        # residual at any theta is bounded by res_bound * max|theta1|
        h = max(1.0, -qp.H.min(initial=0.0), qp.H.max(initial=0.0))  # max|H| without an |H| copy
        Rs = qp.H @ Mz + np.hstack((qp.F, qp.f[:, None])) + C.T @ sol[nz:]
        Re = C @ Mz - rhs[nz:]
        res_bound = max(np.abs(Rs).sum(axis=1).max() / h,
                        np.abs(Re).sum(axis=1).max(initial=0.0))
        if not res_bound <= self.max_residual:
            # dependent active rows (a numerically singular K) or a law too inaccurate to
            # verify anywhere (max|theta1| >= 1): no law
            return None
        c0, r = nz + ne, rows.count
        Pc = np.empty((c0 + r + nc - ne, nth + 1))  # [z; nu; slack; lam_W], filled in place
        Pc[:nz], Pc[nz:c0], Pc[c0 + r:] = Mz, sol[nz:c0], sol[c0:]
        rows.slack_map(Mz, out=Pc[c0:c0 + r])
        return AffineLaw(W=W, Pc=Pc, res_bound=float(res_bound), source=rows.source[idx], sign=rows.sign[idx])

    def evaluate(self, law: AffineLaw, theta1: np.ndarray, theta_max: float) -> tuple[np.ndarray, float]:
        """The law at theta1: ``(v, worst)``, v = Pc @ theta1 (one mat-vec: z, nu, the slacks
        of all rows, lam_W) and worst = max(0, the most negative slack or multiplier, the KKT
        residual bound ``res_bound * theta_max``) with ``theta_max = max|theta1|``. The point
        is a verified optimum to tol when worst <= tol."""
        v = law.Pc @ theta1
        return v, max(-float(v[self._c0:].min(initial=0.0)), law.res_bound * theta_max, 0.0)
