"""DAQP (``casadi.conic``) for a :class:`~pnsmpc.qp.parametric.ParametricQp`, created once,
updated per call.

Only the row bounds and the linear term g = F theta + f change per call; H and the
constraint matrix [A; Aeq] are passed as precomputed ``DM`` constants, and the previous
primal and dual solutions as ``x0`` / ``lam_x0`` / ``lam_a0`` warm starts.
:meth:`ConicBackend.reset` forgets them.

DAQP (a dual active-set method in C) is the one QP solver of the condensed formulation:
the fastest exact plugin measured (``python -m benchmarks.solvers`` compares it with
qpOASES, OSQP, PROXQP and HPIPM). Any other name is refused by :func:`check_solver_name`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from pnsmpc.errors import ControllerConfigError
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.settings import ACTIVE_MULTIPLIER_TOL, ACTIVE_SLACK_TOL, TIGHT_SLACK_TOL

__all__ = ["QP_SOLVER", "ConicBackend", "ConicResult", "active_rows", "check_solver_name", "dense_dm",
           "tight_rows"]

QP_SOLVER = "daqp"
"""The ``casadi.conic`` plugin of the condensed QP."""


def check_solver_name(name: str) -> str:
    """``"daqp"`` for ``"auto"`` or ``"daqp"`` (any case); :class:`ControllerConfigError` otherwise."""
    key = str(name).lower()
    if key not in ("auto", QP_SOLVER):
        raise ControllerConfigError(
            f"solver: expected 'auto' or {QP_SOLVER!r} (the condensed QP's solver), found {name!r}; "
            "other casadi.conic plugins are compared in benchmarks/solvers.py")
    return QP_SOLVER


@dataclass
class ConicResult:
    """One DAQP call: its word (``success``, ``status``) and its raw answer."""

    success: bool
    status: str
    z: np.ndarray | None
    lam_x: np.ndarray | None
    lam_a: np.ndarray | None


def dense_dm(*blocks: np.ndarray, block_bytes: int = 2**23) -> ca.DM:
    """The vertical stack of ``blocks`` (same column count) as a dense ``DM``, filled by column
    blocks of about ``block_bytes``: ``ca.DM(M)`` holds several copies of M at once (a 1500 x 1500
    matrix: 18 MB of data, 120 MB peak), this holds the DM and one block. Same values."""
    rows, cols = sum(b.shape[0] for b in blocks), blocks[0].shape[1]
    out = ca.DM.zeros(rows, cols)
    step = max(1, block_bytes // (8 * max(rows, 1)))
    for j in range(0, cols, step):
        k = min(step, cols - j)
        chunk = np.vstack([b[:, j:j + k] for b in blocks])
        out.nz[j * rows:(j + k) * rows] = chunk.T.ravel()  # column-major nonzeros
    return out


class ConicBackend:
    """One DAQP instance (``casadi.conic``) for ``qp``."""

    def __init__(self, qp: ParametricQp) -> None:
        self.qp = qp
        nz, nrow = qp.nz, qp.ng + qp.ne
        self._H = dense_dm(qp.H)
        self._A = dense_dm(qp.A, qp.Aeq) if nrow else ca.DM(0, nz)
        self.solver = ca.conic("pnsmpc_daqp", QP_SOLVER, {"h": ca.Sparsity.dense(nz, nz),
                                                          "a": ca.Sparsity.dense(self._A.shape[0], nz)},
                               {"error_on_fail": False})
        self._lbx = ca.DM(qp.lbz)
        self._ubx = ca.DM(qp.ubz)
        self._warm: dict | None = None

    def reset(self) -> None:
        """Forget the warm start."""
        self._warm = None

    def solve(self, theta: np.ndarray) -> ConicResult:
        """Call DAQP at ``theta`` (never raises on a solver failure)."""
        lo, up = self.qp.row_bounds(theta)
        args = {"h": self._H, "a": self._A, "g": self.qp.gradient(theta), "lbx": self._lbx,
                "ubx": self._ubx, "lba": lo, "uba": up}
        if self._warm is not None:
            args.update(self._warm)
        try:
            res = self.solver(**args)
        except RuntimeError as exc:  # error_on_fail is off, but be safe
            self._warm = None
            return ConicResult(False, f"exception: {exc}", None, None, None)
        stats = self.solver.stats()
        z = np.array(res["x"]).ravel()
        lam_x = np.array(res["lam_x"]).ravel()
        lam_a = np.array(res["lam_a"]).ravel()
        success = bool(stats.get("success", False)) and bool(
            np.all(np.isfinite(z)) and np.all(np.isfinite(lam_x)) and np.all(np.isfinite(lam_a)))
        self._warm = {"x0": res["x"], "lam_x0": res["lam_x"], "lam_a0": res["lam_a"]} if success else None
        return ConicResult(success, str(stats.get("return_status", "")), z, lam_x, lam_a)


def active_rows(qp: ParametricQp, z, lam_x, lam_a, theta, tol_lam: float = ACTIVE_MULTIPLIER_TOL,
                tol_slack: float = ACTIVE_SLACK_TOL) -> tuple[int, ...]:
    """One-sided rows (:attr:`ParametricQp.rows`) that a conic solution marks active:
    multiplier sign beyond ``tol_lam * max(1, max|lambda|)`` and slack <= ``tol_slack * (1 + |b0|)``."""
    rows = qp.rows
    scale = max(1.0, np.abs(lam_x).max(initial=0.0), np.abs(lam_a).max(initial=0.0))
    lam = np.concatenate((lam_x, lam_a[:qp.ng]))[rows.source] * rows.sign
    cand = np.flatnonzero(lam > tol_lam * scale)
    if cand.size:
        slack = rows.slack(z, theta, cand)
        cand = cand[slack <= tol_slack * (1.0 + np.abs(rows.b0[cand]))]
    return tuple(int(r) for r in cand)


def tight_rows(qp: ParametricQp, z, theta, tol_slack: float = TIGHT_SLACK_TOL) -> tuple[int, ...]:
    """One-sided rows whose slack at z is <= ``tol_slack * (1 + |b0|)``."""
    rows = qp.rows
    slack = rows.slack(z, theta)
    return tuple(int(r) for r in np.flatnonzero(slack <= tol_slack * (1.0 + np.abs(rows.b0))))
