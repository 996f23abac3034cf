"""Clarabel (interior point, native API) as pnsmpc uses it: one settings object, and a solve
that reuses a setup and retries once from a fresh one."""

from __future__ import annotations

import clarabel

from pnsmpc.settings import CLARABEL_KTRATIO, CLARABEL_MAX_ITER, CLARABEL_TOL

__all__ = ["clarabel_settings", "clarabel_solve"]


def clarabel_settings(tol: float = CLARABEL_TOL, max_iter: int = CLARABEL_MAX_ITER):
    """Clarabel settings of pnsmpc: quiet, gap and feasibility tolerance ``tol``, no presolve
    (keeps the data updatable)."""
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
    st.tol_ktratio = CLARABEL_KTRATIO
    st.max_iter = max_iter
    st.presolve_enable = False
    return st


def clarabel_solve(solver, P, q, A, b, cones, settings):
    """Update ``solver`` (built once on the same P, A, cones) with q, b and solve; when that
    does not end ``Solved`` (the reused setup may scale badly), solve once more from a
    fresh setup. Returns Clarabel's solution object."""
    solver.update(q=q, b=b)
    sol = solver.solve()
    if sol.status != clarabel.SolverStatus.Solved:
        sol = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
    return sol
