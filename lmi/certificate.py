"""A posteriori certificate of a terminal design, computed by eigenvalues.

The solver status is never trusted: every returned design has been checked here, in
the original coordinates and in double precision.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .settings import LYAPUNOV_TOL

__all__ = ["Certificate", "certify", "inverse_blocks"]


@dataclass
class Certificate:
    """Checked properties of (S, K) on the ellipsoid {x : x' S x <= level}.

    Attributes
    ----------
    lyapunov_residual : float
        lambda_max((A+BK)'S(A+BK) - S + Q + K'RK) / lambda_max(S); must be <= tol.
    lyapunov_max_eig : float
        The same largest eigenvalue, unscaled.
    min_eig_S : float
        Smallest eigenvalue of S; must be > 0 (numerically: > n eps lambda_max(S)).
    spectral_radius : float
        Spectral radius of A + BK; must be < 1.
    state_margins, input_margins : ndarray
        For each constraint row, ``1 - max(row value on the ellipsoid) / bound``
        (relative margin, must be >= 0).
    max_level : float
        Largest level c such that {x' S x <= c} satisfies every constraint (inf if none).
    tol : float
        Tolerance used on ``lyapunov_residual``.
    passed : bool
        Whether every check holds.
    failures : list of str
        Human-readable reasons when ``passed`` is False.
    """

    lyapunov_residual: float
    lyapunov_max_eig: float
    min_eig_S: float
    spectral_radius: float
    state_margins: np.ndarray
    input_margins: np.ndarray
    max_level: float
    tol: float
    passed: bool
    failures: list[str] = field(default_factory=list)


def inverse_blocks(M: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Inverse of a block-diagonal symmetric matrix, block by block (exact zeros)."""
    out = np.zeros_like(M)
    s0 = np.concatenate([[0], np.cumsum(sizes)])
    for a, b in zip(s0[:-1], s0[1:]):
        blk = np.linalg.inv(M[a:b, a:b])
        out[a:b, a:b] = 0.5 * (blk + blk.T)
    return out


def _ratios(S: np.ndarray, K: np.ndarray, H: np.ndarray, G: np.ndarray, level: float):
    """Squared (row value max / bound) on the ellipsoid, for the normalized rows."""
    L = np.linalg.cholesky(S)
    hs = np.linalg.solve(L, H.T)  # columns: L^-1 h, so h' S^-1 h = |L^-1 h|^2
    gk = np.linalg.solve(L, (G @ K).T)
    return level * np.sum(hs**2, axis=0), level * np.sum(gk**2, axis=0)


def lyapunov_matrix(A, B, Q, R, S, K) -> np.ndarray:
    """(A+BK)'S(A+BK) - S + Q + K'RK, symmetrized."""
    Acl = A + B @ K
    M = Acl.T @ S @ Acl - S + Q + K.T @ R @ K
    return 0.5 * (M + M.T)


def certify(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    S: np.ndarray,
    K: np.ndarray,
    H: np.ndarray,
    G: np.ndarray,
    level: float = 1.0,
    tol: float = LYAPUNOV_TOL,
) -> Certificate:
    """Check a terminal design.

    Parameters
    ----------
    A, B, Q, R : ndarray
        System and weights (original coordinates).
    S : ndarray, shape (n, n)
        Terminal weight; the terminal set is {x : x' S x <= level}.
    K : ndarray, shape (m, n)
        Auxiliary gain, u = K x.
    H : ndarray, shape (p, n)
        State constraint rows normalized to bound 1 (H x <= 1 on the set).
    G : ndarray, shape (q, m)
        Input constraint rows normalized to bound 1 (G K x <= 1 on the set).
    level : float
        Level of the terminal set.
    tol : float
        Tolerance on the relative Lyapunov residual.

    Returns
    -------
    Certificate
    """
    n = S.shape[0]
    failures = []
    lam_S = np.linalg.eigvalsh(S)
    smax = max(float(lam_S[-1]), np.finfo(float).tiny)
    lam_M = float(np.linalg.eigvalsh(lyapunov_matrix(A, B, Q, R, S, K))[-1])
    rho = float(np.max(np.abs(np.linalg.eigvals(A + B @ K))))
    with np.errstate(over="ignore"):  # an overflowing ratio is a failed certificate, not a warning
        rel = lam_M / smax
    if not lam_S[0] > n * np.finfo(float).eps * smax:
        failures.append(f"S is not positive definite (min eigenvalue {lam_S[0]:.3g})")
        rs = ri = np.full(0, np.nan)
        hm = np.full(H.shape[0], np.nan)
        gm = np.full(G.shape[0], np.nan)
        max_level = np.nan
    else:
        rs, ri = _ratios(S, K, H, G, level)
        hm, gm = 1.0 - np.sqrt(rs), 1.0 - np.sqrt(ri)
        worst = max(float(np.max(rs, initial=0.0)), float(np.max(ri, initial=0.0)))
        max_level = level / worst if worst > 0 else np.inf
    if not rel <= tol:
        failures.append(f"Lyapunov residual {rel:.3g} (relative to |S|) exceeds {tol:.1e}")
    if not rho < 1.0:
        failures.append(f"spectral radius of A+BK is {rho:.12g} >= 1")
    for label, mg in (("state", hm), ("input", gm)):
        if mg.size and not np.all(mg >= 0):
            i = int(np.nanargmin(mg)) if np.any(np.isfinite(mg)) else 0
            failures.append(f"{label} constraint row {i} violated (margin {mg[i]:.3g})")
    return Certificate(
        lyapunov_residual=rel,
        lyapunov_max_eig=lam_M,
        min_eig_S=float(lam_S[0]),
        spectral_radius=rho,
        state_margins=hm,
        input_margins=gm,
        max_level=float(max_level),
        tol=tol,
        passed=not failures,
        failures=failures,
    )
