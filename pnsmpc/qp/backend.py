"""``casadi.conic`` solvers for a :class:`~pnsmpc.qp.parametric.ParametricQp`, created once,
updated per call.

Only the row bounds and the linear term g = F theta + f change per call; H and the
constraint matrix [A; Aeq] are passed as precomputed ``DM`` constants. qpOASES keeps its
working set between calls (CasADi hot-starts it); the previous primal and dual solutions
are passed as ``x0`` / ``lam_x0`` / ``lam_a0`` warm starts to all. :meth:`ConicBackend.reset`
forgets both (a fresh instance for qpOASES).

HiGHS is refused: CasADi's HiGHS plugin has returned wrong solutions on MPC QPs.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from pnsmpc.errors import ControllerConfigError
from pnsmpc.io.native import native_stdout_silenced
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.settings import ACTIVE_MULTIPLIER_TOL, ACTIVE_SLACK_TOL, PLUGIN_OPTIONS, TIGHT_SLACK_TOL

__all__ = ["ConicBackend", "ConicResult", "REFUSED", "SOLVER_OPTIONS", "active_rows",
           "check_solver_name", "dense_dm", "tight_rows"]

#: the accepted plugins and their options (:data:`pnsmpc.settings.PLUGIN_OPTIONS`)
SOLVER_OPTIONS = PLUGIN_OPTIONS
REFUSED = {"highs": "CasADi's HiGHS plugin has returned wrong solutions on MPC QPs"}


def check_solver_name(name: str) -> str:
    """The plugin name in lower case; :class:`ControllerConfigError` if refused or unknown."""
    key = str(name).lower()
    if key in REFUSED:
        raise ControllerConfigError(f"solver {name!r} is refused: {REFUSED[key]}")
    if key not in SOLVER_OPTIONS:
        raise ControllerConfigError(
            f"solver {name!r} is not supported; choose one of {sorted(SOLVER_OPTIONS)}")
    return key


@dataclass
class ConicResult:
    """One plugin call: the plugin's word (``success``, ``status``) and its raw answer."""

    success: bool
    status: str
    z: np.ndarray | None
    lam_x: np.ndarray | None
    lam_a: np.ndarray | None

    def __iter__(self):  # (success, status, z, lam_x, lam_a), as the tuple it replaces
        return iter((self.success, self.status, self.z, self.lam_x, self.lam_a))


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
    """One ``casadi.conic`` instance for ``qp``."""

    def __init__(self, qp: ParametricQp, name: str, options: dict | None = None) -> None:
        self.name = check_solver_name(name)
        self.qp = qp
        opts = dict(SOLVER_OPTIONS[self.name])
        opts.update(options or {})
        nz, nrow = qp.nz, qp.ng + qp.ne
        if self.name == "hpipm":  # one stage holding all variables (dense QP)
            opts.update({"N": 0, "nx": [nz], "nu": [0], "ng": [nrow]})
        self._H = dense_dm(qp.H)
        self._A = dense_dm(qp.A, qp.Aeq) if nrow else ca.DM(0, nz)
        self._make_solver = lambda: ca.conic(f"pnsmpc_{self.name}", self.name,
                                             {"h": ca.Sparsity.dense(nz, nz),
                                              "a": ca.Sparsity.dense(self._A.shape[0], nz)}, opts)
        self._build()
        self._lbx = ca.DM(qp.lbz)
        self._ubx = ca.DM(qp.ubz)
        self._warm: dict | None = None
        self._used = False  # called since the last (re)build

    def _build(self) -> None:
        with native_stdout_silenced():  # qpOASES prints its banner at construction
            self.solver = self._make_solver()

    def reset(self) -> None:
        """Forget the warm start (and qpOASES's working set: a fresh instance)."""
        self._warm = None
        if self.name == "qpoases" and self._used:
            self._build()
        self._used = False

    def solve(self, theta: np.ndarray) -> ConicResult:
        """Call the plugin at ``theta`` (never raises on a solver failure)."""
        lo, up = self.qp.row_bounds(theta)
        args = {"h": self._H, "a": self._A, "g": self.qp.gradient(theta), "lbx": self._lbx,
                "ubx": self._ubx, "lba": lo, "uba": up}
        if self._warm is not None:
            args.update(self._warm)
        self._used = True
        try:
            if self.name == "qpoases":  # it prints errors to stdout whatever printLevel says
                with native_stdout_silenced():
                    res = self.solver(**args)
            else:
                res = self.solver(**args)
        except RuntimeError as exc:  # error_on_fail is off, but be safe
            self._warm = None
            return ConicResult(False, f"exception: {exc}", None, None, None)
        stats = self.solver.stats()
        success = bool(stats.get("success", False))
        z = np.array(res["x"]).ravel()
        lam_x = np.array(res["lam_x"]).ravel()
        lam_a = np.array(res["lam_a"]).ravel()
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(lam_x))
                and np.all(np.isfinite(lam_a))):
            success = False
        if success:
            self._warm = {"x0": res["x"], "lam_x0": res["lam_x"], "lam_a0": res["lam_a"]}
        else:
            self._warm = None
            if self.name == "qpoases":
                # qpOASES keeps its hot-start state inside the CasADi function; after a
                # failure every later call fails ("Unable to perform homotopy as previous
                # QP is not solved"), so start from a fresh instance.
                self._build()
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
