"""The area split of the sparse MPC's KKT matrix: per-area interiors and an angle interface.

With the ``Dss`` model of a power network (4 states per area, one input per area, ``A_ij``
zero outside its angle column) area i's dynamics see its neighbours only through the angle
columns ``A_ij[:, THETA]``. When these are all multiples of one vector ``v_i`` (``Dss``:
``v_i`` is area i's integral of ``expm(A_ii s)`` times its speed row, the multiple its tie
coefficient), the coupling of area i at stage k is the scalar
``s_i(k) = sum_j c_ij theta_j(k)`` with ``A_ij[:, THETA] = c_ij v_i``.

The KKT matrix ``K0 = [[H, C'], [C, 0]]`` of :mod:`pnsmpc.control.sparse` is then extended
by ``s_i(k)`` and the multiplier ``sigma_i(k)`` of its definition (k = 1..N-1): the rows of
``C`` use ``v_i s_i(k)`` in place of the neighbours' angles, and ``s_i(k) - sum_j c_ij
theta_j(k) = 0`` is added. Eliminating ``(s, sigma)`` gives back ``K0``. In the extension
each area's **interior** (its inputs, its non-angle states, ``s_i`` and its dynamics
multipliers: ``9 N - 4`` unknowns) couples only to its own **interface** (its angles
``theta_i(1..N-1)`` and ``sigma_i(1..N-1)``), and the interfaces of neighbours couple by
``-c_ij`` entries: the split of :class:`pnsmpc.qp.area_kkt.AreaKkt`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.network.layout import OMEGA, STATES_PER_AREA, THETA

__all__ = ["AREA_SPLIT_MAX_HORIZON", "RANK_ONE_RTOL", "area_split"]

AREA_SPLIT_MAX_HORIZON = 30
"""Longest horizon of the split: an area's interior (``9 N - 4`` unknowns) is factorized
dense, ``8 (9 N)^2`` bytes per area (137 MB at N = 15 and 1000 areas, 570 MB at N = 30),
where QDLDL's factor keeps the time stages sparse (at N = 400 and 10 areas the interiors
would take 1 GB, the LDL' factor 0.15 GB)."""

RANK_ONE_RTOL = 1e-12
"""An angle column counts as a multiple of ``v_i`` when its remainder is at most this
fraction of its norm (``Dss``: rounding level)."""


def _is_diagonal(X: sp.spmatrix) -> bool:
    coo = sp.coo_matrix(X)
    return bool(np.all(coo.row[coo.data != 0] == coo.col[coo.data != 0]))


def _couplings(A: sp.csr_matrix, M: int):
    """(v (M, 4), areas i, neighbours j, c_ij, the columns A_ij[:, THETA]) of the rank-one angle
    couplings, or None when A has no such form."""
    coo = sp.coo_matrix(A)
    keep = coo.data != 0
    r, c, val = coo.row[keep], coo.col[keep], coo.data[keep]
    ai, aj = r // STATES_PER_AREA, c // STATES_PER_AREA
    cross = ai != aj
    if np.any(c[cross] % STATES_PER_AREA != THETA):
        return None
    pairs = ai[cross] * M + aj[cross]
    uniq, inv = np.unique(pairs, return_inverse=True)
    cols = np.zeros((uniq.size, STATES_PER_AREA))
    cols[inv, r[cross] % STATES_PER_AREA] = val[cross]
    pi, pj = uniq // M, uniq % M
    norms = np.linalg.norm(cols, axis=1)
    v = np.zeros((M, STATES_PER_AREA))
    best = np.full(M, -1.0)
    for k in np.argsort(norms):  # the largest column of each area last: it sets v_i
        if norms[k] > best[pi[k]]:
            best[pi[k]] = norms[k]
            v[pi[k]] = cols[k] / norms[k]
    v[best < 0, OMEGA] = 1.0  # an area without ties: any v_i (its s_i = 0 by its sigma_i row)
    coef = np.einsum("kq,kq->k", cols, v[pi])
    rest = np.linalg.norm(cols - coef[:, None] * v[pi], axis=1)
    if np.any(rest > RANK_ONE_RTOL * norms):
        return None
    return v, pi, pj, coef, cols


def area_split(pb: MpcProblem, iu: list[int], ix: list[int], nz: int, K0: sp.spmatrix):
    """``(Ke, interior, interface)`` for :class:`pnsmpc.qp.area_kkt.AreaKkt`, or None.

    Parameters
    ----------
    pb : MpcProblem
        Terminal "zero", no exogenous input.
    iu, ix, nz :
        The layout of :func:`pnsmpc.control.sparse._layout`.
    K0 : sparse matrix
        ``[[H, C'], [C, 0]]`` of that layout.

    Returns
    -------
    tuple or None
        None when the problem does not have the structure of the module docstring (4 states
        and one input per area, diagonal weights, rank-one angle couplings) or its horizon is
        not in ``2 .. AREA_SPLIT_MAX_HORIZON``.
    """
    n, M, N = pb.n, pb.m, pb.N
    if pb.terminal != "zero" or pb.q or not 2 <= N <= AREA_SPLIT_MAX_HORIZON or n != STATES_PER_AREA * M:
        return None
    A, B = sp.csr_matrix(pb.A), sp.coo_matrix(pb.B)
    if np.any(B.row[B.data != 0] // STATES_PER_AREA != B.col[B.data != 0]):
        return None
    if not (_is_diagonal(pb.Q) and _is_diagonal(pb.R)):
        return None
    found = _couplings(A, M)
    if found is None:
        return None
    v, pi, pj, coef, exact = found
    n0 = K0.shape[0]
    steps = np.arange(1, N)
    s_idx = n0 + (steps[:, None] - 1) * M + np.arange(M)  # (N-1, M)
    g_idx = s_idx + (N - 1) * M
    lam = nz + np.arange(N)[:, None] * n + np.arange(n)  # (N, n): row of lambda_k
    theta = np.array([ix[k] for k in steps])[:, None] + STATES_PER_AREA * np.arange(M) + THETA  # (N-1, M)
    # the couplings lambda_i(k) x theta_j(k) of C, removed, and their replacements
    q = np.arange(STATES_PER_AREA)
    rows_c = (lam[steps][:, pi[:, None] * STATES_PER_AREA + q]).ravel()  # (N-1, E, 4)
    cols_c = np.repeat(theta[:, pj], STATES_PER_AREA, axis=1).ravel()
    vals_c = np.tile(exact.ravel(), N - 1)  # removed exactly; replaced to rounding
    rows_v = lam[steps][:, np.arange(M)[:, None] * STATES_PER_AREA + q].ravel()
    cols_v = np.repeat(s_idx, STATES_PER_AREA, axis=1).ravel()
    vals_v = np.tile(v.ravel(), N - 1)
    rows = np.concatenate((rows_c, rows_v, g_idx.ravel(), g_idx[:, pi].ravel()))
    cols = np.concatenate((cols_c, cols_v, s_idx.ravel(), theta[:, pj].ravel()))
    vals = np.concatenate((-vals_c, vals_v, np.ones(M * (N - 1)), np.tile(-coef, N - 1)))
    n_e = n0 + 2 * M * (N - 1)
    X = sp.csr_matrix((vals, (rows, cols)), shape=(n_e, n_e))
    Ke = sp.block_diag((K0, sp.csr_matrix((n_e - n0, n_e - n0))), format="csr") + X + X.T
    Ke.eliminate_zeros()
    area = np.arange(M)
    u = np.array(iu)[:, None] + area  # (N, M)
    xs = (np.array([ix[k] for k in steps])[:, None, None] + STATES_PER_AREA * area[:, None]
          + np.array([a for a in range(STATES_PER_AREA) if a != THETA]))  # (N-1, M, 3)
    lam_i = lam.reshape(N, M, STATES_PER_AREA)
    interior = np.hstack((u.T, xs.transpose(1, 0, 2).reshape(M, -1), s_idx.T,
                          lam_i.transpose(1, 0, 2).reshape(M, -1)))
    interface = np.hstack((theta.T, g_idx.T))
    return Ke, interior, interface
