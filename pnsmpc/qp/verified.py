"""Verified solves of a :class:`~pnsmpc.qp.parametric.ParametricQp` at a sequence of theta.

Per call ``solve(theta)``:

1. ``active_set_map``: the affine KKT laws of the most recently used active sets are
   evaluated (one mat-vec each) and checked (slacks >= 0, multipliers >= 0, KKT residual
   bound).
2. ``qp``: otherwise the ``casadi.conic`` plugin is called (warm-started; qpOASES
   hot-started); the active set is read from its multipliers (then from the tight rows)
   and the answer is *polished* by that set's law, which is cached for later calls.
3. ``qp_unpolished``: when no law verifies, the plugin's point is accepted only if it
   passes :meth:`ParametricQp.kkt_residual` with the plugin's own multipliers.

Every answer reported ``"optimal"`` is verified to ``tol``
(:data:`pnsmpc.settings.VERIFY_TOL` by default).
"""

from __future__ import annotations

import time

import numpy as np

from pnsmpc.qp.active_set import ActiveSetMap, LawValue
from pnsmpc.qp.backend import ConicBackend, active_rows, check_solver_name, tight_rows
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.solution import QpSolution
from pnsmpc.settings import DEFAULT_QP_SOLVER, LAW_CACHE_SIZE, MAX_LAW_TRIES, VERIFY_TOL

__all__ = ["VerifiedQpSolver"]


class VerifiedQpSolver:
    """Cached affine laws, then a ``casadi.conic`` plugin, polishing and KKT verification.

    Parameters
    ----------
    qp : ParametricQp
    solver : str
        ``"auto"`` (:data:`pnsmpc.settings.DEFAULT_QP_SOLVER`) or a plugin name of
        :data:`pnsmpc.settings.PLUGIN_OPTIONS`.
    cache_size : int
        Laws kept (LRU).
    max_law_tries : int
        Cached laws tried before the plugin is called.
    tol : float
        Verification tolerance.
    options : dict, optional
        Overrides of the plugin's options (checked by CasADi when the plugin is built, at
        the first solve that needs it).
    polish_first : bool
        True (default): a plugin answer is polished by the law of its active set (built and
        cached) before its own point is considered; False: the plugin's point is accepted
        when it passes the KKT check, and a law is built only otherwise (cheaper when the
        active sets rarely repeat, e.g. the soft re-solve).
    """

    def __init__(self, qp: ParametricQp, solver: str = "auto", *, cache_size: int = LAW_CACHE_SIZE,
                 max_law_tries: int = MAX_LAW_TRIES, tol: float = VERIFY_TOL,
                 options: dict | None = None, polish_first: bool = True) -> None:
        self.qp = qp
        self.polish_first = bool(polish_first)
        self.solver_name = DEFAULT_QP_SOLVER if solver == "auto" else check_solver_name(solver)
        self.map = ActiveSetMap(qp, cache_size=cache_size, max_residual=tol)
        self._options = options
        self._backend: ConicBackend | None = None
        self.max_law_tries = int(max_law_tries)
        self.tol = float(tol)
        self.map.law(())  # the unconstrained law is the first guess

    @property
    def backend(self) -> ConicBackend:
        """The ``casadi.conic`` plugin, built on first use (the first call that needs it):
        its dense copies of H and [A; Aeq] are made only if a cached law does not answer."""
        if self._backend is None:
            self._backend = ConicBackend(self.qp, self.solver_name, self._options)
        return self._backend

    def reset(self) -> None:
        """A real reset: no cached law (but the unconstrained one), no warm start, a fresh
        qpOASES instance; the next solves are those of a new solver."""
        if self._backend is not None:
            self._backend.reset()
        self.map.clear()
        self.map.law(())

    def _found(self, value: LawValue, W, path: str, t0: float, extras: dict) -> QpSolution:
        lam_x, lam_a = self.qp.multipliers(W, value.lam_W, value.nu)
        extras["polished"] = True
        return QpSolution(True, "optimal", value.z, lam_x, lam_a, tuple(W), value.worst, path,
                          time.perf_counter() - t0, extras)

    def _unpolished(self, res, kkt: float, t0: float, extras: dict) -> QpSolution:
        extras["polished"] = False
        return QpSolution(True, "optimal", res.z, res.lam_x, res.lam_a, None, kkt, "qp_unpolished",
                          time.perf_counter() - t0, extras)

    def solve(self, theta: np.ndarray) -> QpSolution:
        """Verified optimum at ``theta`` (shape (nth,), finite: the caller checks), or a status."""
        t0 = time.perf_counter()
        theta1 = np.append(theta, 1.0)
        for W in self.map.recent()[:self.max_law_tries]:
            value = self.map.check(self.map.cached(W), theta1, self.tol)
            if value.ok:
                self.map.touch(W)  # only a set that answered moves to the front
                return self._found(value, W, "active_set_map", t0, {})
        res = self.backend.solve(theta)
        extras = {"solver_status": res.status}
        if not res.success:
            status = "infeasible" if "infeas" in res.status.lower() else "solver_failed"
            return QpSolution(False, status, None, time=time.perf_counter() - t0, extras=extras)
        qp = self.qp
        kkt = None
        if not self.polish_first:
            kkt = qp.kkt_residual(theta, res.z, res.lam_x, res.lam_a)
            if kkt <= self.tol:
                return self._unpolished(res, kkt, t0, extras)
        for W in (active_rows(qp, res.z, res.lam_x, res.lam_a, theta), tight_rows(qp, res.z, theta)):
            law = self.map.law(W)
            if law is not None:
                value = self.map.check(law, theta1, self.tol)
                if value.ok:
                    return self._found(value, W, "qp", t0, extras)
        if kkt is None:
            kkt = qp.kkt_residual(theta, res.z, res.lam_x, res.lam_a)
            if kkt <= self.tol:
                return self._unpolished(res, kkt, t0, extras)
        extras["solver_status"] = f"{res.status} (KKT residual {kkt:.2e})"
        return QpSolution(False, "solver_failed", None, res.lam_x, res.lam_a, None, np.inf,
                          time=time.perf_counter() - t0, extras=extras)
