"""Exact box-constrained QP on one sparse KKT factorization: a dual active-set method.

Solves, for many linear terms ``g`` and right-hand sides ``d`` with fixed matrices::

    min  1/2 z'H z + g'z    s.t.  C z = d,   lb <= z <= ub                      (QP)

``H`` (positive semidefinite, positive definite on the null space of ``C``) and ``C`` (full
row rank) are sparse. The KKT matrix of the equality-constrained problem::

    K0 = [[H, C'], [C, 0]]

does not depend on ``(g, d)`` nor on which bounds are active: it is factorized **once**
(by default QDLDL's sparse LDL' with an AMD ordering, of ``K0`` regularized by
``+-delta I``; or by a solver the caller gives, e.g. :class:`pnsmpc.qp.area_kkt.AreaKkt`;
every solve is refined iteratively against the exact ``K0``). A working set ``W`` of active
bounds ``z_j = b_j`` is handled by the Schur complement: with ``Y = K0^-1 E_W`` (one
cached column ``K0^-1 e_j`` per bound index ever used),
``S_W = E_W' Y``, ``mu = S_W^-1 (y0_W - b_W)`` and ``y = y0 - Y mu``.

The method is Goldfarb & Idnani's dual active-set method (Math. Programming 27, 1983):
start from a dual-feasible working set (the previous call's, with any constraint whose
multiplier has the wrong sign dropped), add the most violated bound, move along the
dual path, drop a constraint whose multiplier reaches zero. It ends after finitely many
steps at the optimum, or with the proof that no feasible point exists (a violated bound
that is a combination of the working set, with no multiplier to block the dual ray).

Every answer is verified on the original data (stationarity, equalities, bounds,
multiplier signs) before its status is ``"optimal"``.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import linprog

from pnsmpc.errors import ModelError
from pnsmpc.qp.area_kkt import RefinedKkt
from pnsmpc.settings import (
    FARKAS_FREE_TOL,
    SPARSE_DEPENDENCE_TOL,
    SPARSE_DIVERGENCE,
    SPARSE_FEASIBILITY_TOL,
    SPARSE_REGULARIZATION,
    VERIFY_TOL,
)

__all__ = ["BoxQpSolution", "SchurWorkingSet", "SparseBoxQp", "box_qp_kkt_residual"]

@dataclass
class BoxQpSolution:
    """Result of :meth:`SparseBoxQp.solve`.

    Attributes
    ----------
    z : ndarray, shape (nz,)
        Primal solution (the last iterate when not optimal).
    nu : ndarray, shape (ne,)
        Multipliers of ``C z = d`` (stationarity ``H z + g + C'nu + mu = 0``).
    mu : ndarray, shape (nz,)
        Bound multipliers: > 0 on an active upper bound, < 0 on an active lower bound.
    active : tuple of (int, int)
        The working set: ``(index, +1)`` upper, ``(index, -1)`` lower.
    status : str
        ``"optimal"`` (verified), ``"infeasible"`` (the dual method's proof: a violated
        bound dependent on the working set with no multiplier to block), ``"diverged"``
        (a multiplier beyond :data:`pnsmpc.settings.SPARSE_DIVERGENCE`), ``"max_iterations"`` or ``"inaccurate"``
        (finished but the verification failed).
    kkt : float
        Worst verified residual (see :meth:`SparseBoxQp.kkt_residual`).
    iterations : int
        Working-set changes (additions and drops).
    solve_time : float
        Wall time [s].
    """

    z: np.ndarray
    nu: np.ndarray
    mu: np.ndarray
    active: tuple
    status: str
    kkt: float
    iterations: int
    solve_time: float
    extras: dict = field(default_factory=dict)


class _Kkt(RefinedKkt):
    """Exact solves with K0 = [[H, C'], [C, 0]]: QDLDL's LDL' of K0 regularized by +-delta I, refined."""

    def __init__(self, H: sp.spmatrix, C: sp.spmatrix) -> None:
        nz, ne = H.shape[0], C.shape[0]
        K = sp.bmat([[H, C.T], [C, None]], format="csc")
        delta = SPARSE_REGULARIZATION * max(1.0, float(abs(K).max()))
        reg = sp.diags(np.concatenate((np.full(nz, delta), np.full(ne, -delta))))
        try:
            self._ldl = qdldl.Solver(sp.csc_matrix(K + reg))
        except ValueError as exc:
            raise ModelError(f"the KKT matrix ({nz + ne} x {nz + ne}) could not be factorized: {exc}") from exc
        super().__init__(K)
        # a singular K0 leaves a residual of the order of the right-hand side (y ~ 1/delta);
        # a regular one rounding level (5.6e-8 at 131000 unknowns, grid of 1000 areas)
        self.check_regular()

    def _raw(self, rhs: np.ndarray) -> np.ndarray:
        return self._ldl.solve(rhs)


class SparseBoxQp:
    """Solver of (QP) for fixed ``H, C, lb, ub`` (see the module docstring).

    Parameters
    ----------
    H : sparse or dense array, shape (nz, nz)
    C : sparse or dense array, shape (ne, nz)
    lb, ub : array_like, shape (nz,)
        Bounds; +-inf where there is none.
    max_iterations : int, optional
        Working-set changes per solve; default ``2 * (number of bounded entries) + 50``.
    column_cache : int, optional
        Columns ``K0^-1 e_j`` kept (least recently used dropped), each ``nz + ne`` floats;
        default up to 1024 and at most about 512 MB.
    tol : float
        Verification tolerance of an ``"optimal"`` answer.
    kkt : RefinedKkt, optional
        The solver of ``K0`` (e.g. :class:`pnsmpc.qp.area_kkt.AreaKkt`, which exploits a
        structure of K0 that the caller knows); default QDLDL's (:class:`_Kkt`).
    """

    def __init__(self, H, C, lb, ub, *, max_iterations: int | None = None, column_cache: int | None = None,
                 tol: float = VERIFY_TOL, kkt: RefinedKkt | None = None) -> None:
        H, C = sp.csc_matrix(H), sp.csc_matrix(C)
        nz = H.shape[0]
        if H.shape != (nz, nz) or C.shape[1] != nz:
            raise ModelError(f"H has shape {H.shape} and C {C.shape}: expected (nz, nz) and (ne, nz)")
        lb, ub = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
        if lb.shape != (nz,) or ub.shape != (nz,):
            raise ModelError(f"lb has shape {lb.shape} and ub {ub.shape} but both should be ({nz},)")
        self.H, self.C, self.nz, self.ne = H.tocsr(), C.tocsr(), nz, C.shape[0]
        self._CT = C.T.tocsr()
        self.lb, self.ub = lb, ub
        self.bounded = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        self._pos = {int(j): k for k, j in enumerate(self.bounded)}
        self._lb_b, self._ub_b = lb[self.bounded], ub[self.bounded]
        self.kkt_matrix = _Kkt(H, C) if kkt is None else kkt
        if self.kkt_matrix.n != nz + self.ne:
            raise ModelError(f"kkt solves {self.kkt_matrix.n} unknowns but K0 has {nz + self.ne}")
        self.max_iterations = 2 * self.bounded.size + 50 if max_iterations is None else int(max_iterations)
        self.tol = float(tol)
        self._cols: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        n = self.kkt_matrix.n
        self._cache_size = max(64, min(1024, 2**26 // n)) if column_cache is None else int(column_cache)
        self._mu_limit = SPARSE_DIVERGENCE
        self._free: tuple | None = None  # (unbounded entries, C on them, LU of its normal matrix): farkas_bound

    # ------------------------------------------------------------------ columns
    def _column(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(K0^-1 e_j, its entries at the bounded indices) for bounded position k."""
        col = self._cols.get(k)
        if col is None:
            e = np.zeros(self.kkt_matrix.n)
            e[self.bounded[k]] = 1.0
            full, _ = self.kkt_matrix.solve(e)
            col = (full, full[self.bounded])
            self._cols[k] = col
            if len(self._cols) > self._cache_size:
                self._cols.popitem(last=False)
        else:
            self._cols.move_to_end(k)
        return col

    # ------------------------------------------------------------------ solve
    def solve(self, g, d, warm: tuple = (), theta=None) -> BoxQpSolution:
        """Solve (QP) for ``(g, d)``, starting from the working set ``warm`` (``((j, side), ...)``).

        ``theta``: the parameter with ``(-g, d) = rhs_map @ theta`` of a ``kkt`` that has a
        ``rhs_map`` (its first KKT solve then takes the precomputed path); ignored otherwise.
        """
        t0 = time.perf_counter()
        g, d = np.asarray(g, dtype=float), np.asarray(d, dtype=float)
        rhs = np.concatenate((-g, d))
        if theta is None or not self.kkt_matrix.has_map:
            y0, _, Ky0 = self.kkt_matrix.solve(rhs, with_product=True)
        else:
            y0, _, Ky0 = self.kkt_matrix.solve_map(np.asarray(theta, dtype=float), rhs, with_product=True)
        y0b = y0[self.bounded]
        self._mu_limit = SPARSE_DIVERGENCE * max(1.0, float(np.abs(g).max(initial=0.0)))
        ws = SchurWorkingSet(self.bounded.size)
        its = self._start(ws, warm, y0b)
        status, its2 = self._dual_loop(ws, y0b)
        if ws.ks:
            ws.refresh(y0b)  # the multipliers of the final working set afresh (no update drift)
        y = y0.copy()
        for k, mk in zip(ws.ks, ws.mu):
            y -= mk * self._column(k)[0]
        z, nu = y[:self.nz], y[self.nz:]
        mu_full = np.zeros(self.nz)
        mu_full[self.bounded[ws.ks]] = ws.mu
        kkt = self.kkt_residual(z, nu, mu_full, g, d, Ky=None if ws.ks else Ky0)  # y = y0: K y known
        if status == "optimal" and not kkt <= self.tol:
            status = "inaccurate"
        active = tuple((int(self.bounded[k]), int(ws.side[k])) for k in ws.ks)
        extras = {}
        if status != "optimal":  # equality multipliers that may prove infeasibility (farkas_bound)
            extras["certificate_nu"] = [nu]
            if ws.ray is not None:
                ks, dmu = ws.ray
                dy = -sum(dm * self._column(k)[0] for k, dm in zip(ks, dmu))
                extras["certificate_nu"].insert(0, dy[self.nz:])
        return BoxQpSolution(z=z, nu=nu, mu=mu_full, active=active, status=status, kkt=kkt,
                             iterations=its + its2, solve_time=time.perf_counter() - t0, extras=extras)

    def _start(self, ws: SchurWorkingSet, warm, y0b) -> int:
        """Load the warm working set, then drop the most wrong-signed multiplier until none is."""
        for j, s in warm:
            k = self._pos.get(int(j))
            bound = None if k is None else (self._ub_b[k] if s > 0 else self._lb_b[k])
            if bound is None or not np.isfinite(bound) or ws.side[k] != 0:
                continue
            col = self._column(k)[1]
            a, sigma = ws.probe(k, col)
            if sigma > SPARSE_DEPENDENCE_TOL * col[k]:
                ws.append(k, 1 if s > 0 else -1, bound, col, 0.0, a, sigma)
        its = 0
        while ws.ks:
            ws.refresh(y0b)
            signed = ws.side[ws.ks] * ws.mu
            worst = int(np.argmin(signed))
            if signed[worst] >= 0.0:
                break
            ws.drop(worst)
            its += 1
        return its

    def _dual_loop(self, ws: SchurWorkingSet, y0b) -> tuple[str, int]:
        """Goldfarb-Idnani iterations on ws; returns (status, iterations)."""
        its = 0
        while its < self.max_iterations:
            zb = y0b - ws.Yb @ ws.mu
            viol = np.maximum(zb - self._ub_b, self._lb_b - zb)
            viol[ws.ks] = -np.inf
            p = int(np.argmax(viol)) if viol.size else 0
            if viol.size == 0 or viol[p] <= SPARSE_FEASIBILITY_TOL:
                return "optimal", its
            its, ok = self._add(ws, p, 1 if zb[p] > self._ub_b[p] else -1, zb[p], its)
            if not ok:
                return "infeasible", its
            if ws.mu.size and np.abs(ws.mu).max() > self._mu_limit:
                return "diverged", its
        return "max_iterations", its

    def _add(self, ws: SchurWorkingSet, p: int, s_p: int, value: float, its: int) -> tuple[int, bool]:
        """Move bound p from its current value to its bound along the dual path."""
        bound = self._ub_b[p] if s_p > 0 else self._lb_b[p]
        col_p = self._column(p)[1]
        mu_p = 0.0
        while True:
            its += 1
            a, sigma = ws.probe(p, col_p)
            if sigma <= SPARSE_DEPENDENCE_TOL * col_p[p]:
                # p is a combination of W: only the multipliers move (mu_p = s_p tau, mu_W -= a s_p tau)
                dmu_W, dmu_p, step_len = -a * s_p, float(s_p), np.inf
            else:
                dmu_p = -(bound - value) / sigma
                dmu_W, step_len = a * (bound - value) / sigma, 1.0
            sg = ws.side[ws.ks] * dmu_W
            with np.errstate(divide="ignore", invalid="ignore"):
                t_i = np.where(sg < 0, ws.side[ws.ks] * ws.mu / -sg, np.inf)
            blk = int(np.argmin(t_i)) if ws.ks else -1
            t = min(step_len, t_i[blk]) if ws.ks else step_len
            if not np.isfinite(t):  # no multiplier blocks the dual ray: keep it (a Farkas certificate)
                ws.ray = (list(ws.ks) + [p], np.append(dmu_W, dmu_p))
                return its, False
            ws.mu = ws.mu + t * dmu_W
            mu_p += t * dmu_p
            if np.isfinite(step_len):
                value += t * (bound - value)
            if ws.ks and t_i[blk] < step_len:
                ws.drop(blk)
                continue
            ws.append(p, s_p, bound, col_p, mu_p, a, sigma)
            return its, True


    def farkas_bound(self, nu: np.ndarray, d) -> float:
        """A lower bound of :meth:`min_violation` from equality multipliers ``nu`` (weak duality).

        The phase-1 LP's dual: any nu with ``(C'nu)_j = 0`` on the unbounded entries j and
        ``c = C'nu`` of the right sign on the one-sided ones gives, scaled to max|c| = 1, the
        value ``-nu'd - max over the box of (-c)'z``: every z with C z = d needs at least that much
        bound violation. ``nu`` is first projected onto ``(C_F)'nu = 0`` (F: the unbounded
        entries; one sparse factorization of C_F'C_F, made at the first call), so a dual ray of the
        active-set method (``extras["certificate_nu"]`` of an unsolved :meth:`solve`) gives a
        certificate in one sparse solve where the LP takes seconds at 100 areas. -inf when nu
        gives none (a wrong sign, or a residual on F above FARKAS_FREE_TOL of max|c| after the projection).
        """
        nu = np.asarray(nu, dtype=float)
        if self._free is None:
            free = np.flatnonzero(~(np.isfinite(self.lb) | np.isfinite(self.ub)))
            CF = self.C[:, free].tocsc()
            self._free = (free, CF, spla.splu(sp.csc_matrix(CF.T @ CF)) if free.size else None)
        free, CF, lu = self._free
        if lu is not None:
            for _ in range(2):  # one projection and one refinement
                nu = nu - CF @ lu.solve(CF.T @ nu)
        c = self._CT @ nu
        scale = float(np.abs(c).max(initial=0.0))
        if not scale > 0.0 or np.abs(c[free]).max(initial=0.0) > FARKAS_FREE_TOL * scale:
            return -np.inf
        c, nu = c / scale, nu / scale
        c[free] = 0.0  # below FARKAS_FREE_TOL (rounding): these entries carry no multiplier
        # alpha = max(-c, 0) on upper bounds, beta = max(c, 0) on lower ones (alpha - beta = -c)
        if np.any((c < 0) & ~np.isfinite(self.ub)) or np.any((c > 0) & ~np.isfinite(self.lb)):
            return -np.inf
        upper = np.where(c < 0, -c * np.where(np.isfinite(self.ub), self.ub, 0.0), 0.0)
        lower = np.where(c > 0, c * np.where(np.isfinite(self.lb), self.lb, 0.0), 0.0)
        return float(-nu @ np.asarray(d, dtype=float) - upper.sum() + lower.sum())

    def min_violation(self, d) -> float:
        """Least total bound violation ``min sum(p + q)`` over ``C z = d``, ``lb - q <= z <= ub + p``.

        A phase-1 LP (HiGHS's interior point with crossover, through
        :func:`scipy.optimize.linprog`): a positive value proves that no feasible point
        exists; ``inf`` when the LP itself fails.
        """
        nz = self.nz
        up, lo = np.flatnonzero(np.isfinite(self.ub)), np.flatnonzero(np.isfinite(self.lb))
        nu_, nl = up.size, lo.size
        sel_up = sp.csr_matrix((np.ones(nu_), (np.arange(nu_), up)), shape=(nu_, nz))
        sel_lo = sp.csr_matrix((np.ones(nl), (np.arange(nl), lo)), shape=(nl, nz))
        A_ub = sp.bmat([[sel_up, -sp.identity(nu_), None], [-sel_lo, None, -sp.identity(nl)]], format="csr")
        b_ub = np.concatenate((self.ub[up], -self.lb[lo]))
        A_eq = sp.hstack((self.C, sp.csr_matrix((self.ne, nu_ + nl))), format="csr")
        cost = np.concatenate((np.zeros(nz), np.ones(nu_ + nl)))
        bounds = [(None, None)] * nz + [(0.0, None)] * (nu_ + nl)
        # HiGHS's interior point: its dual simplex stopped "Not Set" on a stressed scenario 2 LP
        res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.asarray(d, dtype=float), bounds=bounds,
                      method="highs-ipm")
        return float(res.fun) if res.status == 0 else float("inf")

    # ------------------------------------------------------------------ verification
    def kkt_residual(self, z, nu, mu, g, d, Ky=None) -> float:
        """Worst KKT residual of (QP) at ``(z, nu, mu)``: :func:`box_qp_kkt_residual`."""
        return box_qp_kkt_residual(self.H, self.C, self.lb, self.ub, z, nu, mu, g, d, CT=self._CT, Ky=Ky)


def box_qp_kkt_residual(H, C, lb, ub, z, nu, mu, g, d, *, CT=None, Ky=None) -> float:
    """Worst KKT residual of (QP) at ``(z, nu, mu)`` (CasADi's sign convention).

    Stationarity ``H z + g + C'nu + mu`` relative to ``max(1, max|g|)``; absolute:
    equalities ``C z - d``, bound violations, and complementarity (a positive multiplier
    times the gap to its upper bound, a negative one times the gap to its lower bound; a
    multiplier on a missing bound makes the residual infinite). ``Ky``: the product
    ``[[H, C'], [C, 0]] @ (z, nu)`` when the caller has it (it is then not recomputed).
    """
    nz = z.size
    stat = (H @ z + (C.T if CT is None else CT) @ nu if Ky is None else Ky[:nz]) + g + mu
    eq = (C @ z if Ky is None else Ky[nz:]) - d
    viol = np.maximum(z - ub, lb - z)
    with np.errstate(invalid="ignore"):
        comp_up = np.where(mu > 0, mu * (ub - z), 0.0)
        comp_lo = np.where(mu < 0, -mu * (z - lb), 0.0)
    worst = max(np.abs(stat).max(initial=0.0) / max(1.0, np.abs(g).max(initial=0.0)),
                np.abs(eq).max(initial=0.0), viol.max(initial=0.0), 0.0,
                np.abs(comp_up).max(initial=0.0), np.abs(comp_lo).max(initial=0.0))
    return float(worst) if np.isfinite(worst) else float("inf")


class SchurWorkingSet:
    """The working set of the dual active-set method: active bounds (bounded positions ks),
    their columns Yb = (K0^-1 E_W) at the bounded rows, the inverse of the Schur complement
    S_W = Yb[ks] (updated by bordering), multipliers."""

    def __init__(self, nb: int) -> None:
        self.ks: list[int] = []
        self.side = np.zeros(nb, dtype=int)
        self.target = np.zeros(nb)
        self.Yb = np.zeros((nb, 0))
        self.Sinv = np.zeros((0, 0))
        self.mu = np.zeros(0)
        self.ray: tuple[list[int], np.ndarray] | None = None  # (positions, multiplier direction) of a dual ray

    def probe(self, k: int, col: np.ndarray) -> tuple[np.ndarray, float]:
        """(a, sigma): S_W^-1 s and the Schur pivot of adding bounded position k."""
        s = self.Yb[k, :]
        a = self.Sinv @ s
        return a, float(col[k] - s @ a)

    def append(self, k: int, side: int, bound: float, col: np.ndarray, mu_k: float = 0.0,
               a: np.ndarray | None = None, sigma: float | None = None) -> None:
        if a is None:
            a, sigma = self.probe(k, col)
        w = len(self.ks)
        Sinv = np.empty((w + 1, w + 1))
        Sinv[:w, :w] = self.Sinv + np.outer(a, a) / sigma
        Sinv[:w, w] = Sinv[w, :w] = -a / sigma
        Sinv[w, w] = 1.0 / sigma
        self.Sinv = Sinv
        self.ks.append(k)
        self.side[k], self.target[k] = side, bound
        self.Yb = np.column_stack((self.Yb, col))
        self.mu = np.append(self.mu, mu_k)

    def drop(self, i: int) -> None:
        c, b = self.Sinv[i, i], np.delete(self.Sinv[:, i], i)
        rest = np.delete(np.delete(self.Sinv, i, axis=0), i, axis=1)
        self.Sinv = rest - np.outer(b, b) / c
        self.side[self.ks[i]] = 0
        del self.ks[i]
        self.Yb = np.delete(self.Yb, i, axis=1)
        self.mu = np.delete(self.mu, i)

    def refresh(self, y0b: np.ndarray) -> None:
        """Recompute S_W^-1 and the multipliers mu = S_W^-1 (y0_W - b_W) from scratch."""
        S = self.Yb[self.ks, :]
        self.Sinv = np.linalg.inv(0.5 * (S + S.T))
        self.mu = self.Sinv @ (y0b[self.ks] - self.target[self.ks])
