"""Repairs of a design whose certificate (narrowly) fails, each re-verified.

Two enlargements of S, both keeping its block structure and shrinking the ellipsoid
(so constraint margins only grow):

* scaling ``S -> (1 + d) S``: with N = Q + K'RK, M(S') = (1+d) M(S) - d N, so it fixes a
  residual that is small *relative to N* (d/(1+d) >= lambda_max(M, N));
* Lyapunov shift ``S -> S + c X`` with X (of the structure of S) satisfying
  X - Acl' X Acl >= I: M(S') = M(S) - c (X - Acl'XAcl) <= 0 for c >= lambda_max(M).
  It fixes residuals where N is tiny (badly scaled Q). X is the Lyapunov solution for
  the full structure, a small SDP (one n x n LMI) for the block structure.

A repair is accepted only if it moves log det S by at most ``n * MAX_REPAIR``.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from ._validate import Problem
from .certificate import Certificate, certify, inverse_blocks, lyapunov_matrix
from .settings import MAX_REPAIR
from .structure import block_masks, symmetric_map

__all__ = ["MAX_REPAIR", "certify_repaired"]


def _scaling_step(prob: Problem, S: np.ndarray, K: np.ndarray, cert: Certificate) -> float:
    """Smallest d such that (1+d) S passes (inf if scaling cannot fix it)."""
    need = 0.0
    if cert.lyapunov_max_eig > 0:
        N = prob.Q + K.T @ prob.R @ K
        N = 0.5 * (N + N.T)
        if np.linalg.eigvalsh(N)[0] <= 1e-12 * np.abs(N).max():
            return np.inf
        M = lyapunov_matrix(prob.A, prob.B, prob.Q, prob.R, S, K)
        mu = float(sla.eigh(M, N, eigvals_only=True)[-1])
        target = 2.0 * mu + 1e-14
        if target >= 1.0:
            return np.inf
        need = target / (1.0 - target)
    worst = np.concatenate([1.0 - cert.state_margins, 1.0 - cert.input_margins])
    if worst.size:
        w = float(np.max(worst)) ** 2
        if not np.isfinite(w):
            return np.inf
        if w > 1.0:
            need = max(need, (w - 1.0) * (1.0 + 1e-9) + 1e-15)
    return need


def _decrease_matrix(prob: Problem, Acl: np.ndarray) -> np.ndarray | None:
    """X of the structure of S with X - Acl' X Acl >= I (None if not found)."""
    n = Acl.shape[0]
    if prob.state_sizes.size == 1:
        try:
            with warnings.catch_warnings():  # ill-conditioning shows in the re-certification
                warnings.simplefilter("ignore", sla.LinAlgWarning)
                X = sla.solve_discrete_lyapunov(Acl.T, np.eye(n))
        except (np.linalg.LinAlgError, ValueError):
            return None
        return 0.5 * (X + X.T)
    PE = symmetric_map(block_masks(prob.state_sizes, prob.input_sizes)[0])
    x = cp.Variable(PE.shape[1])
    X = cp.reshape(PE @ x, (n, n), order="F")
    problem = cp.Problem(cp.Minimize(cp.trace(X)), [X - Acl.T @ X @ Acl - np.eye(n) >> 0])
    try:
        with warnings.catch_warnings():  # the answer is re-certified; cvxpy's warning is noise
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=cp.CLARABEL, chordal_decomposition_enable=False)
    except cp.error.SolverError:
        return None
    if x.value is None:
        return None
    Xv = (PE @ x.value).reshape((n, n), order="F")
    return 0.5 * (Xv + Xv.T)


def _shift(prob: Problem, S: np.ndarray, K: np.ndarray, cert: Certificate):
    Acl = prob.A + prob.B @ K
    if not cert.spectral_radius < 1.0 or cert.lyapunov_max_eig <= 0:
        return None
    X = _decrease_matrix(prob, Acl)
    if X is None:
        return None
    D = X - Acl.T @ X @ Acl
    d = float(np.linalg.eigvalsh(0.5 * (D + D.T))[0])
    if not d > 0:
        return None
    return S + (2.0 * cert.lyapunov_max_eig / d + 1e-300) * X


def certify_repaired(prob: Problem, E: np.ndarray, K: np.ndarray, tol: float):
    """Certify (E^-1, K); if it fails or has a positive residual, try the repairs.

    Returns
    -------
    S : ndarray
    cert : Certificate
        Passed unless no repair worked (then the certificate of the unrepaired S).
    repair : dict
        ``{"kind": "none" | "scaling" | "lyapunov_shift", "logdet_change": float}``.
    """
    S = inverse_blocks(0.5 * (E + E.T), prob.state_sizes)

    def check(Sx):
        return certify(prob.A, prob.B, prob.Q, prob.R, Sx, K, prob.H, prob.G, 1.0, tol)

    cert = check(S)
    none = {"kind": "none", "logdet_change": 0.0}
    if not (np.isfinite(cert.min_eig_S) and cert.min_eig_S > 0):
        return S, cert, none
    if cert.passed and cert.lyapunov_max_eig <= 0:
        return S, cert, none
    n = S.shape[0]
    base = np.linalg.slogdet(S)[1]
    step = _scaling_step(prob, S, K, cert)
    if step <= MAX_REPAIR:
        cert2 = check(S * (1.0 + step))
        if cert2.passed:
            return S * (1.0 + step), cert2, {"kind": "scaling",
                                             "logdet_change": n * np.log1p(step)}
    S2 = _shift(prob, S, K, cert)
    if S2 is not None:
        cert2 = check(S2)
        step = _scaling_step(prob, S2, K, cert2)
        if np.isfinite(step):
            S2 = S2 * (1.0 + step)
            cert2 = check(S2)
        change = float(np.linalg.slogdet(S2)[1] - base)
        if cert2.passed and change <= n * MAX_REPAIR:
            return S2, cert2, {"kind": "lyapunov_shift", "logdet_change": change}
    return S, cert, none
