"""Block-diagonal changes of coordinates that keep the block structure.

With ``x = T z`` and ``u = W v`` (T, W block-diagonal for the partition, or full for
the ``full`` structure) the design problem keeps its form, block pattern and optimizer
(``E = T E_z T'``, ``K = W K_z T^-1``); only its conditioning changes. The certificate
is always computed back in the original coordinates.

The scales whiten a reference ellipsoid: each diagonal block of ``E_ref`` becomes the
identity (``T_k = chol(E_ref,kk)``) and so does each block of the input covariance
``K E_ref K'`` on it. The first reference is the Riccati solution ``P`` of (A, B, Q, R):
``P^-1`` is the unconstrained optimum of the full design (the smallest S satisfying the
Lyapunov inequality, hence the largest ellipsoid), so for the full structure with
inactive constraints the optimal ``E_z`` is exactly the identity. Later references are
previous solutions. Whitening matters: the Lyapunov residual of (S, K) = (E^-1, Y E^-1)
amplifies the solver's error in (E, Y) by about cond(E_z), so a merely diagonal
scaling (unit diagonal of E_z) left residuals of 1e-8..1e-7 relative on the benchmark.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla

__all__ = ["block_inv", "riccati_reference", "whitening"]


def _starts(sizes: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(sizes)])


def block_inv(M: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Inverse of a square block-diagonal matrix computed block by block (exact zeros)."""
    out = np.zeros_like(M)
    s0 = _starts(sizes)
    for a, b in zip(s0[:-1], s0[1:]):
        if b > a:
            out[a:b, a:b] = np.linalg.inv(M[a:b, a:b])
    return out


def _whiten_block(C: np.ndarray) -> np.ndarray:
    """Lower-triangular L with L L' = C (C symmetric PD), else a diagonal fallback."""
    C = 0.5 * (C + C.T)
    d = np.sqrt(np.clip(np.diag(C), 0, None))
    scale = d.max(initial=0.0)
    if scale <= 0 or not np.isfinite(scale):
        return np.eye(C.shape[0])
    try:
        L = np.linalg.cholesky(C + 1e-12 * scale**2 * np.eye(C.shape[0]))
        if np.all(np.isfinite(L)) and np.min(np.abs(np.diag(L))) > 1e-7 * scale:
            return L
    except np.linalg.LinAlgError:
        pass
    return np.diag(np.maximum(d, 1e-6 * scale))


def whitening(
    E: np.ndarray, K: np.ndarray, state_sizes: np.ndarray, input_sizes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Block-diagonal T, W whitening the blocks of E and of K E K'.

    Parameters
    ----------
    E : ndarray, shape (n, n)
        Reference ellipsoid shape (S^-1), original coordinates.
    K : ndarray, shape (m, n)
        Reference gain.
    state_sizes, input_sizes : ndarray of int
        Partition (a single block each for the full structure).

    Returns
    -------
    T : ndarray, shape (n, n)
    W : ndarray, shape (m, m)
    """
    n, m = E.shape[0], K.shape[0]
    T, W = np.zeros((n, n)), np.zeros((m, m))
    C = K @ E @ K.T
    for sizes, src, dst in ((state_sizes, E, T), (input_sizes, C, W)):
        s0 = _starts(sizes)
        for a, b in zip(s0[:-1], s0[1:]):
            if b > a:
                dst[a:b, a:b] = _whiten_block(src[a:b, a:b])
    return T, W


def riccati_reference(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(P, K, reg) of the discrete Riccati equation (u = K x), or None.

    ``reg`` is 0 for the exact equation, else the multiple of I added to Q to make the
    solver succeed (the result is then only a scaling reference).

    Parameters
    ----------
    A, B, Q, R : ndarray
        System and weights, shapes (n, n), (n, m), (n, n), (m, m).

    Returns
    -------
    (P, K, reg) or None
    """
    n = A.shape[0]
    qs = max(float(np.abs(Q).max(initial=0.0)), float(np.abs(R).max()))
    for reg in (0.0, 1e-8 * qs, 1e-5 * qs):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                P = sla.solve_discrete_are(A, B, Q + reg * np.eye(n), R)
            P = 0.5 * (P + P.T)
            K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if np.all(np.isfinite(P)) and np.linalg.eigvalsh(P)[0] > 0:
            return P, K, reg
    return None
