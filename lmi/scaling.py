"""Diagonal changes of coordinates that keep the block structure.

With ``x = diag(t) z`` and ``u = diag(w) v`` the design problem keeps its form, block
pattern and optimizer (``E = T E_z T``, ``K = W K_z T^-1``); only its conditioning
changes. The scales are rounded to powers of two so that the change of coordinates is
exact in floating point.

The default scales come from the discrete algebraic Riccati equation: its solution
``P`` is the unconstrained optimum of the full design (the smallest S satisfying the
Lyapunov inequality, hence the largest ellipsoid ``E = P^-1``), so ``t_i =
sqrt((P^-1)_ii)`` makes the optimal ``E_z`` have a diagonal close to 1 and ``w_j =
sqrt((K P^-1 K')_jj)`` does the same for the inputs on the ellipsoid.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla

__all__ = ["pow2", "riccati_scaling", "solution_scaling"]


def pow2(s: np.ndarray) -> np.ndarray:
    """Round positive scales to the nearest power of two (non-finite or <= 0 -> 1)."""
    s = np.asarray(s, dtype=float)
    good = np.isfinite(s) & (s > 0)
    out = np.ones_like(s)
    out[good] = np.exp2(np.round(np.log2(s[good])))
    return out


def _clip(s: np.ndarray) -> np.ndarray:
    """Replace tiny or undefined scales by the geometric mean of the others."""
    good = np.isfinite(s) & (s > 0)
    if not np.any(good):
        return np.ones_like(s)
    ref = np.exp(np.mean(np.log(s[good])))
    s = np.where(good, s, ref)
    return np.maximum(s, 1e-8 * s.max())


def riccati_scaling(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """State and input scales from the Riccati solution (ones if it is not available).

    Parameters
    ----------
    A, B, Q, R : ndarray
        System and weights, shapes (n, n), (n, m), (n, n), (m, m).

    Returns
    -------
    t : ndarray, shape (n,)
        Power-of-two state scales.
    w : ndarray, shape (m,)
        Power-of-two input scales.
    P : ndarray or None
        The Riccati solution, or None if it could not be computed.
    """
    n, m = B.shape
    qs = max(float(np.abs(Q).max(initial=0.0)), float(np.abs(R).max()))
    for reg in (0.0, 1e-8 * qs, 1e-5 * qs):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                P = sla.solve_discrete_are(A, B, Q + reg * np.eye(n), R)
            P = 0.5 * (P + P.T)
            E = np.linalg.inv(P)
            K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if np.all(np.isfinite(E)) and np.linalg.eigvalsh(P)[0] > 0:
            t = _clip(np.sqrt(np.clip(np.diag(E), 0, None)))
            w = _clip(np.sqrt(np.clip(np.einsum("ij,jk,ik->i", K, E, K), 0, None)))
            return pow2(t), pow2(w), P
    return np.ones(n), np.ones(m), None


def solution_scaling(E: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Power-of-two scales making the diagonals of E and K E K' close to one.

    Parameters
    ----------
    E : ndarray, shape (n, n)
        Ellipsoid shape matrix (S^-1) of a previous solve, original coordinates.
    K : ndarray, shape (m, n)
        Gain of that solve.

    Returns
    -------
    t, w : ndarray
        State and input scales.
    """
    t = _clip(np.sqrt(np.clip(np.diag(E), 0, None)))
    w = _clip(np.sqrt(np.clip(np.einsum("ij,jk,ik->i", K, E, K), 0, None)))
    return pow2(t), pow2(w)
