"""Verified solves of a :class:`~pnsmpc.qp.parametric.ParametricQp` at a sequence of theta.

Per call ``solve(theta)``:

1. ``active_set_map``: the affine KKT laws of the most recently used active sets are
   evaluated (one mat-vec each) and checked (slacks >= 0, multipliers >= 0, KKT residual
   bound).
2. ``qp``: otherwise DAQP (``casadi.conic``, warm-started) is called; the active set is
   read from its multipliers (then from the tight rows) and the answer is *polished* by
   that set's law, which is cached for later calls.
3. ``qp_unpolished``: when no law verifies, DAQP's point is accepted only if it passes
   :meth:`ParametricQp.kkt_residual` with DAQP's own multipliers.

Every answer reported ``"optimal"`` is verified to ``tol``
(:data:`pnsmpc.settings.VERIFY_TOL` by default).
"""

from __future__ import annotations

import time

import numpy as np

from pnsmpc.qp.active_set import ActiveSetMap, AffineLaw
from pnsmpc.qp.backend import ConicBackend, active_rows, check_solver_name, tight_rows
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.solution import QpPath, QpSolution
from pnsmpc.settings import LAW_CACHE_SIZE, MAX_LAW_TRIES, VERIFY_TOL

__all__ = ["VerifiedQpSolver"]

_ONE = np.ones(1)


class VerifiedQpSolver:
    """Cached affine laws, then DAQP, polishing and KKT verification.

    Parameters
    ----------
    qp : ParametricQp
    solver : str
        ``"auto"`` or ``"daqp"`` (the QP solver; any other name is refused with
        :class:`~pnsmpc.errors.ControllerConfigError`).
    cache_size : int
        Laws kept (LRU).
    max_law_tries : int
        Cached laws tried before DAQP is called.
    tol : float
        Verification tolerance.
    """

    def __init__(self, qp: ParametricQp, solver: str = "auto", *, cache_size: int = LAW_CACHE_SIZE,
                 max_law_tries: int = MAX_LAW_TRIES, tol: float = VERIFY_TOL) -> None:
        self.qp = qp
        self.solver_name = check_solver_name(solver)
        self.map = ActiveSetMap(qp, cache_size=cache_size, max_residual=tol)
        self._backend: ConicBackend | None = None
        self.max_law_tries = int(max_law_tries)
        self.tol = float(tol)
        self._sizes = (qp.nz, qp.ng, qp.ne)
        self.map.law(())  # the unconstrained law is the first guess

    @property
    def backend(self) -> ConicBackend:
        """DAQP on this QP, built on first use (the first call that needs it): its dense
        copies of H and [A; Aeq] are made only if a cached law does not answer."""
        if self._backend is None:
            self._backend = ConicBackend(self.qp)
        return self._backend

    def reset(self) -> None:
        """A real reset: no cached law (but the unconstrained one), no warm start; the next
        solves are those of a new solver."""
        if self._backend is not None:
            self._backend.reset()
        self.map.clear()
        self.map.law(())

    def _found(self, law: AffineLaw, v: np.ndarray, worst: float, path: QpPath, t0: float,
               extras: dict) -> QpSolution:
        lam_x, lam_a = law.multipliers(v, *self._sizes)
        extras["polished"] = True
        return QpSolution(True, "optimal", v[:self._sizes[0]], lam_x, lam_a, law.W, worst, path,
                          time.perf_counter() - t0, extras)

    def solve(self, theta: np.ndarray) -> QpSolution:
        """Verified optimum at ``theta`` (shape (nth,), finite: the caller checks), or a status."""
        t0 = time.perf_counter()
        theta1 = np.concatenate((theta, _ONE))
        theta_max = float(np.maximum.reduce(np.abs(theta1)))
        evaluate = self.map.evaluate
        for law in self.map.recent_laws(self.max_law_tries):
            v, worst = evaluate(law, theta1, theta_max)
            if worst <= self.tol:
                self.map.touch(law.W)  # only a set that answered moves to the front
                return self._found(law, v, worst, "active_set_map", t0, {})
        res = self.backend.solve(theta)
        extras = {"solver_status": res.status}
        if not res.success:
            status = "infeasible" if "infeas" in res.status.lower() else "solver_failed"
            return QpSolution(False, status, None, time=time.perf_counter() - t0, extras=extras)
        qp = self.qp
        for W in (active_rows(qp, res.z, res.lam_x, res.lam_a, theta), tight_rows(qp, res.z, theta)):
            law = self.map.law(W)
            if law is not None:
                v, worst = self.map.evaluate(law, theta1, theta_max)
                if worst <= self.tol:
                    return self._found(law, v, worst, "qp", t0, extras)
        kkt = qp.kkt_residual(theta, res.z, res.lam_x, res.lam_a)
        if kkt <= self.tol:
            extras["polished"] = False
            return QpSolution(True, "optimal", res.z, res.lam_x, res.lam_a, None, kkt, "qp_unpolished",
                              time.perf_counter() - t0, extras)
        extras["solver_status"] = f"{res.status} (KKT residual {kkt:.2e})"
        return QpSolution(False, "solver_failed", None, res.lam_x, res.lam_a, None, np.inf,
                          time=time.perf_counter() - t0, extras=extras)
