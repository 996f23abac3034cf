"""The convex (E = S^-1, Y = K E) form of the design, built and solved with cvxpy.

In coordinates x = T z, u = W v (see :mod:`lmi.scaling`) the problem is::

    maximize    sum_k log det E_kk                      (log det E; E block-diagonal)
    subject to  [ E - V - U    (A E + B Y)' ]
                [ A E + B Y    E            ]  >= 0      (main LMI, size 2n)
                [ V_k  (Cq_k E_kk)' ; Cq_k E_kk  I ] >= 0  (V >= E Q E, per Q-block)
                [ U_k  (Cr_k Y_k)'  ; Cr_k Y_k   I ] >= 0  (U >= Y' R Y, per R-block)
                h_i' E h_i <= 1 - backoff                 (state rows, bound 1)
                [ X  G Y ; (G Y)'  E ] >= 0,  X_jj <= 1 - backoff   (input rows)

with Cq'Cq = Q + backoff I and Cr'Cr = R. Together the first three say
E - E Q E - Y'RY - (AE+BY)' E^-1 (AE+BY) >= 0, i.e. (A+BK)'S(A+BK) - S <= -Q - K'RK
multiplied by E on both sides; the input LMI says (G K E K' G')_jj <= 1, i.e.
``|g_j' K x| <= 1`` on ``{x' S x <= 1}``. V, U and the input cones are per block when Q, R
and G are conformal with the partition. Clarabel's KKT carries a dense block per PSD
cone, so several small cones cost far less than the textbook single (3n+m) LMI.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ._validate import Problem
from .scaling import block_inv
from .settings import CHORDAL_MIN_STATES, DEFAULT_CLARABEL
from .structure import block_masks, general_map, symmetric_map


@dataclass
class RawSolution:
    """Solver output mapped back to original coordinates (not yet certified)."""

    E: np.ndarray | None
    K: np.ndarray | None
    status: str
    compile_time: float
    solve_time: float
    iterations: int | None


def _factor(M: np.ndarray) -> np.ndarray:
    """C with C'C = M for symmetric PSD M, dropping numerically null directions."""
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    keep = lam > 1e-13 * max(lam.max(initial=0.0), 1e-300)
    return np.sqrt(lam[keep])[:, None] * V[:, keep].T


def solve_scaled(
    prob: Problem,
    T: np.ndarray,
    W: np.ndarray,
    backoff: float = 0.0,
    solver_options: dict | None = None,
) -> RawSolution:
    """Build and solve the design in coordinates x = T z, u = W v.

    Parameters
    ----------
    prob : Problem
        Validated problem (original coordinates).
    T, W : ndarray
        Invertible state and input changes of coordinates, block-diagonal for the
        partition (see :mod:`lmi.scaling`).
    backoff : float
        Tightening of the Lyapunov inequality (Q + backoff I in scaled coordinates) and
        of the constraints (bound 1 - backoff), used to repair a failed certificate.
    solver_options : dict, optional
        Clarabel settings overriding :data:`DEFAULT_CLARABEL`.

    Returns
    -------
    RawSolution
    """
    tic = time.perf_counter()
    n, m = prob.B.shape
    Tinv = block_inv(T, prob.state_sizes)
    problem, e, y, PE, PY = _build(prob, T, W, Tinv, backoff)
    opts = dict(DEFAULT_CLARABEL)
    # Chordal decomposition costs accuracy on small dense LMIs (the benchmark's) but is
    # what makes large sparse ones tractable (block design, 10 areas: 18 s -> 3.7 s;
    # 20 areas: > 300 s -> 44 s); every answer is certified either way.
    opts["chordal_decomposition_enable"] = n >= CHORDAL_MIN_STATES
    opts.update(solver_options or {})
    build = time.perf_counter() - tic
    status, compile_time, solve_time, iters = _solve(problem, opts, build)
    if e.value is None or y.value is None:
        return RawSolution(None, None, status, compile_time, solve_time, iters)
    Ez = (PE @ e.value).reshape((n, n), order="F")
    Yz = (PY @ y.value).reshape((m, n), order="F")
    E_orig = T @ Ez @ T.T
    Kz = _block_solve(Yz, Ez, prob)
    K_orig = W @ Kz @ Tinv
    return RawSolution(E_orig, K_orig, status, compile_time, solve_time, iters)


def _build(prob: Problem, T: np.ndarray, W: np.ndarray, Tinv: np.ndarray, backoff: float):
    """The cvxpy problem in scaled coordinates and its variables: (problem, e, y, PE, PY)."""
    A, B, n, m = prob.A, prob.B, *prob.B.shape
    Az = Tinv @ A @ T
    Bz = Tinv @ B @ W
    Hz = prob.H @ T
    Gz = prob.G @ W
    mask_e, mask_y = block_masks(prob.state_sizes, prob.input_sizes)
    PE, PY = symmetric_map(mask_e), general_map(mask_y)
    e = cp.Variable(PE.shape[1])
    y = cp.Variable(PY.shape[1])
    E = cp.reshape(PE @ e, (n, n), order="F")
    Y = cp.reshape(PY @ y, (m, n), order="F")
    blocks = _blocks(prob)
    Qz = T.T @ prob.Q @ T + backoff * np.eye(n)
    Rz = W.T @ prob.R @ W
    # V >= E Q E and U >= Y' R Y, block by block when Q (resp. R) is conformal with
    # the partition (then E Q E, Y' R Y are block-diagonal): small cones instead of
    # one of size 2n, which is what makes the block design fast in Clarabel.
    q_blocks = blocks if _conformal(Qz, blocks, 0, 0) else [(slice(0, n), slice(0, m))]
    r_blocks = blocks if _conformal(Rz, blocks, 1, 1) else [(slice(0, n), slice(0, m))]
    cons = []
    V = _psd_bound(cons, n, [(s, Cq @ E[s, s]) for s, _ in q_blocks
                             for Cq in [_factor(Qz[s, s])]])
    U = _psd_bound(cons, n, [(s, Cr @ Y[i, s]) for s, i in r_blocks
                             for Cr in [_chol_t(Rz[i, i])]])
    AEBY = Az @ E + Bz @ Y
    main = cp.bmat([[E - V - U, AEBY.T], [AEBY, E]])
    # every block matrix is symmetric by construction (same affine entries), so no
    # explicit symmetrization (0.5 (L + L')) is needed; it halves the compile time
    cons.append(main >> 0)
    if Hz.shape[0]:
        cons.append(cp.sum(cp.multiply(Hz @ E, Hz), axis=1) <= 1.0 - backoff)
    for s, i, rows in _input_groups(Gz, blocks, n, m):
        GY = Gz[np.ix_(rows, np.arange(m)[i])] @ Y[i, s]
        X = cp.Variable((rows.size, rows.size), symmetric=True)
        Ui = cp.bmat([[X, GY], [GY.T, E[s, s]]])
        cons += [Ui >> 0, cp.diag(X) <= 1.0 - backoff]
    objective = sum(cp.log_det(E[s, s]) for s, _ in blocks)
    return cp.Problem(cp.Maximize(objective), cons), e, y, PE, PY


def _solve(problem, opts: dict, build: float) -> tuple[str, float, float, int | None]:
    """Solve with Clarabel: (status, compile time incl. ``build``, solve time, iterations)."""
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": the status is recorded and every answer is
            # certified anyway, so the warning is noise for the caller
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=cp.CLARABEL, **opts)
        status = str(problem.status)
    except cp.error.SolverError:
        status = "solver_error"
    stats = problem.solver_stats
    compile_time = build + float(problem.compilation_time or 0.0)
    solve_time = float(stats.solve_time) if stats and stats.solve_time else 0.0
    iters = stats.num_iters if stats else None
    return status, compile_time, solve_time, iters


def _block_solve(Yz: np.ndarray, Ez: np.ndarray, prob: Problem) -> np.ndarray:
    """K = Y E^-1 computed block by block, so that block structure is exact."""
    K = np.zeros_like(Yz)
    s0 = np.concatenate([[0], np.cumsum(prob.state_sizes)])
    i0 = np.concatenate([[0], np.cumsum(prob.input_sizes)])
    for k in range(prob.state_sizes.size):
        sl, il = slice(s0[k], s0[k + 1]), slice(i0[k], i0[k + 1])
        if il.stop > il.start:
            K[il, sl] = np.linalg.solve(Ez[sl, sl].T, Yz[il, sl].T).T
    return K


def _chol_t(M: np.ndarray) -> np.ndarray:
    return np.linalg.cholesky(0.5 * (M + M.T)).T


def _blocks(prob: Problem) -> list[tuple[slice, slice]]:
    s0 = np.concatenate([[0], np.cumsum(prob.state_sizes)])
    i0 = np.concatenate([[0], np.cumsum(prob.input_sizes)])
    return [(slice(s0[k], s0[k + 1]), slice(i0[k], i0[k + 1]))
            for k in range(prob.state_sizes.size)]


def _conformal(M: np.ndarray, blocks, a: int, b: int) -> bool:
    """Whether M is block-diagonal for the slices number a (rows) and b (cols)."""
    mask = np.zeros(M.shape, dtype=bool)
    for blk in blocks:
        mask[blk[a], blk[b]] = True
    return not np.any(M[~mask])


def _psd_bound(cons: list, n: int, parts) -> cp.Expression:
    """Block-diagonal Z with Z_s >= F_s' F_s for each (slice s, F_s); returns Z."""
    rows = []
    for s, F in parts:
        k = s.stop - s.start
        Z = cp.Variable((k, k), symmetric=True)
        blk = cp.bmat([[Z, F.T], [F, np.eye(F.shape[0])]])
        cons.append(blk >> 0)
        rows.append((s, Z))
    if len(rows) == 1 and rows[0][0].stop - rows[0][0].start == n:
        return rows[0][1]
    grid = [[Z if s is t else np.zeros((s.stop - s.start, t.stop - t.start))
             for t, _ in rows] for s, Z in rows]
    return cp.bmat(grid)


def _input_groups(G: np.ndarray, blocks, n: int, m: int):
    """Yield (state slice, input slice, row indices) of the input-constraint cones.

    Rows whose inputs all lie in one block go to that block's small cone when the
    gain is block-diagonal; otherwise all rows share one cone over the full state.
    """
    if G.shape[0] == 0:
        return
    owner = np.full(G.shape[0], -1)
    for k, (_, i) in enumerate(blocks):
        inside = np.all(G[:, np.r_[0:i.start, i.stop:m]] == 0, axis=1)
        owner[(owner == -1) & inside & np.any(G[:, i] != 0, axis=1)] = k
    if len(blocks) > 1 and np.all(owner >= 0):
        for k, (s, i) in enumerate(blocks):
            rows = np.flatnonzero(owner == k)
            if rows.size:
                yield s, i, rows
    else:
        yield slice(0, n), slice(0, m), np.arange(G.shape[0])


def structured_stability_margin(prob: Problem, solver_options: dict | None = None) -> float:
    """Phase-I diagnosis: the largest s with E - (AE+BY)'E^-1(AE+BY) >= s I, 0 < E <= I.

    E and Y have the problem's block pattern. s > 0 iff some structured K makes A + BK
    Schur with a Lyapunov matrix of that structure (the Q, R terms can then be met by
    scaling E down), so s <= 0 proves the structured design infeasible.

    Returns
    -------
    float
        The optimal s (nan if the solver failed).
    """
    n, m = prob.B.shape
    mask_e, mask_y = block_masks(prob.state_sizes, prob.input_sizes)
    PE, PY = symmetric_map(mask_e), general_map(mask_y)
    e, y, s = cp.Variable(PE.shape[1]), cp.Variable(PY.shape[1]), cp.Variable()
    E = cp.reshape(PE @ e, (n, n), order="F")
    Y = cp.reshape(PY @ y, (m, n), order="F")
    F = prob.A @ E + prob.B @ Y
    L = cp.bmat([[E - s * np.eye(n), F.T], [F, E]])
    cons = [0.5 * (L + L.T) >> 0, np.eye(n) - E >> 0]
    problem = cp.Problem(cp.Maximize(s), cons)
    opts = dict(DEFAULT_CLARABEL)
    opts.update(solver_options or {})
    opts.update(max_iter=max(100, int(opts.get("max_iter", 100))))
    try:
        with warnings.catch_warnings():  # the status is read below; cvxpy's warning is noise
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=cp.CLARABEL, **opts)
    except cp.error.SolverError:
        return float("nan")
    return float(s.value) if s.value is not None else float("nan")
