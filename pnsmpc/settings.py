"""Tolerances and solver defaults of pnsmpc, in one place, by section.

Each constant says what it is relative to. They are plain module constants (never
changed at run time by pnsmpc); a caller who needs other values passes them as the
``tol`` / ``options`` arguments of the classes that use them. :mod:`lmi` keeps its own
(:mod:`lmi.settings`): it knows nothing about pnsmpc.
"""

from __future__ import annotations

import math

__all__ = [
    "ACTIVE_MULTIPLIER_TOL", "ACTIVE_SLACK_TOL", "CLARABEL_KTRATIO", "CLARABEL_MAX_ITER", "CLARABEL_TOL",
    "CONDENSED_MAX_HORIZON", "CONSTRAINT_VIOLATION_TOL", "CONDENSED_MAX_STATES", "FARKAS_FREE_TOL", "INPUT_BOUND_TOL", "LAW_CACHE_SIZE",
    "MAX_LAW_TRIES", "PD_TOL", "POLISH_ACCEPT_TOL", "POLISH_ITERATIONS", "POLISH_TOL", "PSD_TOL",
    "ROWS_DENSE_BYTES", "SIGN_TOL", "SOFT_CLARABEL_TOL", "SOFT_DAQP_PRIMAL_TOL", "SOFT_PENALTY",
    "SOFT_QUADRATIC", "SOFT_VERIFIED_MAX_VARIABLES", "SPARSE_DEPENDENCE_TOL", "SPARSE_DIVERGENCE",
    "SPARSE_FEASIBILITY_TOL", "SPARSE_MAX_REFINE", "SPARSE_REFINE_TOL", "SPARSE_REGULARIZATION",
    "SPARSE_SINGULAR_TOL", "SPARSE_SOFT_MAX_VARIABLES", "SYMMETRY_ATOL", "SYMMETRY_RTOL", "THETA_MAX_PLAUSIBLE",
    "TERMINAL_LEVEL_RTOL", "TERMINAL_ROW_REDUNDANCY_RTOL", "TIGHT_SLACK_TOL", "VERIFY_TOL",
]

# --------------------------------------------------------------------------- verification
#: KKT verification tolerance of every answer reported "optimal": stationarity relative to
#: ``max(1, max|H|)`` (affine laws) or to ``max(1, max|F theta + f|)`` (solver answers), primal
#: feasibility and equalities absolute, multiplier signs absolute.
VERIFY_TOL = 1e-8
#: ``x(N)'S x(N) <= level * (1 + TERMINAL_LEVEL_RTOL)`` counts as inside the terminal ellipsoid.
TERMINAL_LEVEL_RTOL = 1e-12

#: the closed loop accepts a step's input when ``|u_i| <= u_max_i + INPUT_BOUND_TOL * max(1, u_max_i)``
INPUT_BOUND_TOL = 1e-9

# --------------------------------------------------------------------------- matrix checks
#: symmetry of Q, R, S: ``|M - M'| <= SYMMETRY_RTOL |M'| + SYMMETRY_ATOL * max(1, max|M|)``
SYMMETRY_RTOL = 1e-10
#: ... the absolute part of that symmetry test
SYMMETRY_ATOL = 1e-12
#: positive definite: min eigenvalue ``> PD_TOL * max(1, max|M|)``
PD_TOL = 1e-12
#: positive semidefinite: min eigenvalue ``>= -PSD_TOL * max(1, max|M|)``
PSD_TOL = 1e-9

# --------------------------------------------------------------------------- condensed QP: active sets
#: a solver multiplier marks its row active when ``|lambda| > ACTIVE_MULTIPLIER_TOL * max(1, max|lambda|)``
ACTIVE_MULTIPLIER_TOL = 1e-9
#: ... and the row's slack is ``<= ACTIVE_SLACK_TOL * (1 + |b0|)`` (``b0``: the row's constant bound)
ACTIVE_SLACK_TOL = 1e-6
#: second guess: every row with slack ``<= TIGHT_SLACK_TOL * (1 + |b0|)``
TIGHT_SLACK_TOL = 1e-7
#: affine laws kept in the LRU cache, and how many of them are tried before the solver
LAW_CACHE_SIZE = 8
#: ... the cached affine laws tried at a step before the solver runs
MAX_LAW_TRIES = 3
#: the one-sided rows of a parametric QP are formed as dense matrices when these take at most
#: this many bytes (fewer numpy calls per QP step), else kept as an index map (no copies)
ROWS_DENSE_BYTES = 8 * 2**20

# --------------------------------------------------------------------------- sparse QP
# (pnsmpc.qp.sparse_box: the Schur dual active-set method on one LDL' factorization)
#: relative regularization of the LDL' factorization of ``K0 = [[H, C'], [C, 0]]``: ``+-delta I`` with
#: ``delta = SPARSE_REGULARIZATION * max(1, max|K0|)`` (removed by iterative refinement)
SPARSE_REGULARIZATION = 1e-12
#: iterative refinement stops at the backward error ``max|K0 y - rhs| <= SPARSE_REFINE_TOL *
#: max(1, max|rhs|, ||K0||_inf max|y|)``, after ``SPARSE_MAX_REFINE`` steps, or when a step
#: does not reduce the residual
SPARSE_REFINE_TOL = 1e-14
#: ... the most refinement steps per solve
SPARSE_MAX_REFINE = 6
#: ``K0`` is refused as singular when a test solve leaves a residual above ``SPARSE_SINGULAR_TOL *
#: max(1, max|rhs|)`` (a regular one leaves rounding level: 5.6e-8 at 131 000 unknowns)
SPARSE_SINGULAR_TOL = 1e-6
#: a bound counts as violated above SPARSE_FEASIBILITY_TOL (absolute; kept below VERIFY_TOL)
SPARSE_FEASIBILITY_TOL = 1e-10
#: an added bound is a combination of the working set when its Schur pivot is below
#: SPARSE_DEPENDENCE_TOL times its diagonal entry of K0^-1
SPARSE_DEPENDENCE_TOL = 1e-8
#: the iterations stop ("diverged") when a multiplier exceeds ``SPARSE_DIVERGENCE * max(1, max|g|)``
SPARSE_DIVERGENCE = 1e12
#: a Farkas certificate's ``C'nu`` counts as zero on the unbounded entries below
#: ``FARKAS_FREE_TOL * max|C'nu|``
FARKAS_FREE_TOL = 1e-12
#: the centralized controller is the condensed one up to this many states and this horizon
#: (pnsmpc.control.sparse.choose_formulation); larger zero-terminal problems are sparse
CONDENSED_MAX_STATES = 40
#: ... and the longest horizon of the condensed formulation (terminal "zero")
CONDENSED_MAX_HORIZON = 30

# --------------------------------------------------------------------------- soft re-solve
#: exact L1 penalty rho on the slacks of the soft QP (above the largest multiplier of P^N
#: the soft problem has the solution of P^N whenever P^N is feasible)
SOFT_PENALTY = 1e6
#: ... plus ``c/2 |slack|^2`` with ``c = SOFT_QUADRATIC * max(1, max|H|)``: zero slope at zero
#: slack (exactness kept), a strictly convex soft QP
SOFT_QUADRATIC = 1.0
#: primal feasibility tolerance of DAQP's own soft rows (:mod:`pnsmpc.qp.soft_daqp`; absolute,
#: in the rows' units; DAQP's default 1e-6 can leave an answer at a KKT residual above
#: ``VERIFY_TOL``)
SOFT_DAQP_PRIMAL_TOL = 1e-10
#: DAQP's verified soft rows up to this many soft variables (z and slacks; dense laws and
#: data); above, Clarabel (pnsmpc.qp.soft.SparseSoftQp)
SOFT_VERIFIED_MAX_VARIABLES = 2000
#: the sparse MPC's soft re-solve (Clarabel) runs up to this many soft variables (z, state-bound
#: and terminal slacks); above, a step without an optimum shifts the previous plan. The cost of
#: the re-solve grows with the size: ``python -m benchmarks.sparse_active`` measures it
SPARSE_SOFT_MAX_VARIABLES = 20000

# --------------------------------------------------------------------------- Clarabel (SOCP)
#: Clarabel's tol_gap_abs = tol_gap_rel = tol_feas for the ellipsoid SOCP (absolute/relative
#: gap and feasibility in Clarabel's own scaled norms)
CLARABEL_TOL = 1e-12
#: ... for the soft re-solve and its phase-1 LP
SOFT_CLARABEL_TOL = 1e-10
#: Clarabel's ``tol_ktratio`` (both problems)
CLARABEL_KTRATIO = 1e-10
#: Clarabel's iteration limit (both problems)
CLARABEL_MAX_ITER = 200

# --------------------------------------------------------------------------- SOCP polishing
#: Newton on the active-set KKT equations stops at this residual (stationarity relative to
#: ``1 + max|F theta|``, equalities absolute, ellipsoid relative to level) ...
POLISH_TOL = 1e-12
#: ... after at most this many Newton steps
POLISH_ITERATIONS = 20
#: ... and its point is accepted when the residual is <= POLISH_ACCEPT_TOL and every slack
#: and multiplier is >= -SIGN_TOL (absolute)
POLISH_ACCEPT_TOL = 1e-10
#: ... the sign tolerance of that acceptance test (absolute)
SIGN_TOL = 1e-9

# --------------------------------------------------------------------------- tube MPC terminal set
#: :mod:`pnsmpc.mpc.invariant`: the rows ``c'F^m`` of the next m are redundant for the terminal set when
#: their maxima over the set so far are <= their bounds * (1 + TERMINAL_ROW_REDUNDANCY_RTOL)
TERMINAL_ROW_REDUNDANCY_RTOL = 1e-9

# --------------------------------------------------------------------------- the harness
#: a closed loop whose plant states or inputs exceed their bounds (``|dtheta_i| <= theta_max_i``,
#: ``|u_i| <= u_max_i``) by more than this (absolute) has violated a constraint: flagged in the
#: sweep's status and counted by the Monte Carlo summary
CONSTRAINT_VIOLATION_TOL = 1e-9
#: a theta_max [rad] above this is stated as implausible before a run (degrees given by
#: mistake?): the linear model's ``sin(dtheta) ~ dtheta`` is 10 % off at pi/4
THETA_MAX_PLAUSIBLE = math.pi / 4
