"""Exact-penalty soft re-solve of a QP without a (verified) solution.

The soft problem of a QP with hard equalities ``E z = e``, rows ``lo <= G z <= hi`` and
bounds ``lb <= z <= ub`` relaxes the rows with one nonnegative slack each (shared by the
row's two sides)::

    min  1/2 z'H z + g'z + sum_i (rho s_i + c/2 s_i^2)
    s.t. E z = e,   lo - s <= G z <= hi + s,   s >= 0,   lb <= z <= ub

For rho above the largest multiplier of the QP the soft problem has the solution of the QP
whenever the QP is feasible (an exact penalty; the quadratic part, with zero slope at s = 0,
makes it strictly convex in s). The bounds and E stay hard, so it is feasible whenever they
are, and its z keeps them. The argument and the certificate of infeasibility are in
``docs/theory/soft_resolve.md``. For the MPC the input bounds (and, in the sparse
formulation, the dynamics) stay hard; the state bounds and x(N) = xO are soft; for the
ellipsoidal terminal the ellipsoid is dropped (its cost S is kept).

Two solvers of that one problem:

* DAQP's own soft rows (:class:`~pnsmpc.qp.soft_daqp.DaqpSoftSolver`), for a
  :class:`~pnsmpc.qp.parametric.ParametricQp` (the condensed MPC) with H positive definite
  and at most :data:`pnsmpc.settings.SOFT_VERIFIED_MAX_VARIABLES` soft variables: its answer
  is KKT-verified on :func:`soften`, the soft QP as a ParametricQp in v = (z, s, t);
* Clarabel (:class:`SparseSoftQp`, sparse matrices, interior point): the fallback of the
  condensed QP and the soft re-solve of the sparse formulation. To Clarabel's tolerance,
  not KKT-verified; its point is accepted only when it keeps the hard constraints (E z = e
  and the bounds) to :data:`pnsmpc.settings.VERIFY_TOL`.

Infeasibility of the QP is certified by the phase-1 LP (least total slack over the same
rows, :meth:`SoftQp.min_violation`): first by weak duality from the verified soft answer's
multipliers, else by Clarabel on the LP (smaller of its primal and dual objectives).
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from pnsmpc.errors import ModelError
from pnsmpc.qp.clarabel_solver import clarabel_settings
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.soft_daqp import DaqpSoftSolver
from pnsmpc.qp.solution import QpSolution
from pnsmpc.settings import (
    SOFT_CLARABEL_TOL,
    SOFT_PENALTY,
    SOFT_QUADRATIC,
    SOFT_VERIFIED_MAX_VARIABLES,
    VERIFY_TOL,
)

__all__ = ["SoftQp", "SoftSolution", "SparseSoftQp", "soft_quadratic", "soften"]


def soft_quadratic(H) -> float:
    """c of the slacks' ``c/2 |s|^2``: :data:`pnsmpc.settings.SOFT_QUADRATIC` ``* max(1, max|H|)``."""
    return SOFT_QUADRATIC * max(1.0, float(abs(H).max()))


def soften(qp: ParametricQp, rho: float, quadratic: float) -> ParametricQp:
    """The soft version of ``qp`` as a ParametricQp in v = (z, s, t) (the module's problem).

    One slack s_i per general row (shared by its two sides), one t_j per equality;
    ``quadratic`` is c of the slacks' ``c/2 |(s, t)|^2``.
    """
    rows, nz, ng, ne = qp.rows, qp.nz, qp.ng, qp.ne
    nb = rows.n_bound
    nr = rows.count - nb  # one-sided general rows
    nv = nz + ng + ne
    H = np.zeros((nv, nv))
    F = np.zeros((nv, qp.nth))
    f = np.concatenate((qp.f, np.full(ng + ne, float(rho))))
    H[:nz, :nz], F[:nz] = qp.H, qp.F
    H[nz:, nz:] = float(quadratic) * np.eye(ng + ne)
    A = np.zeros((nr + 2 * ne, nv))
    A[:nr, :nz] = rows.Ain[nb:]
    A[np.arange(nr), rows.source[nb:]] = -1.0  # source nz + i: the slack of general row i
    A[nr:nr + ne, :nz], A[nr + ne:, :nz] = qp.Aeq, -qp.Aeq
    A[nr:nr + ne, nz + ng:] = A[nr + ne:, nz + ng:] = -np.eye(ne)
    slack_lo = np.zeros(ng + ne)
    return ParametricQp(H=H, F=F, f=f, lbz=np.concatenate((qp.lbz, slack_lo)),
                        ubz=np.concatenate((qp.ubz, slack_lo + np.inf)), A=A,
                        lba=np.full(nr + 2 * ne, -np.inf),
                        uba=np.concatenate((rows.b0[nb:], qp.beq, -qp.beq)),
                        Ath=np.vstack((rows.bth[nb:], qp.Eeq, -qp.Eeq)))


@dataclass
class SoftSolution:
    """Answer of a soft re-solve: ``z`` (within the hard bounds) when ``found``.

    Attributes
    ----------
    found : bool
    z : ndarray or None
    max_slack : float
        The largest slack (0 when the QP's own constraints hold).
    verified : bool
        KKT-verified (DAQP's soft rows), else Clarabel's interior point.
    kkt : float
        Worst verified residual (inf when not verified).
    lam_rows : ndarray or None
        Multipliers (>= 0) of the soft rows of :func:`soften`, when verified.
    solution : QpSolution or None
        The verified answer in v = (z, s, t), when verified.
    """

    found: bool
    z: np.ndarray | None
    max_slack: float
    verified: bool
    kkt: float = np.inf
    lam_rows: np.ndarray | None = None
    solution: QpSolution | None = None

    @property
    def path(self) -> str:
        """``"daqp_soft"`` (verified) or ``"clarabel"``."""
        return "daqp_soft" if self.verified else "clarabel"


_NOT_FOUND = SoftSolution(False, None, np.inf, False)


def _select(idx: np.ndarray, n: int) -> sp.csr_matrix:
    """Rows e_k' (k in ``idx``) of the n x n identity."""
    return sp.csr_matrix((np.ones(idx.size), (np.arange(idx.size), idx)), shape=(idx.size, n))


class SparseSoftQp:
    """The module's soft problem in sparse matrices, solved by Clarabel.

    Parameters
    ----------
    H : sparse or dense array, shape (nz, nz)
        Positive semidefinite.
    G : sparse or dense array, shape (ns, nz)
        The soft rows.
    lower, upper : ndarray of bool, shape (ns,)
        Which sides of the soft rows exist (their values are given to :meth:`solve`).
    lb, ub : ndarray, shape (nz,)
        The hard bounds (+-inf: none).
    E : sparse or dense array, shape (ne, nz), optional
        The hard equalities (none by default).
    rho : float
        Exact penalty (:data:`pnsmpc.settings.SOFT_PENALTY`).
    quadratic : float, optional
        c; default :func:`soft_quadratic` of H.
    phase1 : bool
        The phase-1 LP instead: ``min sum(s)`` over the same constraints (H, g, rho and c
        not used).
    """

    def __init__(self, H, G, lower, upper, lb, ub, E=None, *, rho: float = SOFT_PENALTY,
                 quadratic: float | None = None, phase1: bool = False) -> None:
        H, G = sp.csr_matrix(H), sp.csr_matrix(G)
        nz, ns = H.shape[0], G.shape[0]
        E = sp.csr_matrix((0, nz)) if E is None else sp.csr_matrix(E)
        if G.shape[1] != nz or E.shape[1] != nz:
            raise ModelError(f"G has shape {G.shape} and E {E.shape}: expected ({ns}, {nz}) and (ne, {nz})")
        lb, ub = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
        self.nz, self.ns, self.phase1 = nz, ns, bool(phase1)
        self.rho = float(rho)
        self.c = soft_quadratic(H) if quadratic is None else float(quadratic)
        self._lower, self._upper = np.flatnonzero(lower), np.flatnonzero(upper)
        up, lo = np.flatnonzero(np.isfinite(ub)), np.flatnonzero(np.isfinite(lb))
        eye_s = sp.identity(ns, format="csr")
        blocks = [
            [E, sp.csr_matrix((E.shape[0], ns))],                       # E z = e (zero cone)
            [G[self._upper], -eye_s[self._upper]],                      # G z - s <= hi
            [-G[self._lower], -eye_s[self._lower]],                     # -G z - s <= -lo
            [sp.csr_matrix((ns, nz)), -eye_s],                          # s >= 0
            [_select(up, nz), sp.csr_matrix((up.size, ns))],        # z <= ub
            [-_select(lo, nz), sp.csr_matrix((lo.size, ns))],       # -z <= -lb
        ]
        self._A = sp.vstack([sp.hstack(row, format="csr") for row in blocks], format="csc")
        P = sp.csr_matrix((nz + ns, nz + ns)) if self.phase1 else \
            sp.block_diag((H, self.c * eye_s), format="csc")
        self._P = sp.triu(P, format="csc")
        self._cones = [clarabel.ZeroConeT(E.shape[0]), clarabel.NonnegativeConeT(self._A.shape[0] - E.shape[0])]
        self._b_fixed = np.concatenate((np.zeros(ns), ub[up], -lb[lo]))
        self._E, self._lb, self._ub = E, lb, ub
        self._settings = clarabel_settings(tol=SOFT_CLARABEL_TOL)

    def _solve(self, g, e, lo, hi):
        """Clarabel's solution object at (g, e, lo, hi), from a fresh setup."""
        b = np.concatenate((e, hi[self._upper], -lo[self._lower], self._b_fixed))
        q = np.concatenate((np.zeros(self.nz), np.ones(self.ns))) if self.phase1 else \
            np.concatenate((g, np.full(self.ns, self.rho)))
        return clarabel.DefaultSolver(self._P, q, self._A, b, self._cones, self._settings).solve()

    def solve(self, g: np.ndarray, e: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> SoftSolution:
        """The soft optimum for the linear term g, equalities e and row sides (lo, hi): z
        (its bounds' round-off clipped) and max_slack. Not KKT-verified; found only when
        Clarabel says ``Solved`` and the point keeps the hard constraints (:meth:`hard_ok`)."""
        res = self._solve(g, e, lo, hi)
        v = np.array(res.x)
        if res.status != clarabel.SolverStatus.Solved or not np.all(np.isfinite(v)) or not self.hard_ok(v, e):
            return _NOT_FOUND
        z = np.clip(v[:self.nz], self._lb, self._ub)
        return SoftSolution(True, z, float(v[self.nz:].max(initial=0.0)), False)

    def min_violation(self, e: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        """The phase-1 LP's optimum (``phase1=True``): the smaller of Clarabel's primal and
        dual objectives (the dual one bounds the least total slack from below); inf when it
        could not be solved."""
        res = self._solve(None, e, lo, hi)
        if res.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
            return np.inf
        return float(min(res.obj_val, getattr(res, "obj_val_dual", res.obj_val)))

    def hard_ok(self, v: np.ndarray, e: np.ndarray) -> bool:
        """The point (z first) keeps E z = e to VERIFY_TOL * max(1, max|e|) and the bounds to
        VERIFY_TOL (Clarabel's points: 1e-14 at 100 areas)."""
        z = v[:self.nz]
        eq = float(np.abs(self._E @ z - e).max(initial=0.0))
        out = max(float(np.max(z - self._ub, initial=0.0)), float(np.max(self._lb - z, initial=0.0)))
        return eq <= VERIFY_TOL * max(1.0, float(np.abs(e).max(initial=0.0))) and out <= VERIFY_TOL


class SoftQp:
    """The soft re-solve and the phase-1 LP of a :class:`ParametricQp` (the condensed MPC).

    The general rows and the equalities are soft, the bounds hard. Solved by DAQP's soft
    rows (KKT-verified) when H is positive definite and the soft QP has at most
    :data:`pnsmpc.settings.SOFT_VERIFIED_MAX_VARIABLES` variables, else (or when DAQP's
    answer does not verify) by Clarabel (:class:`SparseSoftQp`).

    Parameters
    ----------
    qp : ParametricQp
    rho : float
        Exact penalty (:data:`pnsmpc.settings.SOFT_PENALTY`).
    tol : float
        Verification tolerance.
    """

    def __init__(self, qp: ParametricQp, rho: float = SOFT_PENALTY, tol: float = VERIFY_TOL) -> None:
        self.qp = qp
        self.rho = float(rho)
        self.tol = float(tol)
        self.quadratic = soft_quadratic(qp.H)
        self.soft: ParametricQp | None = None  # soften(qp): what DAQP's answers are verified on
        self._daqp: DaqpSoftSolver | None = None
        if qp.nz + qp.ng + qp.ne <= SOFT_VERIFIED_MAX_VARIABLES:
            self.soft = soften(qp, self.rho, self.quadratic)
            try:
                self._daqp = DaqpSoftSolver(qp, self.soft, self.rho, self.quadratic, tol=tol)
            except ModelError:  # H not positive definite: Clarabel alone
                self._daqp = None
        self._clarabel: dict[bool, SparseSoftQp] = {}  # phase1 -> solver, built on first need

    def _sparse(self, phase1: bool) -> SparseSoftQp:
        if phase1 not in self._clarabel:
            qp = self.qp
            lo, hi = qp.row_bounds(np.zeros(qp.nth))  # which sides exist does not depend on theta
            self._clarabel[phase1] = SparseSoftQp(qp.H, np.vstack((qp.A, qp.Aeq)), np.isfinite(lo),
                                                  np.isfinite(hi), qp.lbz, qp.ubz, rho=self.rho,
                                                  quadratic=self.quadratic, phase1=phase1)
        return self._clarabel[phase1]

    def solve(self, theta: np.ndarray) -> SoftSolution:
        """The soft problem at theta: verified when possible, else Clarabel's point."""
        if self._daqp is not None:
            sol = self._daqp.solve(theta)
            if sol.found:
                nz = self.qp.nz
                z = np.clip(sol.z[:nz], self.qp.lbz, self.qp.ubz)
                return SoftSolution(True, z, float(sol.z[nz:].max(initial=0.0)), True, sol.kkt,
                                    np.maximum(sol.lam_a, 0.0), sol)
        return self.fallback(theta)

    def fallback(self, theta: np.ndarray) -> SoftSolution:
        """The same soft problem by Clarabel (:class:`SparseSoftQp`; not verified)."""
        return self._sparse(False).solve(self.qp.gradient(theta), np.zeros(0), *self.qp.row_bounds(theta))

    def violation_bound(self, theta: np.ndarray, lam_rows: np.ndarray) -> float:
        """A certified lower bound of the least total slack at theta, from row weights.

        Weak duality of the phase-1 LP: for weights y >= 0 of the soft rows of
        :func:`soften` whose sum over the rows sharing one slack is <= 1 (the two sides of a
        general row, of an equality), every z within the bounds needs total slack >= min over
        the bounds of y'(A z - b(theta)), which is separable in z. ``lam_rows`` (the soft
        QP's multipliers, about rho times the LP's dual) are scaled to such weights. -inf when
        an unbounded z makes the bound useless.
        """
        qp, soft = self.qp, self.soft
        y = np.maximum(np.asarray(lam_rows, dtype=float), 0.0)
        owner = np.argmin(soft.A[:, qp.nz:], axis=1)  # the slack (column) of each soft row
        per_slack = np.bincount(owner, weights=y, minlength=soft.nz - qp.nz)
        scale = float(per_slack.max(initial=0.0))
        if scale <= 0.0:
            return 0.0
        y = y / scale
        c = soft.A[:, :qp.nz].T @ y
        with np.errstate(invalid="ignore"):
            box = np.where(c > 0, c * qp.lbz, np.where(c < 0, c * qp.ubz, 0.0))
        if not np.all(np.isfinite(box)):
            return -np.inf
        return float(box.sum() - y @ soft.row_bounds(theta)[1][:soft.ng])

    def min_violation(self, theta: np.ndarray, soft: SoftSolution | None = None) -> float:
        """Smallest total slack any z within the bounds needs at theta (phase-1 LP).

        > tol certifies that the QP is infeasible, whatever rho; inf when the LP could not
        be solved. With a verified ``soft`` solution, first the bound of
        :meth:`violation_bound` from its multipliers: when it exceeds the tolerance it is
        returned (a certified lower bound, which is all the infeasibility test needs);
        otherwise the LP by Clarabel (:meth:`SparseSoftQp.min_violation`).
        """
        if soft is not None and soft.lam_rows is not None:
            bound = self.violation_bound(theta, soft.lam_rows)
            if bound > self.tol:
                return bound
        return self._sparse(True).min_violation(np.zeros(0), *self.qp.row_bounds(theta))
