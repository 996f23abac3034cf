"""Tolerances and solver settings of :mod:`lmi`, in one place, by section.

Each constant says what it is relative to. They are plain module constants (never changed
at run time by lmi); a caller who needs other values passes ``tol`` / ``solver_options`` to
:func:`lmi.design_terminal` or the keywords of :func:`lmi.design_distributed`.
"""

from __future__ import annotations

__all__ = [
    "CHECK_EVERY", "CHORDAL_MIN_STATES", "CONSENSUS_CLARABEL", "CONSENSUS_DELTA", "DEFAULT_CLARABEL",
    "DEFAULT_EPS", "DEFAULT_RHO", "GAIN_LADDER", "GLOBAL_TOL", "LOCAL_CLARABEL", "LOCAL_DELTA",
    "LYAPUNOV_TOL", "MAX_REPAIR", "RELAXATION", "RETRY_LADDER", "RUNG_ROUNDS", "S_FLOOR", "SYMMETRY_TOL",
    "TRACE_WEIGHT",
]

# --------------------------------------------------------------------------- input checks
#: symmetry of Q, R: ``|M - M'| <= SYMMETRY_TOL * max(1, max|M|)``
SYMMETRY_TOL = 1e-10

# --------------------------------------------------------------------------- certificate
#: default tolerance on the relative Lyapunov residual lambda_max(M) / lambda_max(S) of
#: M = (A+BK)'S(A+BK) - S + Q + K'RK
LYAPUNOV_TOL = 1e-9
#: accepted log det S change per state of a repair (1e-6: about a 1e-6 relative enlargement of S)
MAX_REPAIR = 1e-6

# --------------------------------------------------------------------------- centralized SDP
#: state dimension from which Clarabel's chordal decomposition is switched on: it splits the
#: big LMI into cliques whose recombination loses accuracy on small problems like the
#: benchmark's, where the full cone is cheap, and makes large sparse ones tractable (block
#: design, 10 areas: 18 s -> 3.7 s; 20 areas: > 300 s -> 44 s)
CHORDAL_MIN_STATES = 40
#: Clarabel settings of the SDP (gaps absolute/relative and feasibility in Clarabel's own
#: scaled norms). faer's factorization proved more robust than qdldl (which "auto" picks
#: for small problems): qdldl stalled into NumericalError on badly scaled random designs
DEFAULT_CLARABEL = {
    "chordal_decomposition_enable": False,
    "direct_solve_method": "faer",
    "max_iter": 300,
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
}
#: (back-off, Clarabel settings) of the successive solves of one design; the back-off tightens
#: the Lyapunov inequality (Q + backoff I in scaled coordinates) and the constraints (bound
#: 1 - backoff); after a solve that returned an uncertifiable answer the coordinates are also
#: re-whitened from that answer
RETRY_LADDER = (
    (0.0, {}),
    (0.0, {"equilibrate_enable": False}),
    (1e-8, {"static_regularization_constant": 1e-7}),
    (1e-6, {"direct_solve_method": "qdldl", "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9}),
)

# --------------------------------------------------------------------------- distributed design
#: strict margins of the local LMIs (2), relative to the normalization scale
LOCAL_DELTA = 1e-7
S_FLOOR = 1e-7
#: margin of (2) in the consensus step: the tie averages then stay feasible for both ends
#: while the copies still disagree a little (the check step uses LOCAL_DELTA)
CONSENSUS_DELTA = 1e-2
#: weight of tr(S_i) against the consensus penalty in the consensus step
TRACE_WEIGHT = 1.0
#: Clarabel settings of the local problems (their answers are certified globally)
LOCAL_CLARABEL = {"max_iter": 200, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}
#: the consensus step only steers the tie matrices (its answer is never certified): looser
CONSENSUS_CLARABEL = {"max_iter": 100, "tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-7}
#: contraction margin eps of (1), and the default consensus penalty
DEFAULT_EPS = 1e-3
DEFAULT_RHO = 30.0
#: over-relaxation of the consensus steps (1: plain ADMM)
RELAXATION = 1.8
#: consensus rounds between two check steps (each costs about one round)
CHECK_EVERY = 2
#: rungs (w, r) of the local gain design, tried in turn: the LQR gain with the non-output state
#: weights scaled by w and R by r ((1, 1): plain LQR). The second rung certified synthetic
#: networks in 4-12 rounds (ring + chords, M = 50 / 200 / 1000) and 8-68 (grid, M = 50 / 200 /
#: 1000), where (0.1, 1) took 28-32 rounds on the rings and left the 1000-area grid infeasible
#: (the joint problem of every local LMI has a Farkas certificate: benchmarks.diag_distributed_lmi)
GAIN_LADDER = ((1.0, 1.0), (0.1, 0.1))
#: consensus rounds of each rung of the ladder but the last (which gets the rest)
RUNG_ROUNDS = 40
#: tolerance of the global certificate: lambda_max(decrease) <= GLOBAL_TOL * lambda_max(S)
GLOBAL_TOL = 1e-9
