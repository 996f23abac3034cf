"""Soft-constrained re-solve of a :class:`~pnsmpc.qp.parametric.ParametricQp` without a
(verified) solution.

The general rows and the equalities are relaxed with nonnegative slacks v_s priced by an
exact penalty ``rho * sum(v_s) + c/2 * |v_s|^2`` (the quadratic part has zero slope at
v_s = 0, so for rho above the largest multiplier the soft problem still has the solution
of the QP whenever the QP is feasible; it makes the soft problem strictly convex); the
simple bounds stay hard, so the soft problem is always feasible (when the bounds are)
and its z always within them. For the MPC: the input bounds stay hard, the state rows
and x(N) = xO are soft; for the ellipsoidal terminal the ellipsoid is dropped (its cost S
is kept).

The soft problem is itself a ParametricQp in v = (z, s, t) (s: one slack per general
row, shared by its two sides; t: one per equality). Method ``"auto"`` solves it by DAQP's own
soft rows (:class:`~pnsmpc.qp.soft_daqp.DaqpSoftSolver`: the hard QP's rows priced by the same
penalty, solved in C, the answer mapped to v and KKT-verified on the soft QP). When that
answer does not verify, :class:`~pnsmpc.qp.soft_dual.SoftDualSolver` (a dual active-set
method in numpy that keeps the zero slacks out of its working set) starts from its active
set. Method ``"dual"`` is that solver alone, warm-started from the most similar of the last
:data:`pnsmpc.settings.SOFT_WARM_SETS` answers (the one whose rows violated at the
unconstrained optimum overlap most), DAQP's CasADi plugin first when none is similar enough.
When these fail (or with method ``"layer"``) a :class:`~pnsmpc.qp.verified.VerifiedQpSolver`
(cached affine laws, CasADi's DAQP plugin on v, KKT verification) solves it, so a soft answer
is verified like any other. Above :data:`pnsmpc.settings.SOFT_VERIFIED_MAX_VARIABLES` soft
variables, or when all fail, Clarabel solves it instead (interior point, to its tolerance).
The phase-1 LP (least total slack) that certifies infeasibility is solved by Clarabel
(smaller of its primal and dual objectives).
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from pnsmpc.errors import ModelError
from pnsmpc.qp.clarabel_solver import clarabel_settings, clarabel_solve
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.soft_daqp import DaqpSoftSolver
from pnsmpc.qp.soft_dual import SoftDualSolver
from pnsmpc.qp.solution import QpSolution
from pnsmpc.qp.verified import VerifiedQpSolver
from pnsmpc.settings import (
    SOFT_CLARABEL_TOL,
    SOFT_DUAL_MAX_ROWS,
    SOFT_PENALTY,
    SOFT_QP_SOLVER,
    SOFT_QUADRATIC,
    SOFT_VERIFIED_MAX_VARIABLES,
    SOFT_WARM_SETS,
    SOFT_WARM_SIMILARITY,
    VERIFY_TOL,
)

__all__ = ["SOFT_METHODS", "SoftQp", "SoftSolution", "soften"]

SOFT_METHODS = ("auto", "dual", "layer", "clarabel")


def soften(qp: ParametricQp, rho: float, quadratic: float = 0.0, *, keep_cost: bool = True) -> ParametricQp:
    """The exact-penalty soft version of ``qp`` in v = (z, s, t) (see the module docstring).

    One slack s_i per general row (shared by its two sides), one t_j per equality.
    ``quadratic`` is c of the slacks' c/2 |(s, t)|^2; ``keep_cost=False`` gives the phase-1
    LP min 1's + 1't over the same rows (rho and quadratic ignored).
    """
    rows, nz, ng, ne = qp.rows, qp.nz, qp.ng, qp.ne
    nb = rows.n_bound
    nr = rows.count - nb  # one-sided general rows
    nv = nz + ng + ne
    H = np.zeros((nv, nv))
    F = np.zeros((nv, qp.nth))
    f = np.concatenate((np.zeros(nz), np.full(ng + ne, float(rho) if keep_cost else 1.0)))
    if keep_cost:
        H[:nz, :nz], F[:nz], f[:nz] = qp.H, qp.F, qp.f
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
    """Answer of :meth:`SoftQp.solve`: ``z`` (within the bounds) when ``found``."""

    found: bool
    z: np.ndarray | None
    max_slack: float
    verified: bool  # KKT-verified by the QP layer (else Clarabel's interior point)
    kkt: float = np.inf
    lam_rows: np.ndarray | None = None  # multipliers (>= 0) of the soft rows, when verified
    solution: QpSolution | None = None  # the verified layer's answer in v = (z, s, t)


class SoftQp:
    """The soft re-solve and the phase-1 LP of ``qp``.

    Parameters
    ----------
    qp : ParametricQp
    rho : float
        Exact penalty (:data:`pnsmpc.settings.SOFT_PENALTY`).
    tol : float
        Verification tolerance.
    method : {"auto", "dual", "layer", "clarabel"}
        ``"auto"``: DAQP's soft rows (H positive definite), the soft dual active-set solver
        from its active set when its answer does not verify (up to
        :data:`pnsmpc.settings.SOFT_DUAL_MAX_ROWS` one-sided rows), then the verified layer;
        ``"dual"``: the soft dual active-set solver with its own warm starts, then the
        verified layer; ``"layer"``: the verified layer only. All up to
        :data:`pnsmpc.settings.SOFT_VERIFIED_MAX_VARIABLES` soft variables, Clarabel above
        or when they fail; ``"clarabel"``: Clarabel only. See the module docstring.
    """

    def __init__(self, qp: ParametricQp, rho: float = SOFT_PENALTY, tol: float = VERIFY_TOL,
                 method: str = "auto") -> None:
        if method not in SOFT_METHODS:
            raise ModelError(f"method is {method!r} but should be one of {SOFT_METHODS}")
        self.qp = qp
        self.rho = float(rho)
        self.tol = float(tol)
        self.quadratic = SOFT_QUADRATIC * max(1.0, float(np.abs(qp.H).max(initial=0.0)))
        self.soft = soften(qp, self.rho, self.quadratic)
        self.phase1 = soften(qp, 1.0, keep_cost=False)
        self._use_layer = method != "clarabel" and self.soft.nz <= SOFT_VERIFIED_MAX_VARIABLES
        self._daqp = None
        if method == "auto" and self._use_layer:
            try:
                self._daqp = DaqpSoftSolver(qp, self.soft, self.rho, self.quadratic, tol=tol)
            except ModelError:  # H not positive definite: the verified layer alone
                self._daqp = None
        dual_rows = qp.rows.count + 2 * qp.ne  # the one-sided rows of SoftDualSolver
        self._use_dual = (self._use_layer and dual_rows <= SOFT_DUAL_MAX_ROWS
                          and (method == "dual" or self._daqp is not None))
        self._dual: SoftDualSolver | None = None  # "auto": built on first need (2-3 ms on scenario 2)
        if method == "dual":
            self._dual_solver()
        self._verified: VerifiedQpSolver | None = None  # built on first need
        self._warm: list[tuple[np.ndarray, tuple]] = []  # (rows violated at the start, (W, free)), newest first
        self._clarabel: dict = {}

    def reset(self) -> None:
        """Forget the cached laws and warm starts."""
        if self._verified is not None:
            self._verified.reset()
        self._warm.clear()

    def _dual_solver(self) -> SoftDualSolver | None:
        """The soft dual active-set solver, built on first need; None without one."""
        if self._dual is None and self._use_dual:
            try:
                self._dual = SoftDualSolver(self.qp, self.soft, self.rho, self.quadratic, tol=self.tol)
            except ModelError:  # H not positive definite
                self._use_dual = False
        return self._dual

    def _layer(self) -> VerifiedQpSolver:
        if self._verified is None:
            self._verified = VerifiedQpSolver(self.soft, SOFT_QP_SOLVER, tol=self.tol, polish_first=False)
        return self._verified

    def _dual_solve(self, theta: np.ndarray) -> QpSolution:
        """The dual active-set solver from the most similar earlier answer; without one (a
        cold start costs it 30-180 steps on scenario 2) the verified layer (DAQP) first, whose
        active set then starts the dual solver (see the module docstring)."""
        pattern = self._dual.start_violations(theta)
        warm, best = None, -1.0
        if self._warm:
            others = np.array([other for other, _ in self._warm])
            union = np.count_nonzero(others | pattern, axis=1)
            score = np.count_nonzero(others & pattern, axis=1) / np.maximum(union, 1)
            score[union == 0] = 1.0
            n = int(np.argmax(score))  # the newest of the most similar
            warm, best = self._warm[n][1], float(score[n])
        layer = None  # the dual solver exists only with the verified layer (see __init__)
        if best < SOFT_WARM_SIMILARITY:  # a dissimilar working set costs more steps than a cold start
            layer = self._layer().solve(theta)
            warm = self._dual.working_set_of(layer) if layer.found else None
        sol = self._dual.solve(theta, warm)
        if sol.found:
            self._warm.insert(0, (pattern, sol.extras["working_set"]))
            del self._warm[SOFT_WARM_SETS:]
            return sol
        if layer is None:  # warm-started and failed: the verified layer, as without the dual solver
            layer = self._layer().solve(theta)
        return layer if layer.found else sol

    def _clarabel_solve(self, which: int, theta: np.ndarray):
        """Clarabel on the soft problem (0) or the phase-1 LP (1); its solution object."""
        p = (self.soft, self.phase1)[which]
        if which not in self._clarabel:
            rows = p.rows  # bounds as one-sided rows: Ain v <= b0 + bth theta
            P = sp.csc_matrix(np.triu(p.H))
            A = sp.csc_matrix(rows.Ain)
            cones = [clarabel.NonnegativeConeT(rows.count)]
            settings = clarabel_settings(tol=SOFT_CLARABEL_TOL)
            solver = clarabel.DefaultSolver(P, p.f, A, rows.b0, cones, settings)
            self._clarabel[which] = (solver, P, A, cones, settings)
        solver, P, A, cones, settings = self._clarabel[which]
        b = p.rows.b0 + p.rows.bth @ theta
        return clarabel_solve(solver, P, p.gradient(theta), A, b, cones, settings)

    def _daqp_solve(self, theta: np.ndarray) -> QpSolution:
        """DAQP's soft rows; when the answer does not verify, the dual solver from its active
        set, then the verified layer."""
        sol = self._daqp.solve(theta)
        if sol.found:
            return sol
        dual = self._dual_solver()
        if dual is not None:
            warm = dual.working_set_of(sol) if sol.z is not None else None
            refined = dual.solve(theta, warm)
            if refined.found:
                return refined
        layer = self._layer().solve(theta)
        return layer if layer.found else sol

    def solve(self, theta: np.ndarray) -> SoftSolution:
        """The soft problem at theta: verified when possible, else Clarabel's point."""
        nz = self.qp.nz
        if self._daqp is not None:
            sol = self._daqp_solve(theta)
        elif self._dual is not None:
            sol = self._dual_solve(theta)
        else:
            sol = self._layer().solve(theta) if self._use_layer else None
        if sol is not None and sol.found:
            z = np.clip(sol.z[:nz], self.qp.lbz, self.qp.ubz)
            return SoftSolution(True, z, float(sol.z[nz:].max(initial=0.0)), True, sol.kkt,
                                np.maximum(sol.lam_a, 0.0), sol)
        res = self._clarabel_solve(0, theta)
        x = np.array(res.x)
        if res.status != clarabel.SolverStatus.Solved or not np.all(np.isfinite(x)):
            return SoftSolution(False, None, np.inf, False)
        z = np.clip(x[:nz], self.qp.lbz, self.qp.ubz)  # remove round-off outside the hard bounds
        return SoftSolution(True, z, float(x[nz:].max(initial=0.0)), False)

    def violation_bound(self, theta: np.ndarray, lam_rows: np.ndarray) -> float:
        """A certified lower bound of the least total slack at theta, from row weights.

        Weak duality of the phase-1 LP: for weights y >= 0 of the soft rows whose sum over
        the rows sharing one slack is <= 1 (the two sides of a general row, of an equality),
        every z within the bounds needs total slack >= min over the bounds of
        y'(A z - b(theta)), which is separable in z. ``lam_rows`` (the soft QP's
        multipliers, about rho times the LP's dual) are scaled to such weights. -inf when an
        unbounded z makes the bound useless.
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
        otherwise the smaller of Clarabel's primal and dual objectives (the dual one bounds
        the optimum from below).
        """
        if soft is not None and soft.lam_rows is not None:
            bound = self.violation_bound(theta, soft.lam_rows)
            if bound > self.tol:
                return bound
        res = self._clarabel_solve(1, theta)
        if res.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
            return np.inf
        return float(min(res.obj_val, getattr(res, "obj_val_dual", res.obj_val)))
