"""Tolerances and solver defaults of pnsmpc, in one place.

Each constant says what it is relative to. They are plain module constants (never
changed at run time by pnsmpc); a caller who needs other values passes them as the
``tol`` / ``options`` arguments of the classes that use them. :mod:`lmi` keeps its own
tolerances: it knows nothing about pnsmpc.
"""

from __future__ import annotations

import math

__all__ = [
    "ACTIVE_MULTIPLIER_TOL", "ACTIVE_SLACK_TOL", "CLARABEL_KTRATIO", "CLARABEL_MAX_ITER",
    "CLARABEL_TOL", "DEFAULT_QP_SOLVER", "INPUT_BOUND_TOL", "LAW_CACHE_SIZE", "MAX_LAW_TRIES", "PD_TOL",
    "PLUGIN_OPTIONS", "POLISH_ACCEPT_TOL", "POLISH_ITERATIONS", "POLISH_TOL", "PSD_TOL",
    "ROWS_DENSE_BYTES", "SIGN_TOL", "SOFT_CLARABEL_TOL", "SOFT_DAQP_PRIMAL_TOL", "SOFT_DUAL_DRIFT_TOL", "SOFT_DUAL_MAX_ROWS",
    "SOFT_PENALTY", "SOFT_QP_SOLVER", "SOFT_QUADRATIC",
    "SOFT_VERIFIED_MAX_VARIABLES", "SOFT_WARM_SETS", "SOFT_WARM_SIMILARITY", "SPARSE_SOFT_MAX_VARIABLES",
    "SYMMETRY_ATOL", "SYMMETRY_RTOL",
    "TERMINAL_LEVEL_RTOL", "TIGHT_SLACK_TOL", "VERIFY_TOL",
    "CONSTRAINT_VIOLATION_TOL", "THETA_MAX_PLAUSIBLE",
]

# --------------------------------------------------------------------------- verification
#: KKT verification tolerance of every answer reported "optimal": stationarity relative to
#: max(1, max|H|) (affine laws) or to max(1, max|F theta + f|) (solver answers), primal
#: feasibility and equalities absolute, multiplier signs absolute.
VERIFY_TOL = 1e-8
#: x(N)'S x(N) <= level * (1 + TERMINAL_LEVEL_RTOL) counts as inside the terminal ellipsoid.
TERMINAL_LEVEL_RTOL = 1e-12

#: the closed loop accepts a step's input when |u_i| <= u_max_i + INPUT_BOUND_TOL * max(1, u_max_i)
INPUT_BOUND_TOL = 1e-9

# --------------------------------------------------------------------------- matrix checks
#: symmetry of Q, R, S: |M - M'| <= SYMMETRY_RTOL |M'| + SYMMETRY_ATOL * max(1, max|M|)
SYMMETRY_RTOL = 1e-10
SYMMETRY_ATOL = 1e-12
#: positive definite: min eigenvalue > PD_TOL * max(1, max|M|)
PD_TOL = 1e-12
#: positive semidefinite: min eigenvalue >= -PSD_TOL * max(1, max|M|)
PSD_TOL = 1e-9

# --------------------------------------------------------------------------- active sets
#: a solver multiplier marks its row active when |lambda| > ACTIVE_MULTIPLIER_TOL * max(1, max|lambda|)
ACTIVE_MULTIPLIER_TOL = 1e-9
#: ... and the row's slack is <= ACTIVE_SLACK_TOL * (1 + |b0|) (b0: the row's constant bound)
ACTIVE_SLACK_TOL = 1e-6
#: second guess: every row with slack <= TIGHT_SLACK_TOL * (1 + |b0|)
TIGHT_SLACK_TOL = 1e-7
#: affine laws kept in the LRU cache, and how many of them are tried before the solver
LAW_CACHE_SIZE = 8
MAX_LAW_TRIES = 3
#: the one-sided rows of a parametric QP are formed as dense matrices when these take at most
#: this many bytes (fewer numpy calls per QP step), else kept as an index map (no copies)
ROWS_DENSE_BYTES = 8 * 2**20

# --------------------------------------------------------------------------- QP plugins
#: the casadi.conic plugin used by default: the fastest exact plugin measured by
#: experiments/bench_solvers.py (README, "solvers")
DEFAULT_QP_SOLVER = "daqp"
#: options of each accepted casadi.conic plugin (HiGHS is refused, see pnsmpc.qp.backend)
PLUGIN_OPTIONS: dict[str, dict] = {
    "qpoases": {"printLevel": "none", "sparse": False, "error_on_fail": False},
    "daqp": {"error_on_fail": False},
    "osqp": {"error_on_fail": False, "warm_start_primal": True, "warm_start_dual": True,
             "osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True,
                      "max_iter": 100000}},
    "proxqp": {"error_on_fail": False, "proxqp": {"eps_abs": 1e-10, "max_iter": 10000}},
    "hpipm": {"error_on_fail": False, "hpipm": {"res_g_max": 1e-11, "res_b_max": 1e-11,
                                                "res_d_max": 1e-11, "res_m_max": 1e-11,
                                                "iter_max": 200}},
}

# --------------------------------------------------------------------------- soft re-solve
#: exact L1 penalty rho on the slacks of the soft QP (above the largest multiplier of P^N
#: the soft problem has the solution of P^N whenever P^N is feasible)
SOFT_PENALTY = 1e6
#: ... plus c/2 |slack|^2 with c = SOFT_QUADRATIC * max(1, max|H|): zero slope at zero
#: slack (exactness kept), a strictly convex soft QP for the verified layer
SOFT_QUADRATIC = 1.0
#: the plugin of the soft re-solve's verified solver
SOFT_QP_SOLVER = "daqp"
#: primal feasibility tolerance of DAQP's own soft rows (:mod:`pnsmpc.qp.soft_daqp`; DAQP's
#: default 1e-6 left one of 200 scenario-2 answers at a KKT residual of 7e-7 > VERIFY_TOL)
SOFT_DAQP_PRIMAL_TOL = 1e-10

#: above this many soft variables (z and slacks) the dense laws cost too much: Clarabel
SOFT_VERIFIED_MAX_VARIABLES = 2000
#: the soft dual active-set solver keeps the dual Hessian of all one-sided rows (r x r
#: floats): up to this many rows (32 MB); above, the verified layer (DAQP) alone
SOFT_DUAL_MAX_ROWS = 2000
#: ... which recomputes its multipliers from scratch when an active row's value drifts from
#: zero by more than SOFT_DUAL_DRIFT_TOL * max(1, max|row values at the start|)
SOFT_DUAL_DRIFT_TOL = 1e-11
#: working sets of earlier soft answers kept as warm starts of the soft dual active-set solver
SOFT_WARM_SETS = 16
#: ... the one used is the most similar (Jaccard index of the rows violated at the
#: unconstrained optimum), when at least SOFT_WARM_SIMILARITY; otherwise a cold start
SOFT_WARM_SIMILARITY = 0.7
#: the sparse MPC's soft re-solve (Clarabel, pnsmpc.control.sparse_soft) runs up to this many
#: soft variables (z, state-bound and terminal slacks); above, a step without an optimum
#: shifts the previous plan. Measured, one thread: 0.5 s at 10 700 (100 areas, N = 15),
#: 18-21 s at 107 000 (1000 areas), where the certified infeasible step alone takes 0.3-0.5 s
SPARSE_SOFT_MAX_VARIABLES = 20000

# --------------------------------------------------------------------------- Clarabel (SOCP)
#: Clarabel's tol_gap_abs = tol_gap_rel = tol_feas for the ellipsoid SOCP (absolute/relative
#: gap and feasibility in Clarabel's own scaled norms)
CLARABEL_TOL = 1e-12
#: ... for the phase-1 LP of the soft re-solve
SOFT_CLARABEL_TOL = 1e-10
CLARABEL_KTRATIO = 1e-10
CLARABEL_MAX_ITER = 200

# --------------------------------------------------------------------------- SOCP polishing
#: Newton on the active-set KKT equations stops at this residual (stationarity relative to
#: 1 + max|F theta|, equalities absolute, ellipsoid relative to level) ...
POLISH_TOL = 1e-12
POLISH_ITERATIONS = 20
#: ... and its point is accepted when the residual is <= POLISH_ACCEPT_TOL and every slack
#: and multiplier is >= -SIGN_TOL (absolute)
POLISH_ACCEPT_TOL = 1e-10
SIGN_TOL = 1e-9

# --------------------------------------------------------------------------- the harness
#: a closed loop whose plant states or inputs exceed their bounds (|dtheta_i| <= theta_max_i,
#: |u_i| <= u_max_i) by more than this (absolute) has violated a constraint: flagged in the
#: sweep's status and counted by the Monte Carlo summary
CONSTRAINT_VIOLATION_TOL = 1e-9
#: a theta_max [rad] above this is stated as implausible before a run (degrees given by
#: mistake?): the linear model's sin(dtheta) ~ dtheta is 10 % off at pi/4
THETA_MAX_PLAUSIBLE = math.pi / 4
