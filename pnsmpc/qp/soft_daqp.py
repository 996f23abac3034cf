"""The exact-penalty soft QP of :mod:`pnsmpc.qp.soft` by DAQP's own soft constraints.

DAQP (Arnström, Bemporad & Axehill, a dual active-set solver in C, the ``daqp`` package)
relaxes a row marked soft with a slack priced ``w s + s^2 / (2 rho_soft)``: with w = rho and
rho_soft = 1/c this is the penalty ``rho s + c/2 s^2`` of :func:`pnsmpc.qp.soft.soften`, on
the hard QP's own rows (z only; the slacks stay inside DAQP). The simple bounds stay hard.
DAQP's answer is mapped to the soft QP in v = (z, s, t) and its CasADi-convention
multipliers, and KKT-verified there (:meth:`~pnsmpc.qp.parametric.ParametricQp.kkt_residual`):
only a verified answer is ``"optimal"``.

The mapping: s_i (t_j) is the violation of general row i (equality j) at z, the least slack
that z needs (for a fixed z the soft cost grows with the slack); a row's multiplier lam_i
goes to the side it is active on (> 0: the upper side ``a_i'z - s_i <= ub_i``, < 0: the lower
side); the bound s_i >= 0 carries ``min(0, |lam_i| - rho - c s_i)`` (zero for a free slack
by stationarity in s_i, its residual left to the check).

Each solve starts cold (every row inactive); ``python -m benchmarks.soft`` measures these
steps. The soft problem and why it is exact: ``docs/theory/soft_resolve.md``.
"""

from __future__ import annotations

import time

import daqp
import numpy as np

from pnsmpc.errors import ModelError
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.solution import QpSolution
from pnsmpc.settings import SOFT_DAQP_PRIMAL_TOL, VERIFY_TOL

__all__ = ["DAQP_EXIT_FLAGS", "DaqpSoftSolver"]

DAQP_SOFT = 8  # DAQP's sense flag of a soft row
DAQP_EXIT_FLAGS = {2: "soft optimal", 1: "optimal", -1: "infeasible", -2: "cycling",
                   -3: "unbounded", -4: "iteration limit", -5: "nonconvex",
                   -6: "overdetermined initial working set"}
"""DAQP's exit flags (``EXIT_*`` of its ``constants.h``); > 0 is an answer (2: with slack)."""


class DaqpSoftSolver:
    """DAQP's soft rows on the hard QP ``qp``, verified on its soft QP ``soft``.

    Parameters
    ----------
    qp : ParametricQp
        The hard QP, H positive definite (:class:`ModelError` otherwise).
    soft : ParametricQp
        Its soft QP ``soften(qp, rho, quadratic)`` (the answer is verified on it).
    rho, quadratic : float
        The penalty rho and c > 0 of ``soft``.
    tol : float
        Verification tolerance.
    """

    def __init__(self, qp: ParametricQp, soft: ParametricQp, rho: float, quadratic: float,
                 tol: float = VERIFY_TOL) -> None:
        if not quadratic > 0:
            raise ModelError(f"quadratic is {quadratic} but should be > 0")
        qp.cholesky()  # ModelError unless H is positive definite (DAQP runs with eps_prox 0)
        self.qp, self.soft, self.tol = qp, soft, float(tol)
        self.rho, self.c = float(rho), float(quadratic)
        nz, nrows = qp.nz, qp.ng + qp.ne
        self._A = np.vstack((qp.A, qp.Aeq))
        rows = qp.rows
        self._soft_row = rows.source[rows.n_bound:] - nz  # general row of each one-sided soft row
        self._soft_upper = rows.sign[rows.n_bound:] > 0
        self._sense = np.zeros(nz + nrows, dtype=np.int32)
        self._sense[nz:] = DAQP_SOFT
        m = self._sense.size
        lower, upper, g = self._data(np.zeros(qp.nth))  # any theta: each solve updates these
        self._model = daqp.Model()
        flag, _ = self._model.setup(np.ascontiguousarray(qp.H), g, self._A, upper, lower, self._sense)
        if flag < 0:
            raise ModelError(f"DAQP refused the soft QP's data (setup exit flag {flag})")
        self._model.settings = {"primal_tol": SOFT_DAQP_PRIMAL_TOL, "eps_prox": 0.0}
        self._model.soft_weights(rho_l=np.full(m, 1.0 / self.c), rho_u=np.full(m, 1.0 / self.c),
                                 w_l=np.full(m, self.rho), w_u=np.full(m, self.rho))

    def _data(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """DAQP's lower and upper bounds (simple bounds, then [A; Aeq]) and linear term at theta."""
        qp = self.qp
        lo, up = qp.row_bounds(theta)
        return np.concatenate((qp.lbz, lo)), np.concatenate((qp.ubz, up)), qp.gradient(theta)

    def solve(self, theta: np.ndarray) -> QpSolution:
        """The verified optimum of the soft QP at ``theta`` (QpSolution in v = (z, s, t)),
        or ``"solver_failed"`` with DAQP's exit flag in ``extras``."""
        t0 = time.perf_counter()
        lower, upper, g = self._data(theta)
        self._model.update(f=g, bupper=upper, blower=lower, sense=self._sense)  # cold: all inactive
        z, _, flag, info = self._model.solve()
        status = f"DAQP: {DAQP_EXIT_FLAGS.get(flag, 'exit flag')} ({flag}), {info['iterations']} iterations"
        extras = {"solver_status": status, "iterations": int(info["iterations"]), "polished": False}
        if flag <= 0 or not np.all(np.isfinite(z)):
            return QpSolution(False, "solver_failed", None, time=time.perf_counter() - t0, extras=extras)
        nz = self.qp.nz
        v, lam_x, lam_a = self._soft_answer(np.asarray(z, dtype=float), np.asarray(info["lam"], dtype=float),
                                            lower[nz:], upper[nz:])
        kkt = self.soft.kkt_residual(theta, v, lam_x, lam_a)
        found = kkt <= self.tol
        extras["solver_status"] = f"{status} (KKT residual {kkt:.2e})"
        return QpSolution(found, "optimal" if found else "solver_failed", v, lam_x, lam_a, None,
                          kkt if found else np.inf, "daqp_soft" if found else None,
                          time.perf_counter() - t0, extras)

    def _soft_answer(self, z, lam, lo, up):
        """(v, lam_x, lam_a) of the soft QP from DAQP's z and multipliers (module docstring)."""
        nz = self.qp.nz
        az = self._A @ z
        slack = np.maximum(0.0, np.maximum(az - up, lo - az))
        lam_rows = lam[nz:]
        lam_x = np.concatenate((lam[:nz], np.minimum(np.abs(lam_rows) - self.rho - self.c * slack, 0.0)))
        general = lam_rows[self._soft_row]
        eq = lam_rows[self.qp.ng:]
        lam_a = np.concatenate((np.where(self._soft_upper, np.maximum(general, 0.0), np.maximum(-general, 0.0)),
                                np.maximum(eq, 0.0), np.maximum(-eq, 0.0)))
        return np.concatenate((z, slack)), lam_x, lam_a
