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
from .settings import RETRY_LADDER

__all__ = ["TerminalDesign", "design_terminal"]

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


_UNBOUNDED_MESSAGE = ("the ellipsoid volume is unbounded: Q is singular on directions that no constraint "
                      "limits; make Q definite or add state constraints")


def _check_bounded(prob) -> None:
    """Without constraints the volume is bounded iff the Riccati solution P > 0 (every feasible
    S satisfies S >= P, and S can approach P), i.e. iff no mode of A with |lambda| <= 1 is
    unobservable from Q (PBH test; such a mode costs nothing to leave alone). Raise the
    unbounded-volume error otherwise; a definite Q always bounds it."""
    if prob.H.shape[0] or prob.G.shape[0]:
        return
    lam, V = np.linalg.eigh(prob.Q)
    if lam[0] > 1e-12 * max(lam[-1], 1.0):
        return
    n = prob.A.shape[0]
    Qh = (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T
    scale = max(1.0, np.linalg.norm(prob.A, 2), np.linalg.norm(Qh, 2))
    for mode in np.linalg.eigvals(prob.A):
        if abs(mode) <= 1.0 + 1e-12:
            sv = np.linalg.svd(np.vstack([prob.A - mode * np.eye(n), Qh]), compute_uv=False)
            if sv[-1] < 1e-10 * scale:
                raise LmiInputError(f"{_UNBOUNDED_MESSAGE} (no state or input constraint is given, and the "
                                    f"mode {mode:.6g} of A is not seen by Q)")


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
        ``|x_i| <= state_bound_i`` (inf: none); combined with ``state_constraints``.
    input_bound : array_like, shape (m,), optional
        ``|(K x)_j| <= input_bound_j`` (inf: none). Subtract any margin (e.g. for the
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
        Malformed arguments, or an unbounded volume: Q singular on directions no
        constraint limits (e.g. Q = 0 without constraints).
    LmiInfeasibleError
        No (structured) design exists: not stabilizable, or (block structure) the
        phase-I SDP shows no block-diagonal S, K exist. A full design of a stabilizable
        system always exists, so it is never reported infeasible.
    LmiNumericalError
        No solve could be certified, even after repairs; the message says what failed
        (solver statuses, certificate failures, the data's scale).
    """
    prob = validate(A, B, Q, R, state_constraints, input_constraints, state_bound,
                    input_bound, structure, partition)
    if method not in ("auto", "sdp"):
        raise LmiInputError(f"method must be 'auto' or 'sdp', got {method!r}")
    _check_stabilizable(prob.A, prob.B)
    _check_bounded(prob)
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
    for backoff, settings in RETRY_LADDER:
        raw = solve_scaled(prob, T, W, backoff, {**settings, **(solver_options or {})})
        info = {"status": raw.status, "compile_time": raw.compile_time,
                "solve_time": raw.solve_time, "iterations": raw.iterations,
                "backoff": backoff, "settings": settings,
                "state_transform": T, "input_transform": W}
        attempts.append(info)
        statuses.append(raw.status)
        if raw.status in _UNBOUNDED:
            raise LmiInputError(_UNBOUNDED_MESSAGE)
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
    raise _failure(prob, structure, statuses, last_cert)


def _failure(prob, structure: str, statuses: list[str], last_cert) -> Exception:
    """Why no solve was certified: infeasibility (only a block design can be infeasible), or
    what failed numerically."""
    why = "; ".join(last_cert.failures) if last_cert is not None else "no solve returned a solution"
    scale = (f"spectral radius of A {float(np.max(np.abs(np.linalg.eigvals(prob.A)))):.3g}, "
             f"norms |A| {np.linalg.norm(prob.A, 2):.3g}, |B| {np.linalg.norm(prob.B, 2):.3g}, "
             f"|Q| {np.linalg.norm(prob.Q, 2):.3g}, |R| {np.linalg.norm(prob.R, 2):.3g}")
    if len(prob.state_sizes) == 1:
        # (A, B) is stabilizable (checked) and every bound is positive, so a design exists:
        # K stabilizing, S its Lyapunov matrix scaled up until the ellipsoid meets the bounds
        return LmiNumericalError(
            f"the {structure} design exists ((A, B) is stabilizable and every bound is positive) but the "
            f"SDP solver did not deliver a certifiable answer (statuses {statuses}; {why}); the data are "
            f"badly scaled for it ({scale}): rescale states and inputs (x = T z, u = W v) and design again")
    margin = structured_stability_margin(prob)
    solved = [s for s in statuses if s in _CONVERGED or s in _INFEASIBLE]
    if margin <= -1e-7 or (margin <= 1e-7 and solved) or (np.isnan(margin) and solved
                                                              and all(s in _INFEASIBLE for s in solved)):
        return LmiInfeasibleError(
            f"the {structure} design is infeasible: no block-diagonal S, K make A + BK Schur with "
            f"(A+BK)'S(A+BK) < S (phase-I stability margin {margin:.3g} <= 0; solver statuses {statuses})")
    return LmiNumericalError(
        f"could not certify the {structure} design after {len(statuses)} solves (statuses {statuses}; "
        f"phase-I stability margin {margin:.3g}): {why} ({scale})")
