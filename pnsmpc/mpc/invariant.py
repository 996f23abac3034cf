"""Tube ingredients of one subsystem whose neighbours' coupling is a bounded disturbance.

Subsystem (deviation coordinates ``z = x - x^O``, ``v = u - u^O``)::

    z(t+1) = A z(t) + b v(t) + w(t),   w(t) in W = { sum_j a_j s_j : |s_j| <= s_max_j }

(``a_j``: coupling column of neighbour j, ``s_max_j``: the bound its own constraints keep on
the coupled state, here ``theta_max_j``). Constraints: ``|c_x' z| <= x_max`` (``c_x`` picks
``dtheta``) and ``|v| <= v_max``. With a local gain ``K`` (``F = A + b K``):

* :func:`tightening`: the exact tightening of the constraints along the horizon, the support
  of ``W + F W + ... + F^(k-1) W``: ``sigma_c(k) = sum_{l<k} ||c' F^l G||_1`` (``G``: columns
  ``a_j s_max_j``), and a rigorous bound of ``sigma_c(inf)``;
* :func:`local_check`: the local (plug-in) test for a given ``K`` (``F`` Schur,
  ``sigma_x(inf) <= rho x_max``, ``sigma_v(inf) <= rho v_max``, a finitely determined robust
  terminal set ``X_f = {z : |c' F^m z| <= bound_c - sigma_c(N + m), m = 0..m*}``) and the
  ingredients when it passes (:class:`LocalDesign`, terminal cost from the Lyapunov equation);
* :func:`design_local`: the gain search (LQR gains with the ``dtheta`` weight scaled).

Why these ingredients keep the local MPC feasible for every disturbance in W and what the
local test certifies (small gain): ``docs/theory/tube_mpc.md``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linprog

from pnsmpc.errors import DesignError
from pnsmpc.settings import TERMINAL_ROW_REDUNDANCY_RTOL

__all__ = ["LocalDesign", "design_local", "local_check", "tightening"]

TERMS = 200
"""Terms of sigma(inf) computed exactly; the rest is bounded (:func:`tightening`)."""
MAX_TERMINAL_ROWS = 120
"""Largest m* tried for the terminal set before the design is refused."""


@dataclass(frozen=True)
class LocalDesign:
    """Local tube ingredients (module docstring).

    Attributes
    ----------
    K : ndarray, shape (1, n)
        Local gain, ``v = K z + c``.
    P : ndarray, shape (n, n)
        Terminal cost: ``F'PF - P + Q + K'RK = 0``.
    sigma_x, sigma_v : ndarray, shape (N + m* + 1,)
        Tightening of the state and input bounds at prediction steps 0..N+m*.
    Hf : ndarray, shape (p, n)
        Terminal set ``|Hf z| <= hf`` (rows ``c' F^m``).
    hf : ndarray, shape (p,)
    gain_x, gain_v : float
        ``sigma_x(inf) / x_max`` and ``sigma_v(inf) / v_max`` (the local test needs both <= rho).
    weight_scale : float
        The ``dtheta`` weight factor of the LQR that gave K.
    spectral_radius : float
        Of ``F = A + b K``.
    design_time : float
        Wall time of the design [s].
    """

    K: np.ndarray
    P: np.ndarray
    sigma_x: np.ndarray
    sigma_v: np.ndarray
    Hf: np.ndarray
    hf: np.ndarray
    gain_x: float
    gain_v: float
    weight_scale: float
    spectral_radius: float
    design_time: float = 0.0
    notes: tuple[str, ...] = field(default_factory=tuple)


def _powers_norm_bound(F: np.ndarray, terms: int) -> tuple[float, float]:
    """(||F^terms||, bound of sum_{l>=terms} ||F^l||) in the 2-norm, rigorous for Schur F."""
    L, Fl, partial = 1, F.copy(), 1.0
    while np.linalg.norm(Fl, 2) > 0.5 and L < 10 * terms:  # find L with ||F^L|| <= 1/2
        partial += np.linalg.norm(Fl, 2)
        Fl, L = Fl @ F, L + 1
    if np.linalg.norm(Fl, 2) > 0.5:
        return np.inf, np.inf
    head = partial / (1.0 - np.linalg.norm(Fl, 2))  # >= sum_{l>=0} ||F^l||
    Ft = np.linalg.matrix_power(F, terms)
    return float(np.linalg.norm(Ft, 2)), float(np.linalg.norm(Ft, 2) * head)


def tightening(F: np.ndarray, C: np.ndarray, G: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``sigma_c(k) = sum_{l<k} ||c' F^l G||_1`` for k = 0..steps, and rigorous bounds of ``sigma_c(inf)``.

    Parameters
    ----------
    F : ndarray, shape (n, n)
        Schur matrix.
    C : ndarray, shape (p, n)
        Constraint directions (rows).
    G : ndarray, shape (n, q)
        Generators of the disturbance zonotope (columns ``a_j s_max_j``).
    steps : int

    Returns
    -------
    sigma : ndarray, shape (p, steps + 1)
    sigma_inf : ndarray, shape (p,)
    """
    n_terms = max(steps, TERMS)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    terms = np.zeros((C.shape[0], n_terms))
    rows = C.copy()
    for k in range(n_terms):
        terms[:, k] = np.abs(rows @ G).sum(axis=1)
        rows = rows @ F
    sigma = np.hstack((np.zeros((C.shape[0], 1)), np.cumsum(terms, axis=1)))
    _, tail = _powers_norm_bound(F, n_terms)
    inf_bound = sigma[:, -1] + np.linalg.norm(C, axis=1) * np.linalg.norm(G, axis=0).sum() * tail
    return sigma[:, : steps + 1], inf_bound


def _lqr(A: np.ndarray, b: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
    B = b.reshape(-1, 1)
    X = sla.solve_discrete_are(A, B, Q, np.array([[R]]))
    return -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)


def _terminal_set(F: np.ndarray, rows: Sequence[np.ndarray], bounds: Sequence[float],
                  sigmas: Sequence[np.ndarray], N: int) -> tuple[np.ndarray, np.ndarray]:
    """``X_f`` rows ``c' F^m``, ``bound_c - sigma_c(N+m)`` for m = 0..m*, with the redundancy LPs."""
    H, h = [], []
    for m in range(MAX_TERMINAL_ROWS + 1):
        new = [(c @ np.linalg.matrix_power(F, m), bound - s[N + m]) for c, bound, s in zip(rows, bounds, sigmas)]
        if any(rhs <= 0 for _, rhs in new):
            raise DesignError(None, f"terminal set: the bound tightened at step {N + m} is not positive")
        if H and all(_max_over(np.array(H), np.array(h), r) <= rhs * (1 + TERMINAL_ROW_REDUNDANCY_RTOL)
                     for r, rhs in new):
            return np.array(H), np.array(h)
        for r, rhs in new:
            H.append(r)
            h.append(rhs)
    raise DesignError(None, f"terminal set: not finitely determined within {MAX_TERMINAL_ROWS} steps")


def _max_over(H: np.ndarray, h: np.ndarray, r: np.ndarray) -> float:
    """``max |r' z|`` over ``{|H z| <= h}`` (a symmetric polytope; inf when unbounded)."""
    A = np.vstack((H, -H))
    b = np.concatenate((h, h))
    res = linprog(-r, A_ub=A, b_ub=b, bounds=[(None, None)] * H.shape[1], method="highs")
    if res.status == 3:
        return np.inf
    if res.status != 0:
        raise DesignError(None, f"terminal set: redundancy LP failed ({res.message})")
    return float(-res.fun)


def local_check(A: np.ndarray, b: np.ndarray, G: np.ndarray, K: np.ndarray, *, Q: np.ndarray, R: float,
                x_index: int, x_max: float, v_max: float, N: int, rho: float = 0.95,
                weight_scale: float = 1.0) -> LocalDesign:
    """The local test for a given gain ``K``; the ingredients when it passes.

    Raises
    ------
    DesignError
        Naming the condition that fails (F not Schur, a gain above ``rho``, the terminal set).
    """
    start = time.perf_counter()
    K = np.asarray(K, dtype=float).reshape(1, -1)
    F = A + b.reshape(-1, 1) @ K
    radius = float(np.abs(np.linalg.eigvals(F)).max())
    if radius >= 1.0:
        raise DesignError(None, f"A + bK is not Schur (spectral radius {radius:.4g})")
    cx = np.zeros(A.shape[0])
    cx[x_index] = 1.0
    steps = N + MAX_TERMINAL_ROWS + 1
    (sx, sv), (sx_inf, sv_inf) = tightening(F, np.vstack((cx, K.ravel())), G, steps)
    gain_x, gain_v = sx_inf / x_max, sv_inf / v_max if v_max > 0 else np.inf
    if gain_x > rho:
        raise DesignError(None, f"state tightening sigma_x(inf) = {gain_x:.3f} x_max > {rho} x_max")
    if gain_v > rho:
        raise DesignError(None, f"input tightening sigma_v(inf) = {gain_v:.3f} v_max > {rho} v_max "
                               f"(v_max = {v_max:.4g})")
    Hf, hf = _terminal_set(F, (cx, K.ravel()), (x_max, v_max), (sx, sv), N)
    m = Hf.shape[0] // 2
    P = sla.solve_discrete_lyapunov(F.T, Q + R * K.T @ K)
    P = 0.5 * (P + P.T)
    return LocalDesign(K=K, P=P, sigma_x=sx[: N + m + 1], sigma_v=sv[: N + m + 1], Hf=Hf, hf=hf,
                       gain_x=float(gain_x), gain_v=float(gain_v), weight_scale=float(weight_scale),
                       spectral_radius=radius, design_time=time.perf_counter() - start)


def design_local(A: np.ndarray, b: np.ndarray, G: np.ndarray, *, Q: np.ndarray, R: float, x_index: int,
                 x_max: float, v_max: float, N: int, rho: float = 0.95,
                 scales: Sequence[float] = (1.0, 3.0, 10.0, 30.0, 100.0)) -> LocalDesign:
    """Local gain and tube ingredients from the subsystem's own data and its neighbours' bounds.

    The gain is the LQR of ``(A, b)`` with the ``x_index`` weight of ``Q`` scaled by each of
    ``scales``; of the gains that pass :func:`local_check`, the one with the smallest
    ``max(gain_x, gain_v)`` is kept.

    Raises
    ------
    DesignError
        When no scale passes (the reason of each failure is listed): the subsystem cannot be
        certified with these neighbours' bounds.
    """
    start = time.perf_counter()
    best, reasons = None, []
    for scale in scales:
        Qs = np.array(Q, dtype=float)
        Qs[x_index, x_index] *= scale
        try:
            K = _lqr(A, b, Qs, R)
            d = local_check(A, b, G, K, Q=Q, R=R, x_index=x_index, x_max=x_max, v_max=v_max, N=N, rho=rho,
                            weight_scale=scale)
        except (DesignError, np.linalg.LinAlgError, ValueError) as exc:
            reasons.append(f"scale {scale:g}: {exc}")
            continue
        if best is None or max(d.gain_x, d.gain_v) < max(best.gain_x, best.gain_v):
            best = d
    if best is None:
        raise DesignError(None, "; ".join(reasons))
    return LocalDesign(**{**best.__dict__, "design_time": time.perf_counter() - start})
