"""Exact solves with a KKT matrix through per-area interiors and a sparse interface.

A symmetric KKT matrix ``K0`` (n0 unknowns) is given with an **extension** ``Ke``: a
symmetric matrix on ``ne >= n0`` unknowns such that ``Ke ye = (r, 0)`` holds exactly when
``K0 y = r`` with ``y = ye[:n0]`` (the added unknowns carry auxiliary equations with a zero
right-hand side). The unknowns of ``Ke`` are split into M groups (areas), each with
``n_i`` **interior** unknowns that couple only to the unknowns of their own group, and
``n_g`` **interface** unknowns that may couple to the interfaces of other groups::

    Ke = [[K_II, K_IG],      K_II = blkdiag(K_1, ..., K_M)        (n_i x n_i blocks)
          [K_GI, K_GG]]      K_IG = blkdiag(E_1, ..., E_M)        (n_i x n_g blocks)

The interiors are eliminated area by area (dense LU with partial pivoting of each
``K_a``): ``Z_a = K_a^-1 E_a`` and the interface Schur complement
``S = K_GG - blkdiag(E_a' Z_a)``, sparse with ``n_g x n_g`` blocks on the area graph of
``K_GG``. ``S`` is factorized by block elimination in a minimum-degree order of that graph
(one ``n_g x n_g`` pivot block per area, LU with partial pivoting, its fill blocks dense)
until the remaining areas are nearly all coupled; they form one dense root block
(Bunch-Kaufman LDL'). A solve is then: the interiors' part (per area, or from a
precomputed map of the right-hand side), a forward and a backward pass over the
eliminated areas in groups of one depth of the elimination tree (a few batched products
per group), the root's two triangular solves, and ``y_I = w - Z y_G``.

Every solve is refined iteratively against the exact ``K0`` (:class:`RefinedKkt`).
"""

from __future__ import annotations

import heapq

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from pnsmpc.errors import ModelError
from pnsmpc.settings import SPARSE_MAX_REFINE, SPARSE_REFINE_TOL, SPARSE_SINGULAR_TOL

__all__ = ["AREA_KKT_PADDING", "AREA_KKT_ROOT_DENSITY", "AreaKkt", "RefinedKkt"]

AREA_KKT_PADDING = 0.25
"""Largest share of zero blocks added to a solve group by padding (see ``AreaKkt._group``)."""
AREA_KKT_ROOT_DENSITY = 0.4
"""The elimination stops, and the remaining areas form the dense root, when the area of least
degree is coupled to at least this fraction of the other remaining areas."""


class _SymmetricFactor:
    """``A = P L D L' P'`` of a dense symmetric matrix (Bunch-Kaufman, LAPACK ``sytrf``: half
    the work of an LU), solved by two triangular solves and D's 1x1/2x2 blocks."""

    def __init__(self, A: np.ndarray) -> None:
        lu, d, perm = sla.ldl(A, lower=True, hermitian=True, overwrite_a=True, check_finite=False)
        self.L = np.ascontiguousarray(lu[perm])
        self.perm = perm
        try:
            self.D_inv = sp.csr_matrix(np.linalg.inv(d)) if d.shape[0] <= 1 else _block_inverse(d)
        except np.linalg.LinAlgError as exc:
            raise ModelError("AreaKkt: the interface root block is singular") from exc

    def solve(self, b: np.ndarray) -> np.ndarray:
        z = sla.solve_triangular(self.L, b[self.perm], lower=True, unit_diagonal=True, check_finite=False)
        z = sla.solve_triangular(self.L, self.D_inv @ z, lower=True, unit_diagonal=True, trans="T",
                                 check_finite=False)
        out = np.empty_like(z)
        out[self.perm] = z
        return out


def _block_inverse(d: np.ndarray) -> sp.csr_matrix:
    """The inverse of a block-diagonal matrix of 1x1 and 2x2 blocks (tridiagonal ``d``), sparse."""
    n = d.shape[0]
    sub = np.diagonal(d, -1)
    rows, cols, vals = [], [], []
    i = 0
    while i < n:
        if i + 1 < n and sub[i] != 0.0:
            blk = np.linalg.inv(d[i:i + 2, i:i + 2])
            rows += [i, i, i + 1, i + 1]
            cols += [i, i + 1, i, i + 1]
            vals += list(blk.ravel())
            i += 2
        else:
            if d[i, i] == 0.0:
                raise np.linalg.LinAlgError("zero pivot")
            rows.append(i)
            cols.append(i)
            vals.append(1.0 / d[i, i])
            i += 1
    out = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    if not np.all(np.isfinite(out.data)):
        raise np.linalg.LinAlgError("singular pivot")
    return out


class RefinedKkt:
    """Solves with the exact matrix ``K`` by a factorization of (a matrix close to) it,
    refined iteratively: subclasses give ``_raw(rhs)``, an approximate ``K^-1 rhs``, and may
    give ``solve_map(theta)`` for ``rhs = rhs_map @ theta`` (then ``has_map`` is true)."""

    has_map = False

    def __init__(self, K: sp.spmatrix) -> None:
        self.K = sp.csr_matrix(K)
        self.n = self.K.shape[0]
        self._norm_inf = float(abs(self.K).sum(axis=1).max()) if self.n else 0.0

    def _raw(self, rhs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def solve(self, rhs: np.ndarray, with_product: bool = False) -> tuple:
        """``(y, max|K y - rhs|)``, and ``K y`` when ``with_product``."""
        return self.refine(rhs, self._raw(rhs), with_product)

    def refine(self, rhs: np.ndarray, y: np.ndarray, with_product: bool = False) -> tuple:
        """Iterative refinement of ``y`` towards ``K^-1 rhs``; ``(y, max|K y - rhs|)``, and
        ``K y`` when ``with_product``."""
        Ky = self.K @ y
        res = rhs - Ky
        err = float(np.abs(res).max(initial=0.0))
        tol = SPARSE_REFINE_TOL * max(1.0, float(np.abs(rhs).max(initial=0.0)),
                                      self._norm_inf * float(np.abs(y).max(initial=0.0)))
        for _ in range(SPARSE_MAX_REFINE):
            if err <= tol:
                break
            y_new = y + self._raw(res)
            Ky_new = self.K @ y_new
            res_new = rhs - Ky_new
            err_new = float(np.abs(res_new).max())
            if err_new >= err:
                break
            y, Ky, res, err = y_new, Ky_new, res_new, err_new
        return (y, err, Ky) if with_product else (y, err)

    def check_regular(self) -> None:
        """Refuse a singular ``K``: a test solve leaves a residual of the order of the right-hand side.

        Raises
        ------
        ModelError
        """
        probe = np.random.default_rng(0).standard_normal(self.n)
        _, res = self.solve(probe)
        if not res <= SPARSE_SINGULAR_TOL * max(1.0, np.abs(probe).max()):
            raise ModelError(f"the KKT matrix ({self.n} x {self.n}) is singular: a test solve left residual "
                             f"{res:.1e} (C not of full row rank, e.g. x(N) = xO not reachable in N steps, "
                             f"or H not positive definite on the null space of C)")


class AreaKkt(RefinedKkt):
    """Solves with ``K0`` through its extension ``Ke`` (see the module docstring).

    Parameters
    ----------
    K0 : sparse matrix, shape (n0, n0)
        The exact KKT matrix (refinement, residuals).
    Ke : sparse matrix, shape (ne, ne)
        Its symmetric extension; ``ne >= n0``.
    interior : int array, shape (M, n_i)
        The interior unknowns of each area (indices into ``Ke``).
    interface : int array, shape (M, n_g)
        The interface unknowns of each area; with ``interior`` every unknown exactly once.
    rhs_map : sparse matrix, shape (n0, n_theta), optional
        A map ``theta -> rhs`` for :meth:`solve_map` (the interiors' part of ``K^-1 rhs_map``
        is precomputed).

    Attributes
    ----------
    M, n_i, n_g : int
        Areas, interior and interface unknowns per area.
    root_areas : int
        Areas of the dense root block.
    interface_entries : int
        Stored entries of the interface factor (what one solve reads, the coupling blocks twice).

    Raises
    ------
    ModelError
        When the split does not fit ``Ke`` (an interior coupled outside its area) or a
        pivot block is singular.
    """

    def __init__(self, K0, Ke, interior: np.ndarray, interface: np.ndarray, rhs_map=None) -> None:
        super().__init__(K0)
        self.interior, self.interface = np.asarray(interior), np.asarray(interface)
        self.M, self.n_i = self.interior.shape
        self.n_g = self.interface.shape[1]
        self.n_e = Ke.shape[0]
        where = np.empty(self.n_e, dtype=int)  # position of each unknown in (interiors, interfaces)
        where[np.concatenate((self.interior.ravel(), self.interface.ravel()))] = np.arange(self.n_e)
        self._gather = where[:self.n]
        K_I, K_IG, blocks = self._split(sp.coo_matrix(Ke))
        self._T = self._RG = None
        local = self._map_columns(sp.csr_matrix(rhs_map)) if rhs_map is not None else None
        self._interiors(K_I, K_IG, blocks, local)
        del K_I, K_IG
        self._factor_interface(blocks)

    # ------------------------------------------------------------------ structure
    def _split(self, Ke: sp.coo_matrix):
        """Dense interior blocks, interior-interface blocks, and the interface blocks {(a, b): block}."""
        M, n_i, n_g = self.M, self.n_i, self.n_g
        owner = np.full(self.n_e, -1)
        local = np.empty(self.n_e, dtype=int)
        inner = np.zeros(self.n_e, dtype=bool)
        for idx, is_inner in ((self.interior, True), (self.interface, False)):
            if np.any(owner[idx.ravel()] >= 0):
                raise ModelError("AreaKkt: an unknown is listed twice in interior/interface")
            owner[idx.ravel()] = np.repeat(np.arange(M), idx.shape[1])
            local[idx.ravel()] = np.tile(np.arange(idx.shape[1]), M)
            inner[idx.ravel()] = is_inner
        if np.any(owner < 0):
            raise ModelError("AreaKkt: an unknown of Ke is neither interior nor interface")
        Ke.sum_duplicates()
        r, c, v = Ke.row, Ke.col, Ke.data
        ir, ic = inner[r], inner[c]
        if np.any((ir | ic) & (owner[r] != owner[c])):
            raise ModelError("AreaKkt: an interior unknown is coupled to another area")
        K_I = np.zeros((M, n_i, n_i))
        sel = ir & ic
        K_I[owner[r[sel]], local[r[sel]], local[c[sel]]] = v[sel]
        K_IG = np.zeros((M, n_i, n_g))
        sel = ir & ~ic
        K_IG[owner[r[sel]], local[r[sel]], local[c[sel]]] = v[sel]
        sel = ~ir & ~ic
        pairs, inv = np.unique(owner[r[sel]] * M + owner[c[sel]], return_inverse=True)
        stack = np.zeros((pairs.size, n_g, n_g))
        stack[inv, local[r[sel]], local[c[sel]]] = v[sel]
        blocks = {divmod(int(pq), M): stack[k] for k, pq in enumerate(pairs)}
        sel = ~ir & ic
        self._K_GI = sp.csr_matrix((v[sel], (owner[r[sel]] * n_g + local[r[sel]], owner[c[sel]] * n_i + local[c[sel]])),
                                   shape=(M * n_g, M * n_i))
        return K_I, K_IG, blocks

    def _interiors(self, K_I: np.ndarray, K_IG: np.ndarray, blocks: dict, local) -> None:
        """Per area: the LU of K_a (in the memory of ``K_I``), Z_a = K_a^-1 E_a, the map's
        K_a^-1 (rhs_map rows) and the interface diagonal block of S."""
        M, n_g = self.M, self.n_g
        # K_a is symmetric: its transpose is K_a in Fortran order, factorized in place
        self._lu = [sla.lu_factor(K_I[a].T, overwrite_a=True, check_finite=False) for a in range(M)]
        if any(not np.all(np.isfinite(lu)) or np.min(np.abs(np.diagonal(lu))) == 0.0 for lu, _ in self._lu):
            raise ModelError("AreaKkt: an interior block is singular")
        rhs = K_IG if local is None else np.concatenate((K_IG, local), axis=2)
        X = np.stack([sla.lu_solve(self._lu[a], rhs[a], check_finite=False) for a in range(M)])
        self._Z = np.ascontiguousarray(X[:, :, :n_g])
        T = X[:, :, n_g:]
        corr = np.swapaxes(K_IG, 1, 2) @ self._Z
        for a in range(M):
            blk = blocks.setdefault((a, a), np.zeros((n_g, n_g)))
            blk -= corr[a]
        if local is not None:
            self._store_map(T)

    # ------------------------------------------------------------------ interface factorization
    def _factor_interface(self, blocks: dict) -> None:
        """Block elimination of S in minimum-degree order, the rest one dense root."""
        M = self.M
        adj = [set() for _ in range(M)]
        for a, b in blocks:
            if a != b:
                adj[a].add(b)
                adj[b].add(a)
        diag = {a: blocks.pop((a, a), np.zeros((self.n_g, self.n_g))) for a in range(M)}
        off = {}
        for (a, b), blk in blocks.items():  # one orientation: off[(a, b)] = S[a, b] with a < b
            key = (min(a, b), max(a, b))
            if key not in off:
                off[key] = blk if a < b else blk.T.copy()
        alive = set(range(M))
        steps = []
        depth = np.zeros(M, dtype=int)  # ties of degree go to the shallower area: fewer solve groups
        heap = [(len(adj[a]), 0, a) for a in range(M)]
        heapq.heapify(heap)
        while heap:
            deg, dep, v = heapq.heappop(heap)
            if v not in alive or deg != len(adj[v]) or dep != depth[v]:
                continue  # a stale entry
            if deg >= AREA_KKT_ROOT_DENSITY * (len(alive) - 1) and len(alive) > 1:
                break
            step = self._eliminate(v, adj, diag, off)
            steps.append(step)
            alive.discard(v)
            for b in step[1]:
                depth[b] = max(depth[b], depth[v] + 1)
                heapq.heappush(heap, (len(adj[b]), int(depth[b]), b))
        self._root = np.array(sorted(alive), dtype=int)
        self._root_lu = self._dense_root(self._root, diag, off) if self._root.size else None
        self.root_areas = int(self._root.size)
        self._groups = self._group(steps)
        self.interface_entries = int(sum(W.size + U.size + L.size for _, _, U, L, W, _ in self._groups)
                                     + (self._root.size * self.n_g) ** 2)

    def _eliminate(self, v: int, adj: list, diag: dict, off: dict):
        """Pivot on area v: W = D_v^-1 [S_vb ...], S_bc -= S_bv W_c; returns (v, B, (U^-1, L^-1 P'), W)
        with D_v = P L U (partial pivoting; the triangular inverses keep the solve backward
        stable where an explicit D_v^-1 would not be: cond(D_v) reaches 1e9)."""
        n_g = self.n_g
        B = sorted(adj[v])
        D = diag.pop(v)
        lu, piv = sla.lu_factor(D, check_finite=False)
        if not np.all(np.isfinite(lu)) or np.min(np.abs(np.diagonal(lu))) == 0.0:
            raise ModelError(f"AreaKkt: the interface pivot block of area {v} is singular")
        perm = np.arange(n_g)
        for i, p in enumerate(piv):
            perm[i], perm[p] = perm[p], perm[i]
        U_inv = sla.lapack.dtrtri(np.triu(lu), lower=0)[0]
        L_inv = sla.lapack.dtrtri(np.tril(lu, -1) + np.eye(n_g), lower=1, unitdiag=1)[0]
        Dinv = (U_inv, L_inv[:, np.argsort(perm)])
        F = np.hstack([off.pop((min(v, b), max(v, b))) if v < b else off.pop((b, v)).T for b in B]) \
            if B else np.zeros((n_g, 0))
        W = sla.lu_solve((lu, piv), F, check_finite=False)
        d = len(B)
        U = (F.T @ W).reshape(d, n_g, d, n_g)
        coupled = set(B)
        for p, b in enumerate(B):  # B is sorted: the blocks (b, c), c after b, are stored as they are
            diag[b] -= U[p, :, p]
            for q in range(p + 1, d):
                key = (b, B[q])
                if key in off:
                    off[key] -= U[p, :, q]
                else:
                    off[key] = -U[p, :, q]
            adj[b] |= coupled
            adj[b].discard(b)
            adj[b].discard(v)
        adj[v] = set()
        return v, B, Dinv, W

    def _dense_root(self, root: np.ndarray, diag: dict, off: dict):
        n_g, R = self.n_g, root.size
        dense = np.zeros((R * n_g, R * n_g))
        for p, a in enumerate(root):
            dense[p * n_g:(p + 1) * n_g, p * n_g:(p + 1) * n_g] = diag[a]
            for q in range(p + 1, R):
                key = (int(a), int(root[q]))
                if key in off:
                    dense[p * n_g:(p + 1) * n_g, q * n_g:(q + 1) * n_g] = off[key]
                    dense[q * n_g:(q + 1) * n_g, p * n_g:(p + 1) * n_g] = off[key].T
        return _SymmetricFactor(dense)

    def _group(self, steps: list) -> list:
        """The eliminations as groups of one depth in the elimination tree: (areas, coupled
        areas, U^-1 stack, L^-1 P' stack, W stack, scatter). Within a depth the areas are
        taken by increasing number of coupled areas and padded to the group's largest (the
        padding points to the unused area M, with zero blocks of W) while that adds at most
        AREA_KKT_PADDING of the group's blocks; scatter = (order, starts, targets) sums the
        group's updates per coupled area (order None: each coupled area once, targets = them)."""
        M = self.M
        depth = np.zeros(M + 1, dtype=int)
        for v, B, _, _ in steps:
            for b in B:
                depth[b] = max(depth[b], depth[v] + 1)
        by_depth: dict[int, list] = {}
        for step in steps:
            by_depth.setdefault(int(depth[step[0]]), []).append(step)
        out = []
        for d in sorted(by_depth):
            batch: list = []
            for step in sorted(by_depth[d], key=lambda st: len(st[1])):
                width = len(step[1])
                used = sum(len(st[1]) for st in batch) + width
                if batch and (len(batch) + 1) * width > (1.0 + AREA_KKT_PADDING) * used:
                    out.append(self._batch(batch))
                    batch = []
                batch.append(step)
            out.append(self._batch(batch))
        return out

    def _batch(self, batch: list) -> tuple:
        M, n_g = self.M, self.n_g
        width = max(len(st[1]) for st in batch)
        Bs = np.full((len(batch), width), M)
        W = np.zeros((len(batch), n_g, n_g * width))
        for i, (_, B, _, Wi) in enumerate(batch):
            Bs[i, :len(B)] = B
            W[i, :, :Wi.shape[1]] = Wi
        flat = Bs.ravel()
        if np.unique(flat).size == flat.size and not np.any(flat == M):
            order, starts, targets = None, None, flat
        else:
            order = np.argsort(flat, kind="stable")
            order = order[flat[order] < M]
            targets, starts = np.unique(flat[order], return_index=True)
        return (np.array([st[0] for st in batch]), Bs, np.stack([st[2][0] for st in batch]),
                np.stack([st[2][1] for st in batch]), W, (order, starts, targets))

    # ------------------------------------------------------------------ solves
    def _solve_interface(self, t: np.ndarray) -> np.ndarray:
        """S^-1 t for t of shape (M, n_g)."""
        n_g = self.n_g
        b = np.zeros((self.M + 1, n_g))  # row M: the padding of the groups (stays zero where read)
        b[:self.M] = t
        for vs, Bs, U_inv, L_inv, W, (order, starts, targets) in self._groups:
            bv = b[vs]
            if Bs.shape[1]:
                upd = (bv[:, None, :] @ W)[:, 0, :].reshape(-1, n_g)
                if order is None:  # every coupled area once in the group
                    b[targets] -= upd
                else:
                    b[targets] -= np.add.reduceat(upd[order], starts, axis=0)
            b[vs] = (U_inv @ (L_inv @ bv[:, :, None]))[:, :, 0]
        if self._root_lu is not None:
            b[self._root] = self._root_lu.solve(b[self._root].ravel()).reshape(-1, n_g)
        for vs, Bs, _, _, W, _ in reversed(self._groups):
            if Bs.shape[1]:
                xb = b[Bs].reshape(len(vs), -1)
                b[vs] -= (W @ xb[:, :, None])[:, :, 0]
        return b[:self.M]

    def _finish(self, w: np.ndarray, r_g: np.ndarray) -> np.ndarray:
        """Given w = K_II^-1 r_I (M, n_i) and r_G (M, n_g): the solution's first n0 entries."""
        t = r_g - (self._K_GI @ w.ravel()).reshape(self.M, self.n_g)
        y_g = self._solve_interface(t)
        y_i = w - (self._Z @ y_g[:, :, None])[:, :, 0]
        return np.concatenate((y_i.ravel(), y_g.ravel()))[self._gather]

    def _raw(self, rhs: np.ndarray) -> np.ndarray:
        r = np.zeros(self.n_e)
        r[:self.n] = rhs
        r_i = r[self.interior]
        w = np.zeros_like(r_i)
        for a in np.flatnonzero(np.any(r_i != 0.0, axis=1)):
            w[a] = sla.lu_solve(self._lu[a], r_i[a], check_finite=False)
        return self._finish(w, r[self.interface])

    def _map_columns(self, R: sp.csr_matrix) -> np.ndarray:
        """rhs_map's interior rows per area on the columns the area uses, (M, n_i, width);
        keeps the columns (M, width; -1: padding) and rhs_map's interface rows."""
        M, n_i, p = self.M, self.n_i, R.shape[1]
        Rext = sp.vstack((R, sp.csr_matrix((self.n_e - self.n, p))), format="csr")
        RI = sp.coo_matrix(Rext[self.interior.ravel()])
        self._RG = Rext[self.interface.ravel()].tocsr()
        self._rhs_map = R
        area = RI.row // n_i
        pair = np.unique(area * p + RI.col)  # the (area, column) pairs in use, sorted
        p_area, p_col = pair // p, pair % p
        slot = np.arange(pair.size) - np.searchsorted(p_area, np.arange(M))[p_area]
        width = int(slot.max(initial=-1)) + 1
        local = np.zeros((M, n_i, width))
        local[area, RI.row % n_i, slot[np.searchsorted(pair, area * p + RI.col)]] = RI.data
        self._map_cols = np.full((M, width), -1)
        self._map_cols[p_area, slot] = p_col
        return local

    def _store_map(self, T: np.ndarray) -> None:
        """The map's interior part K_II^-1 (rhs_map rows) as a sparse matrix (theta -> w)."""
        M, n_i = self.M, self.n_i
        rows = np.broadcast_to(np.arange(M * n_i).reshape(M, n_i, 1), T.shape)
        cols = np.broadcast_to(self._map_cols[:, None, :], T.shape)
        keep = (cols >= 0) & (T != 0.0)
        self._T = sp.csr_matrix((T[keep], (rows[keep], cols[keep])), shape=(M * n_i, self._rhs_map.shape[1]))
        self.has_map = True

    def solve_map(self, theta: np.ndarray, rhs: np.ndarray | None = None, with_product: bool = False) -> tuple:
        """``(y, max|K y - rhs|)`` for ``rhs = rhs_map @ theta`` (interiors from the precomputed
        map), and ``K y`` when ``with_product``; ``rhs``: that product when the caller has it."""
        if self._T is None:
            raise ModelError("AreaKkt.solve_map: built without rhs_map")
        w = (self._T @ theta).reshape(self.M, self.n_i)
        r_g = (self._RG @ theta).reshape(self.M, self.n_g) if self._RG.nnz else np.zeros((self.M, self.n_g))
        y = self._finish(w, r_g)
        return self.refine(self._rhs_map @ theta if rhs is None else rhs, y, with_product)
