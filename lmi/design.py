"""Terminal-ingredient design: ``design_terminal`` and its result ``TerminalDesign``."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ._sdp import solve_scaled, structured_stability_margin
from ._validate import validate
from .certificate import LYAPUNOV_TOL, Certificate, inverse_blocks
from .errors import LmiInfeasibleError, LmiInputError, LmiNumericalError
from .repair import certify_repaired
from .scaling import riccati_reference, whitening

__all__ = ["TerminalDesign", "design_terminal"]

#: (back-off, Clarabel settings) of the successive solves; after a solve that returned
#: an uncertifiable answer the coordinates are also re-whitened from that answer
_LADDER = (
    (0.0, {}),
    (0.0, {"equilibrate_enable": False}),
    (1e-8, {"static_regularization_constant": 1e-7}),
    (1e-6, {"direct_solve_method": "qdldl", "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9}),
)
_CONVERGED = ("optimal", "optimal_inaccurate")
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
        ``logdet_S``, ``repair`` (kind and log det change of the repair), ``method``
        ("riccati" or "sdp"), ``attempts`` (per-solve status, times, transforms,
        backoff, certificate failures).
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


def _result(S, K, status, attempts, cert, repair, method) -> TerminalDesign:
    return TerminalDesign(
        S=S, K=K, level=1.0, status=status,
        compile_time=sum(a["compile_time"] for a in attempts),
        solve_time=sum(a["solve_time"] for a in attempts),
        certificate=cert,
        extras={"logdet_S": float(np.linalg.slogdet(S)[1]), "repair": repair,
                "attempts": attempts, "method": method},
    )


def design_terminal(
    A: ArrayLike,
    B: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    *,
    state_constraints: tuple[ArrayLike, ArrayLike] | None = None,
    input_constraints: tuple[ArrayLike, ArrayLike] | None = None,
    state_bound: ArrayLike | None = None,
    input_bound: ArrayLike | None = None,
    structure: str = "full",
    partition: tuple[ArrayLike, ArrayLike] | None = None,
    solver_options: dict | None = None,
    tol: float = LYAPUNOV_TOL,
    method: str = "auto",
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
    method : {"auto", "sdp"}
        ``"auto"``: for the full structure first try the Riccati solution (P, K_lqr);
        every feasible S satisfies S >= P, so if (P, K_lqr) passes the certificate
        with the constraints it is *the* optimum (unique maximizer of log det S^-1)
        and no SDP is needed. Otherwise, and always with ``"sdp"``, solve the SDP.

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
    if method not in ("auto", "sdp"):
        raise LmiInputError(f"method must be 'auto' or 'sdp', got {method!r}")
    _check_stabilizable(prob.A, prob.B)
    attempts: list[dict] = []
    tic = time.perf_counter()
    ref = riccati_reference(prob.A, prob.B, prob.Q, prob.R)
    if method == "auto" and prob.structure == "full" and ref is not None and ref[2] == 0:
        S, cert, repair = certify_repaired(prob, np.linalg.inv(ref[0]), ref[1], tol)
        info = {"status": "riccati", "compile_time": 0.0,
                "solve_time": time.perf_counter() - tic, "iterations": None,
                "backoff": 0.0, "certificate_passed": cert.passed,
                "failures": list(cert.failures)}
        if cert.passed:
            return _result(S, ref[1], "optimal", [info], cert, repair, "riccati")
        attempts.append(info)
    if ref is None:
        T, W = np.eye(prob.A.shape[0]), np.eye(prob.B.shape[1])
    else:
        T, W = whitening(np.linalg.inv(ref[0]), ref[1], prob.state_sizes, prob.input_sizes)
    last_cert, statuses = None, []
    for backoff, settings in _LADDER:
        raw = solve_scaled(prob, T, W, backoff, {**settings, **(solver_options or {})})
        info = {"status": raw.status, "compile_time": raw.compile_time,
                "solve_time": raw.solve_time, "iterations": raw.iterations,
                "backoff": backoff, "settings": settings,
                "state_transform": T, "input_transform": W}
        attempts.append(info)
        statuses.append(raw.status)
        if raw.status in _UNBOUNDED:
            raise LmiInputError(
                "the ellipsoid volume is unbounded: Q is singular on directions that no "
                "constraint limits; make Q definite or add state constraints"
            )
        if raw.E is None or raw.status not in _CONVERGED:
            continue  # a non-converged iterate may be feasible but is not the optimum
        try:
            S, cert, repair = certify_repaired(prob, raw.E, raw.K, tol)
        except np.linalg.LinAlgError as exc:
            info["error"] = f"certificate failed: {exc}"
            continue
        K = raw.K
        info["certificate_passed"] = cert.passed
        info["failures"] = list(cert.failures)
        last_cert = cert
        if cert.passed:
            return _result(S, K, raw.status, attempts, cert, repair, "sdp")
        if cert.min_eig_S > 0:
            T, W = whitening(inverse_blocks(S, prob.state_sizes), K, prob.state_sizes,
                             prob.input_sizes)
    margin = structured_stability_margin(prob)
    if margin <= 1e-7 or (np.isnan(margin) and all(s in _INFEASIBLE for s in statuses)):
        raise LmiInfeasibleError(
            f"the {structure} design is infeasible: no "
            f"{'block-diagonal ' if structure == 'block' else ''}S, K make A + BK Schur "
            f"with (A+BK)'S(A+BK) < S (phase-I stability margin {margin:.3g} <= 0; "
            f"solver statuses {statuses})"
        )
    why = "; ".join(last_cert.failures) if last_cert is not None else "no solution returned"
    raise LmiNumericalError(
        f"could not certify the {structure} design after {len(attempts)} solves "
        f"(statuses {statuses}): {why}"
    )
