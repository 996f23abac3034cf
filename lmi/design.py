"""Terminal-ingredient design: ``design_terminal`` and its result ``TerminalDesign``."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ._sdp import solve_scaled
from ._validate import Problem, validate
from .certificate import LYAPUNOV_TOL, Certificate, certify, inverse_blocks
from .errors import LmiInfeasibleError, LmiInputError, LmiNumericalError
from .scaling import riccati_scaling, solution_scaling

__all__ = ["TerminalDesign", "design_terminal"]

#: largest relative enlargement of S accepted as a repair (log det S moves by n * this)
MAX_REPAIR = 1e-6
_BACKOFFS = (0.0, 0.0, 1e-8, 1e-6)
_INFEASIBLE = ("infeasible", "infeasible_inaccurate")
_UNBOUNDED = ("unbounded", "unbounded_inaccurate")


@dataclass
class TerminalDesign:
    """A certified terminal design.

    Attributes
    ----------
    S : ndarray, shape (n, n)
        Terminal weight; terminal set {x : x' S x <= level}.
    K : ndarray, shape (m, n)
        Auxiliary control law u = K x.
    level : float
        Level of the designed ellipsoid (1.0: the optimization normalizes it);
        ``certificate.max_level`` is the largest level still inside the constraints.
    status : str
        cvxpy/Clarabel status of the accepted solve (the design is certified anyway).
    compile_time, solve_time : float
        Seconds spent building/compiling the cvxpy problems and inside Clarabel,
        summed over all solves (see ``extras['attempts']``).
    certificate : Certificate
        The passed a-posteriori check.
    extras : dict
        ``logdet_S``, ``repair`` (relative enlargement of S applied), ``attempts``
        (per-solve status, times, scaling, backoff), ``state_scale``, ``input_scale``.
    """

    S: np.ndarray
    K: np.ndarray
    level: float
    status: str
    compile_time: float
    solve_time: float
    certificate: Certificate
    extras: dict = field(default_factory=dict)


def _check_stabilizable(A: np.ndarray, B: np.ndarray) -> None:
    n = A.shape[0]
    scale = max(1.0, np.linalg.norm(A, 2), np.linalg.norm(B, 2))
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1.0 - 1e-12:
            sv = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
            if sv[-1] < 1e-10 * scale:
                raise LmiInfeasibleError(
                    f"(A, B) is not stabilizable: the mode {lam:.6g} (|.| = {abs(lam):.6g}) "
                    "is not controllable, so no K makes A + BK Schur"
                )


def _repair_step(prob: Problem, S: np.ndarray, K: np.ndarray, cert: Certificate) -> float:
    """Smallest relative enlargement delta of S (S -> (1+delta) S) fixing cert, or inf.

    (1+d)S gives M' = (1+d) M - d N with N = Q + K'RK, so M' <= 0 iff d/(1+d) >= mu,
    mu = lambda_max(M, N); enlarging S also shrinks the ellipsoid (margins grow).
    """
    need = 0.0
    if cert.lyapunov_max_eig > 0:
        N = prob.Q + K.T @ prob.R @ K
        N = 0.5 * (N + N.T)
        if np.linalg.eigvalsh(N)[0] <= 1e-12 * np.abs(N).max():
            return np.inf
        Acl = prob.A + prob.B @ K
        M = Acl.T @ S @ Acl - S + N
        mu = float(sla.eigh(0.5 * (M + M.T), N, eigvals_only=True)[-1])
        target = 2.0 * mu + 1e-14
        if target >= 1.0:
            return np.inf
        need = target / (1.0 - target)
    worst = np.concatenate([1.0 - cert.state_margins, 1.0 - cert.input_margins])
    if worst.size:
        w = float(np.max(worst)) ** 2
        if not np.isfinite(w):
            return np.inf
        need = max(need, (w - 1.0) * (1.0 + 1e-9) + 1e-15 if w > 1.0 else 0.0)
    return need


def design_terminal(
    A,
    B,
    Q,
    R,
    *,
    state_constraints=None,
    input_constraints=None,
    state_bound=None,
    input_bound=None,
    structure: str = "full",
    partition=None,
    solver_options: dict | None = None,
    tol: float = LYAPUNOV_TOL,
) -> TerminalDesign:
    """Design S = S' > 0 and K with (A+BK)'S(A+BK) - S <= -Q - K'RK, max volume.

    Maximizes the volume of {x : x'Sx <= 1} subject to the state constraints holding on
    it and the input constraints holding for u = Kx on it. Solved in the convex form
    E = S^-1, Y = K E (cvxpy + Clarabel) in rescaled coordinates, then certified.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    Q : array_like, shape (n, n)
        Symmetric positive semidefinite state weight.
    R : array_like, shape (m, m)
        Symmetric positive definite input weight.
    state_constraints : (H, h), optional
        H x <= h on the ellipsoid, H of shape (p, n); infinite h_i drop the row.
        Since the ellipsoid is centred at 0 this also means -h <= H x.
    input_constraints : (G, g), optional
        G K x <= g on the ellipsoid, G of shape (q, m).
    state_bound : array_like, shape (n,), optional
        |x_i| <= state_bound_i (inf: none); combined with ``state_constraints``.
    input_bound : array_like, shape (m,), optional
        |(K x)_j| <= input_bound_j (inf: none). Subtract any margin (e.g. for the
        equilibrium input the ellipsoid is centred at) before passing it.
    structure : {"full", "block"}
        ``"block"``: S and K block-diagonal for ``partition``.
    partition : (state_sizes, input_sizes), optional
        Integer block sizes per subsystem (required for ``"block"``).
    solver_options : dict, optional
        Clarabel settings overriding ``lmi._sdp.DEFAULT_CLARABEL``.
    tol : float
        Tolerance on the certified relative Lyapunov residual.

    Returns
    -------
    TerminalDesign
        With a passed certificate.

    Raises
    ------
    LmiInputError
        Malformed arguments.
    LmiInfeasibleError
        No (structured) design exists: not stabilizable, impossible constraints, or the
        solver proves the structured problem infeasible.
    LmiNumericalError
        No solve could be certified, even after repairs.
    """
    prob = validate(A, B, Q, R, state_constraints, input_constraints, state_bound,
                    input_bound, structure, partition)
    _check_stabilizable(prob.A, prob.B)
    t, w, _ = riccati_scaling(prob.A, prob.B, prob.Q, prob.R)
    attempts: list[dict] = []
    last_cert, statuses = None, []
    for backoff in _BACKOFFS:
        raw = solve_scaled(prob, t, w, backoff, solver_options)
        info = {"status": raw.status, "compile_time": raw.compile_time,
                "solve_time": raw.solve_time, "iterations": raw.iterations,
                "backoff": backoff, "state_scale": t, "input_scale": w}
        attempts.append(info)
        statuses.append(raw.status)
        if raw.status in _UNBOUNDED:
            raise LmiInputError(
                "the ellipsoid volume is unbounded: Q is singular on directions that no "
                "constraint limits; make Q definite or add state constraints"
            )
        if raw.E is None:
            continue
        try:
            S = inverse_blocks(0.5 * (raw.E + raw.E.T), prob.state_sizes)
            K = raw.K
            cert = certify(prob.A, prob.B, prob.Q, prob.R, S, K, prob.H, prob.G, 1.0, tol)
        except np.linalg.LinAlgError as exc:
            info["error"] = f"certificate failed: {exc}"
            continue
        repair = 0.0
        if np.isfinite(cert.min_eig_S) and cert.min_eig_S > 0 and (
            not cert.passed or cert.lyapunov_max_eig > 0
        ):
            step = _repair_step(prob, S, K, cert)
            if step <= MAX_REPAIR:
                S2 = S * (1.0 + step)
                cert2 = certify(prob.A, prob.B, prob.Q, prob.R, S2, K, prob.H, prob.G,
                                1.0, tol)
                if cert2.passed:
                    S, cert, repair = S2, cert2, step
        info["certificate_passed"] = cert.passed
        info["failures"] = list(cert.failures)
        last_cert = cert
        if cert.passed:
            return TerminalDesign(
                S=S, K=K, level=1.0, status=raw.status,
                compile_time=sum(a["compile_time"] for a in attempts),
                solve_time=sum(a["solve_time"] for a in attempts),
                certificate=cert,
                extras={"logdet_S": float(np.linalg.slogdet(S)[1]), "repair": repair,
                        "attempts": attempts, "state_scale": t, "input_scale": w},
            )
        if cert.min_eig_S > 0:
            t, w = solution_scaling(np.linalg.inv(S), K)
    if all(s in _INFEASIBLE for s in statuses):
        raise LmiInfeasibleError(
            f"the solver reports the {structure} design infeasible in every attempt "
            f"({statuses}): no {'block-diagonal ' if structure == 'block' else ''}"
            "S, K satisfy the Lyapunov inequality within the constraints"
        )
    why = "; ".join(last_cert.failures) if last_cert is not None else "no solution returned"
    raise LmiNumericalError(
        f"could not certify the {structure} design after {len(attempts)} solves "
        f"(statuses {statuses}): {why}"
    )
