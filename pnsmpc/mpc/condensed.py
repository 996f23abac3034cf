"""Condensed (input-only) QP of P^N, assembled with numpy from the prediction matrices.

Decision variable ``z = (u(0), ..., u(N-1))`` (N m), parameter
``theta = (x0, load, w(0), ..., w(N-1))`` (n + p + N q, q = 0 without an exogenous input).
The predicted states are eliminated,
``x(k) = Gamma_k z + Phi_k theta`` with ``Gamma_k = [P_{k-1}, ..., P_0, 0, ...]``,
``P_l = A^l B``, so the QP reads (a :class:`~pnsmpc.qp.parametric.ParametricQp`)::

    min  1/2 z'H z + (F theta)'z                                  (+ a constant)
    s.t. u_lower + tu(k) <= u(k) <= u_upper - tu(k)               (simple bounds on z)
         x_lower + tx(k) <= x(k) <= x_upper - tx(k),  k = 1..N-1  (general rows, finite sides only)
         x(N) - xO = T z + Tth theta = 0          (terminal "zero": equalities)
         Hf (T z + Tth theta) <= hf               (terminal "polytope": general rows, last)
    and for terminal "ellipsoid":  d'S d <= level,  d = T z + Tth theta (kept in T, Tth).

H = 2 (sum_k Gamma_k'Q_k Gamma_k + Rbar), Q_k = Q (k < N), Q_N = S, is positive definite
because R is. Its blocks are sums along the block diagonals of one Gram matrix
``[P_0..P_{N-1}]' Q [P_0..P_{N-1}]`` (the exogenous columns of F likewise, with
``A^l W``); the columns of F in (x0, load) come from one backward (adjoint) recursion.
Cost at M areas (n = 4M, m = M): O(N^2 m^2 n + N n^3) flops and O(N m (N m + n)) memory;
no (N n) x (N n) matrix is formed.

Exogenous decisions: with ``decide_w_from=j`` the exogenous inputs ``w(j..N-1)`` are
decision variables appended to z (k-major) instead of parameters, e.g. the copies of its
neighbours' trajectories that a consensus scheme's local problem chooses. Their rows of
the cost's full Hessian in ``(z, theta)`` come from the same Gram and adjoint formulas with
``W`` in place of ``B`` (the derivation: ``docs/theory/local_problems.md``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from pnsmpc.errors import ModelError
from pnsmpc.mpc.problem import MpcProblem, as_csr
from pnsmpc.qp.parametric import ParametricQp

__all__ = ["CondensedQp", "build_condensed", "predicted_states"]


@dataclass
class CondensedQp:
    """The condensed QP of an :class:`MpcProblem` and its terminal map.

    Attributes
    ----------
    problem : MpcProblem
    qp : ParametricQp
        The QP in its decisions ``y = (u(0..N-1), decided entries of theta)`` and its
        parameters (the other entries of theta, in order, then any trailing parameters
        added by :meth:`with_parameters`).
    T : ndarray, shape (n, qp.nz)
        x(N) - xO = T y + Tth p.
    Tth : ndarray, shape (n, qp.nth)
    decided : ndarray of int
        Entries of theta = (x0, load, w(0..N-1)) that are decisions (empty by default).
    """

    problem: MpcProblem
    qp: ParametricQp
    T: np.ndarray
    Tth: np.ndarray
    decided: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    def in_qp(self, Gz: np.ndarray, Gth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A map ``Gz z + Gth theta`` (z = u(0..N-1), theta of the problem) in the QP's
        decisions and parameters: ``(Gy, Gp)``."""
        return _split(Gz, Gth, self.decided, self.qp.nth)

    def predicted(self, k, rows=None) -> tuple[np.ndarray, np.ndarray]:
        """x(k)[rows] = Gy y + Gp p for a step k or several, stacked k-major
        (:func:`predicted_states` in the QP's coordinates)."""
        return self.in_qp(*predicted_states(self.problem, k, rows))

    def with_parameters(self, count: int) -> CondensedQp:
        """The same problem with ``count`` trailing parameters (zero columns)."""
        Tth = np.hstack((self.Tth, np.zeros((self.Tth.shape[0], int(count)))))
        return dataclasses.replace(self, qp=self.qp.with_parameters(count), Tth=Tth)

    def add_cost(self, Gy: np.ndarray, Gp: np.ndarray, weight=1.0) -> CondensedQp:
        """The problem with the cost ``1/2 r' diag(weight) r``, ``r = Gy y + Gp p``, added
        (:meth:`pnsmpc.qp.parametric.ParametricQp.add_cost`)."""
        return dataclasses.replace(self, qp=self.qp.add_cost(Gy, Gp, weight=weight))


def _split(Gz: np.ndarray, Gth: np.ndarray, decided: np.ndarray, nth: int) -> tuple[np.ndarray, np.ndarray]:
    """(Gz, Gth) with the ``decided`` columns of Gth moved to decisions; Gth padded to ``nth``."""
    if not decided.size and Gth.shape[1] == nth:
        return Gz, Gth
    keep = np.setdiff1d(np.arange(Gth.shape[1]), decided)
    Gp = np.zeros((Gth.shape[0], nth))
    Gp[:, :keep.size] = Gth[:, keep]
    return np.hstack((Gz, Gth[:, decided])), Gp


def _times(Q, X: np.ndarray) -> np.ndarray:
    """Q @ X (Q dense or sparse), by a row scaling when Q is diagonal."""
    d = Q.diagonal()
    if (Q.count_nonzero() if sp.issparse(Q) else np.count_nonzero(Q)) == np.count_nonzero(d):
        return d[:, None] * X
    return Q @ X


def _operator(A):
    """A (dense or sparse) as a CSR matrix when at most a quarter of it is nonzero (Dss:
    neighbours only), else as a dense array."""
    if sp.issparse(A):
        return as_csr(A) if A.count_nonzero() <= 0.25 * A.shape[0] * A.shape[1] else A.toarray()
    if np.count_nonzero(A) <= 0.25 * A.size:
        return sp.csr_matrix(A)
    return A


def _powers(A, B: np.ndarray, N: int) -> np.ndarray:
    """P[l] = A^l B for l = 0..N-1, shape (N, n, cols); A dense or sparse."""
    P = np.empty((N,) + B.shape)
    if N:
        P[0] = B
    for l in range(1, N):
        P[l] = A @ P[l - 1]
    return P


def _cross(P: np.ndarray, Pw: np.ndarray, Q: np.ndarray, S: np.ndarray) -> np.ndarray:
    """sum_{k=1}^{N} Gamma_k' Q_k Gamma^w_k as an (N m, N q) block matrix.

    Gamma_k = [P_{k-1}, ..., P_0, 0, ...], Gamma^w_k likewise from Pw; Q_k = Q for k < N and
    S for k = N. Block (i, j) is sum_{k > max(i, j)} P_{k-1-i}' Q_k Pw_{k-1-j}.
    """
    N, n, m = P.shape
    q = Pw.shape[2]
    out = np.zeros((N, N, m, q))
    if m == 0 or q == 0:
        return out.reshape(N * m, N * q)
    Pall = P.transpose(1, 0, 2).reshape(n, N * m)
    Wall = Pw.transpose(1, 0, 2).reshape(n, N * q)
    G = (Pall.T @ _times(Q, Wall)).reshape(N, m, N, q).transpose(0, 2, 1, 3)  # G[s, t] = P_s'Q Pw_t
    s, t, valid, (il, jl), (iu, ju) = _diagonals(N)
    # block (i, j), i >= j: sum_{s=0}^{N-2-i} G[s, s+i-j]; j > i: sum_{t=0}^{N-2-j} G[t+j-i, t]
    out[il, jl] = _diagonal_sums(G, s, t, valid)[N - 2 - il, il - jl]
    out[iu, ju] = _diagonal_sums(G, t, s, valid)[N - 2 - ju, ju - iu]
    if S.count_nonzero() if sp.issparse(S) else np.any(S):
        T = P[::-1].transpose(1, 0, 2).reshape(n, N * m)  # [P_{N-1}, ..., P_0]
        Tw = Pw[::-1].transpose(1, 0, 2).reshape(n, N * q)
        return out.transpose(0, 2, 1, 3).reshape(N * m, N * q) + T.T @ (S @ Tw)
    return out.transpose(0, 2, 1, 3).reshape(N * m, N * q)


@lru_cache(maxsize=8)
def _diagonals(N: int):
    """Index arrays of :func:`_cross` for horizon N: the pairs (s, s + d) with s + d < N (as
    rows and columns, and as a mask of the (s, d) grid), and the block indices (i, j) with
    i >= j and with j > i (i, j < N - 1)."""
    s, d = np.meshgrid(np.arange(N), np.arange(N), indexing="ij")
    valid = s + d < N
    j, i = np.tril_indices(N - 1, -1)
    return s[valid], (s + d)[valid], valid, np.tril_indices(N - 1), (i, j)


def _diagonal_sums(G: np.ndarray, rows: np.ndarray, cols: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """C[s, d] = sum_{t <= s} G[rows, cols] along each diagonal d (``valid``: the entries of the
    (s, d) grid that exist), one running sum over s for every d at once."""
    C = np.zeros(valid.shape + G.shape[2:])
    C[valid] = G[rows, cols]
    return np.cumsum(C, axis=0, out=C)


def _free_response(pb: MpcProblem, A, steps: int | None = None) -> np.ndarray:
    """Phi[k] = d x(k) / d (x0, load) for k = 0..steps (default N), shape (steps+1, n, n+p)."""
    n, p = pb.n, pb.p
    N = pb.N if steps is None else steps
    Phi = np.empty((N + 1, n, n + p))
    Phi[0] = np.hstack((np.eye(n), np.zeros((n, p))))
    for k in range(N):
        Phi[k + 1] = A @ Phi[k]
        Phi[k + 1][:, n:] += pb.L
    return Phi


def _adjoint(pb: MpcProblem, A, Phi: np.ndarray) -> np.ndarray:
    """Lam_{i+1} for i = 0..N-1 as ``lam[:, i]``, shape (n, N, n+p), by the adjoint recursion
    Lam_k = Q_k (Phi_k - [0, Ex]) + A' Lam_{k+1}, Lam_N = S (Phi_N - [0, Ex])."""
    n, p, N = pb.n, pb.p, pb.N

    def shifted(k: int) -> np.ndarray:  # Phi_k - [0, Ex]
        out = Phi[k].copy()
        out[:, n:] -= pb.Ex
        return out

    lam = np.empty((n, N, n + p))  # lam[:, i] = Lam_{i+1}, laid out for the product with B'
    cur = pb.S @ shifted(N)
    lam[:, N - 1] = cur
    for i in range(N - 2, -1, -1):
        cur = _times(pb.Q, shifted(i + 1)) + A.T @ cur
        lam[:, i] = cur
    return lam


def _gradient_x0_load(pb: MpcProblem, A, Phi: np.ndarray) -> np.ndarray:
    """Columns of F in (x0, load): 2 B' Lam_{i+1} - 2 R [0, Eu] (:func:`_adjoint`)."""
    n, m, p, N = pb.n, pb.m, pb.p, pb.N
    lam = _adjoint(pb, A, Phi)
    F = (pb.B.T @ lam.reshape(n, N * (n + p))).reshape(m, N, n + p)
    del lam
    RUO = np.hstack((np.zeros((m, n)), pb.R @ pb.Eu))
    F *= 2.0
    F -= 2.0 * RUO[:, None, :]
    return F.transpose(1, 0, 2).reshape(N * m, n + p)


def _trajectory(pb: MpcProblem, P: np.ndarray, Pw: np.ndarray, Phi: np.ndarray, idx: np.ndarray,
                steps) -> tuple[np.ndarray, np.ndarray]:
    """x(k)[idx] = Gz z + Gth theta for k in ``steps``, stacked k-major: (Gz, Gth)."""
    n, m, p, q, N = pb.n, pb.m, pb.p, pb.q, pb.N
    steps = list(steps)
    ni, nth = idx.size, pb.n_theta
    rows = np.zeros((len(steps), ni, N * m))
    rows_th = np.zeros((len(steps), ni, nth))
    for r, k in enumerate(steps):
        if k:
            rows[r, :, :k * m] = P[k - 1::-1, idx].transpose(1, 0, 2).reshape(ni, k * m)
        rows_th[r, :, :n + p] = Phi[k][idx]
        if q and k:
            rows_th[r, :, n + p:n + p + k * q] = Pw[k - 1::-1, idx].transpose(1, 0, 2).reshape(ni, k * q)
    return rows.reshape(-1, N * m), rows_th.reshape(-1, nth)


def _state_rows(pb: MpcProblem, P: np.ndarray, Pw: np.ndarray, Phi: np.ndarray):
    """Rows of the finite state bounds at k = 1..N-1: (A, lba, uba, Ath), k-major."""
    N = pb.N
    idx = np.flatnonzero(np.isfinite(pb.x_lower) | np.isfinite(pb.x_upper))
    rows, rows_th = _trajectory(pb, P, Pw, Phi, idx, range(1, N))
    lo = np.tile(pb.x_lower[idx], N - 1)
    up = np.tile(pb.x_upper[idx], N - 1)
    if pb.x_tightening is not None:
        lo += pb.x_tightening[:, idx].ravel()
        up -= pb.x_tightening[:, idx].ravel()
    # x(k)_i = rows z + rows_th theta in [lo, up]  <=>  lo - rows_th theta <= rows z <= up - ...
    return rows, lo, up, -rows_th


def _terminal_map(pb: MpcProblem, P: np.ndarray, Pw: np.ndarray, Phi: np.ndarray):
    """x(N) - xO = T z + Tth theta."""
    n, p, N, q = pb.n, pb.p, pb.N, pb.q
    T = P[::-1].transpose(1, 0, 2).reshape(n, N * pb.m)
    Tth = np.zeros((n, pb.n_theta))
    Tth[:, :n + p] = Phi[N]
    Tth[:, n:n + p] -= pb.Ex
    if q:
        Tth[:, n + p:] = Pw[::-1].transpose(1, 0, 2).reshape(n, N * q)
    return T, Tth


def _hessian(pb: MpcProblem, P: np.ndarray) -> np.ndarray:
    """H = sym(2 (sum_k Gamma_k'Q_k Gamma_k + blkdiag(R, ..., R))), in place: the values of
    ``H = 2 (X + kron(I, R)); H = (H + H')/2`` without the kron and product copies."""
    N, m = pb.N, pb.m
    H = _cross(P, P, pb.Q, pb.S)
    H += 0.0  # as X + kron(I, R) off the diagonal blocks (x + 0.0: -0.0 becomes +0.0)
    for i in range(N):
        H[i * m:(i + 1) * m, i * m:(i + 1) * m] += pb.R
    H *= 2.0
    out = H + H.T
    out *= 0.5
    return out


def build_condensed(problem: MpcProblem, decide_w_from: int | None = None) -> CondensedQp:
    """Build the condensed QP of ``problem`` (numpy assembly, see the module docstring).

    Parameters
    ----------
    problem : MpcProblem
    decide_w_from : int, optional
        ``j`` in 0..N: the exogenous inputs w(j..N-1) are decision variables, appended to
        z (k-major), and theta keeps (x0, load, w(0..j-1)); None (default): all of w is
        in theta.

    Raises
    ------
    ModelError
        For a ``decide_w_from`` outside 0..N.
    """
    pb = problem
    N, m, q = pb.N, pb.m, pb.q
    if decide_w_from is not None and (isinstance(decide_w_from, bool) or int(decide_w_from) != decide_w_from
                                      or not 0 <= int(decide_w_from) <= N):
        raise ModelError(f"decide_w_from is {decide_w_from!r} but should be an integer in 0..{N}")
    A = _operator(pb.A)
    P = _powers(A, pb.B, N)
    Pw = _powers(A, pb.W, N)
    Phi = _free_response(pb, A)
    H = _hessian(pb, P)
    F = np.empty((N * m, pb.n_theta))
    F[:, :pb.n + pb.p] = _gradient_x0_load(pb, A, Phi)
    if q:
        F[:, pb.n + pb.p:] = 2.0 * _cross(P, Pw, pb.Q, pb.S)
    Ag, lba, uba, Ath = _state_rows(pb, P, Pw, Phi)
    T, Tth = _terminal_map(pb, P, Pw, Phi)
    if pb.terminal == "zero":
        Aeq, beq, Eeq = T, np.zeros(pb.n), -Tth
    else:
        Aeq, beq, Eeq = np.zeros((0, N * m)), np.zeros(0), np.zeros((0, pb.n_theta))
    if pb.terminal == "polytope":  # Hf (T z + Tth theta) <= hf
        Ag, Ath = np.vstack((Ag, pb.Hf @ T)), np.vstack((Ath, -(pb.Hf @ Tth)))
        lba, uba = np.concatenate((lba, np.full(pb.hf.size, -np.inf))), np.concatenate((uba, pb.hf))
    lbz, ubz = np.tile(pb.u_lower, N), np.tile(pb.u_upper, N)
    if pb.u_tightening is not None:
        lbz += pb.u_tightening.ravel()
        ubz -= pb.u_tightening.ravel()
    qp = ParametricQp(H=H, F=F, lbz=lbz, ubz=ubz, A=Ag, lba=lba, uba=uba, Ath=Ath, Aeq=Aeq, beq=beq, Eeq=Eeq)
    cq = CondensedQp(problem=pb, qp=qp, T=T, Tth=Tth)
    if decide_w_from is None or int(decide_w_from) == N or not q:
        return cq
    return _decide_exogenous(cq, A, Pw, Phi, int(decide_w_from))


def _decide_exogenous(cq: CondensedQp, A, Pw: np.ndarray, Phi: np.ndarray, first: int) -> CondensedQp:
    """``cq`` with w(first..N-1) moved from theta to the decisions (module docstring).

    The cost in (z, theta) is ``1/2 z'Hz + z'F theta + 1/2 theta'H_tt theta``; the rows of
    ``H_tt`` of w are ``2 W' Lam`` in (x0, load) (:func:`_adjoint`) and
    ``2 sum_k Gamma^w_k' Q_k Gamma^w_k`` in w (:func:`_cross`).
    """
    pb, qp = cq.problem, cq.qp
    n, p, N, q = pb.n, pb.p, pb.N, pb.q
    off = n + p
    decided = np.arange(off + first * q, off + N * q)
    keep = np.setdiff1d(np.arange(pb.n_theta), decided)
    lam = _adjoint(pb, A, Phi)
    Hw = np.empty((N * q, pb.n_theta))  # the rows of H_tt of w(0..N-1)
    Hw[:, :off] = 2.0 * (pb.W.T @ lam.reshape(n, N * off)).reshape(q, N, off).transpose(1, 0, 2).reshape(N * q, off)
    Hw[:, off:] = 2.0 * _cross(Pw, Pw, pb.Q, pb.S)
    Hd = Hw[decided - off]
    nz, nd = qp.nz, decided.size
    H = np.empty((nz + nd, nz + nd))
    H[:nz, :nz] = qp.H
    H[:nz, nz:] = qp.F[:, decided]
    H[nz:, :nz] = qp.F[:, decided].T
    H[nz:, nz:] = 0.5 * (Hd[:, decided] + Hd[:, decided].T)
    A_y, Ath_p = _split(qp.A, -qp.Ath, decided, keep.size)  # A z - Ath theta within [lba, uba]
    Aeq_y, Eeq_p = _split(qp.Aeq, -qp.Eeq, decided, keep.size)  # Aeq z - Eeq theta = beq
    T, Tth = _split(cq.T, cq.Tth, decided, keep.size)
    free = np.full(nd, np.inf)
    out = ParametricQp(H=H, F=np.vstack((qp.F[:, keep], Hd[:, keep])),
                       lbz=np.concatenate((qp.lbz, -free)), ubz=np.concatenate((qp.ubz, free)),
                       A=A_y, lba=qp.lba, uba=qp.uba, Ath=-Ath_p, Aeq=Aeq_y, beq=qp.beq, Eeq=-Eeq_p)
    return CondensedQp(problem=pb, qp=out, T=T, Tth=Tth, decided=decided)


def predicted_states(problem: MpcProblem, k, rows=None) -> tuple[np.ndarray, np.ndarray]:
    """Affine map of predicted states: x(k)[rows] = Gz @ z + Gth @ theta.

    For cost terms on chosen predicted states (e.g. a distributed scheme's angles), to be
    added with :meth:`pnsmpc.qp.parametric.ParametricQp.add_cost`.

    Parameters
    ----------
    problem : MpcProblem
    k : int or sequence of int
        Prediction step(s), 0..N; for several, the maps are stacked k-major.
    rows : array_like of int, optional
        State indices (default: all n).

    Returns
    -------
    Gz : ndarray, shape (len(k) len(rows), N m)
    Gth : ndarray, shape (len(k) len(rows), n_theta)
    """
    pb = problem
    steps = [k] if np.ndim(k) == 0 else list(k)
    for s in steps:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 0 <= s <= pb.N:
            raise ModelError(f"k is {s!r} but should be an integer in 0..{pb.N}")
    steps = [int(s) for s in steps]
    idx = np.arange(pb.n) if rows is None else np.asarray(rows, dtype=int).ravel()
    A, last = _operator(pb.A), max(steps)
    return _trajectory(pb, _powers(A, pb.B, last), _powers(A, pb.W, last), _free_response(pb, A, last), idx, steps)
