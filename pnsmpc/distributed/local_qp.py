"""An area's local MPC as a parametric QP, built and factorized once, verified per solve.

Area i predicts with ``x(k+1) = A x(k) + b u(k) + l dP_L + E w(k)`` over the horizon,
``w(k)`` an exogenous input (its neighbours' angles, or its tie-line flow). The decision
``y = (u(0..N-1), extra)`` and the parameter ``p = (x(0), dP_L, rest)`` determine the
stacked exogenous inputs through a fixed affine map ``w = Wy y + Wp p``, so one builder
covers the decentralized, Jacobi and ADMM local problems. The local QP is::

    min  sum_{k<N} |x(k)-xO|_Q^2 + R (u(k)-uO)^2 + |x(N)-xO|_S^2 + (rho/2)|Cy y + Cp p|^2
    s.t. |u(k)| <= u_max (k < N),  |theta(k)| <= theta_max (1 <= k < N),
         x(N) = xO                 (terminal "zero")

with ``xO = (0, 0, dP_L, dP_L)``, ``uO = dP_L``: the area's part of the centralized P^N.
It is written one-sided (``H, F, Ain, b0, bth, Aeq, Eeq``) and solved by the verified QP
layer (:class:`pnsmpc.qp.verified.VerifiedQpSolver` on
:meth:`pnsmpc.qp.parametric.ParametricQp.from_one_sided`): the affine KKT law of a recently
used active set (one mat-vec), checked; when no cached law fits, DAQP gives the active set,
whose law is built, cached and checked. Only a checked answer is returned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnsmpc.network.layout import STATES_PER_AREA as NX
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.verified import VerifiedQpSolver

__all__ = ["LocalModel", "LocalQp", "LocalSolver", "build_local_qp"]


@dataclass(frozen=True)
class LocalModel:
    """``x(k+1) = A x(k) + b u(k) + l dP_L + E w(k)``; w(k) has ``E.shape[1]`` entries."""

    A: np.ndarray
    b: np.ndarray
    l: np.ndarray
    E: np.ndarray


@dataclass
class LocalQp:
    """Parametric QP ``min 1/2 y'Hy + (F p)'y  s.t.  Ain y <= b0 + bth p,  Aeq y = Eeq p``.

    ``Xy, Xp``: predicted states x(1..N) = Xy y + Xp p (rows 4k..4k+3 are x(k+1)).
    """

    H: np.ndarray
    F: np.ndarray
    Ain: np.ndarray
    b0: np.ndarray
    bth: np.ndarray
    Aeq: np.ndarray
    Eeq: np.ndarray
    Xy: np.ndarray
    Xp: np.ndarray
    Ty: np.ndarray  # x(N) - xO = Ty y + Tp p
    Tp: np.ndarray
    N: int

    @property
    def nz(self) -> int:
        return self.H.shape[0]

    @property
    def nth(self) -> int:
        return self.F.shape[1]


def _predict(model: LocalModel, N: int, Wy: np.ndarray, Wp: np.ndarray, ny: int, npar: int):
    """x(1..N) = Xy y + Xp p for w = Wy y + Wp p (stacked w(0..N-1)), x(0) = p[:4]."""
    q = model.E.shape[1]
    x_y, x_p = np.zeros((NX, ny)), np.zeros((NX, npar))
    x_p[:, :NX] = np.eye(NX)
    Xy, Xp = np.zeros((N * NX, ny)), np.zeros((N * NX, npar))
    for k in range(N):
        x_y = model.A @ x_y + model.E @ Wy[k * q:(k + 1) * q]
        x_y[:, k] += model.b
        x_p = model.A @ x_p + model.E @ Wp[k * q:(k + 1) * q]
        x_p[:, NX] += model.l
        Xy[k * NX:(k + 1) * NX], Xp[k * NX:(k + 1) * NX] = x_y, x_p
    return Xy, Xp


def build_local_qp(model: LocalModel, *, N: int, q_diag, r: float, theta_max: float, u_max: float,
                   Wy: np.ndarray, Wp: np.ndarray, terminal: str = "zero", S: np.ndarray | None = None,
                   rho: float = 0.0, Cy: np.ndarray | None = None, Cp: np.ndarray | None = None,
                   Cx: np.ndarray | None = None) -> LocalQp:
    """Build the local QP of the module docstring.

    Parameters
    ----------
    model : LocalModel
    N : int
        Horizon.
    q_diag : sequence of 4 floats
    r : float
    theta_max, u_max : float
        The area's bounds.
    Wy, Wp : ndarray
        Stacked exogenous inputs ``w = Wy y + Wp p``; ``y`` has ``Wy.shape[1]`` entries,
        the first N the inputs; ``p`` has ``Wp.shape[1]``, the first 5 ``(x(0), dP_L)``.
    terminal : {"zero", "ellipsoid"}
        ``"zero"``: x(N) = xO; ``"ellipsoid"``: terminal cost with ``S`` and no terminal
        constraint (the ellipsoid itself is handled by the caller).
    rho : float
        Weight of the penalty rows ``Cy y + Cp p + Cx (x(1..N) stacked)``.
    """
    ny, npar = Wy.shape[1], Wp.shape[1]
    Xy, Xp = _predict(model, N, Wy, Wp, ny, npar)
    to_xO = np.zeros((NX, npar))
    to_xO[2:, NX] = 1.0
    # residuals: x(0..N-1) - xO, u - uO, x(N) - xO, penalty rows
    blocks_y, blocks_p, weights = [np.zeros((NX, ny))], [np.eye(NX, npar) - to_xO], []
    weights.append(np.asarray(q_diag, float))
    for k in range(1, N):
        blocks_y.append(Xy[(k - 1) * NX:k * NX])
        blocks_p.append(Xp[(k - 1) * NX:k * NX] - to_xO)
        weights.append(np.asarray(q_diag, float))
    u_y = np.eye(N, ny)
    u_p = np.zeros((N, npar))
    u_p[:, NX] = -1.0
    blocks_y.append(u_y)
    blocks_p.append(u_p)
    weights.append(np.full(N, float(r)))
    Ty, Tp = Xy[-NX:], Xp[-NX:] - to_xO
    Ry, Rp = np.vstack(blocks_y), np.vstack(blocks_p)
    W = np.concatenate(weights)
    H = 2.0 * Ry.T @ (W[:, None] * Ry)
    F = 2.0 * Ry.T @ (W[:, None] * Rp)
    if terminal == "ellipsoid":
        H += 2.0 * Ty.T @ S @ Ty
        F += 2.0 * Ty.T @ S @ Tp
    if rho > 0.0:
        Py, Pp = Cy.copy(), Cp.copy()
        if Cx is not None:
            Py += Cx @ Xy
            Pp += Cx @ Xp
        H += rho * Py.T @ Py
        F += rho * Py.T @ Pp
    H = 0.5 * (H + H.T)
    # inequality rows: inputs (upper, lower), angles at k = 1..N-1 (upper, lower)
    th_y = Xy[0:(N - 1) * NX:NX]
    th_p = Xp[0:(N - 1) * NX:NX]
    Ain = np.vstack((u_y, -u_y, th_y, -th_y))
    b0 = np.concatenate((np.full(2 * N, float(u_max)), np.full(2 * (N - 1), float(theta_max))))
    bth = np.vstack((np.zeros((2 * N, npar)), -th_p, th_p))
    if terminal == "zero":
        Aeq, Eeq = Ty.copy(), -Tp
    else:
        Aeq, Eeq = np.zeros((0, ny)), np.zeros((0, npar))
    return LocalQp(H=H, F=F, Ain=Ain, b0=b0, bth=bth, Aeq=Aeq, Eeq=Eeq, Xy=Xy, Xp=Xp, Ty=Ty, Tp=Tp, N=N)


class LocalSolver:
    """Verified solves of a :class:`LocalQp` at a parameter ``p``.

    Parameters
    ----------
    qp : LocalQp
    tol : float
        Verification tolerance (slacks, multiplier signs, KKT residual bound).
    cache_size : int
        Affine laws kept.

    Attributes
    ----------
    paths : dict of str to int
        How many solves took each path (``"law"``, ``"qp"``, ``"failed"``).
    """

    def __init__(self, qp: LocalQp, tol: float = 1e-8, cache_size: int = 8) -> None:
        self.qp = qp
        self.tol = float(tol)
        self.verified = VerifiedQpSolver(
            ParametricQp.from_one_sided(qp.H, qp.F, qp.Ain, qp.b0, qp.bth, qp.Aeq, qp.Eeq),
            "daqp", cache_size=cache_size, tol=self.tol)
        self.paths = {"law": 0, "qp": 0, "failed": 0}

    def reset(self) -> None:
        """Forget the cached laws and the plugin's warm start (a new solver's behaviour)."""
        self.verified.reset()

    def terminal_value(self, y: np.ndarray, p: np.ndarray, S: np.ndarray) -> float:
        """``(x(N)-xO)' S (x(N)-xO)`` of the plan ``y`` at ``p``."""
        d = self.qp.Ty @ y + self.qp.Tp @ p
        return float(d @ S @ d)

    def solve_ellipsoid(self, p: np.ndarray, S: np.ndarray, level: float):
        """The local QP with the terminal constraint ``(x(N)-xO)'S(x(N)-xO) <= level`` active.

        For a multiplier ``mu >= 0`` the stationary point of the cost plus
        ``mu ((x(N)-xO)'S(x(N)-xO) - level)`` (no other active row) is one linear solve;
        its terminal value decreases in ``mu``, so ``mu`` is found by bracketing and
        bisection. Accepted only when the terminal value equals the level to ``tol``, every
        other row has slack >= -tol and the stationarity residual is <= tol (relative);
        a point with another active row is refused (``ok`` False).
        """
        qp = self.qp
        if qp.Aeq.shape[0]:
            return False, None, np.inf
        TS = qp.Ty.T @ S
        M2, g0, m0 = 2.0 * TS @ qp.Ty, qp.F @ p, 2.0 * TS @ (qp.Tp @ p)

        def point(mu):
            return np.linalg.solve(qp.H + mu * M2, -(g0 + mu * m0))

        def excess(mu):
            return self.terminal_value(point(mu), p, S) - level

        lo, hi = 0.0, 1.0
        for _ in range(80):
            if excess(hi) <= 0.0:
                break
            lo, hi = hi, 2.0 * hi
        else:
            return False, None, np.inf
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if excess(mid) > 0.0:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-14 * hi:
                break
        mu, y = hi, point(hi)
        stat = qp.H @ y + g0 + mu * (M2 @ y + m0)
        slack = qp.b0 + qp.bth @ p - qp.Ain @ y
        worst = max(np.abs(stat).max() / max(1.0, np.abs(g0).max()), -slack.min(initial=0.0),
                    abs(self.terminal_value(y, p, S) - level) / max(level, 1e-300))
        if worst <= self.tol:
            self.paths["ellipsoid"] = self.paths.get("ellipsoid", 0) + 1
            return True, y, worst
        self.paths["failed"] += 1
        return False, None, worst

    def solve_terminal(self, p: np.ndarray, S: np.ndarray | None, level: float):
        """:meth:`solve`, then, with a terminal weight ``S``, :meth:`solve_ellipsoid` when the
        plan ends outside ``{(x(N)-xO)'S(x(N)-xO) <= level}``."""
        ok, y, worst = self.solve(p)
        if ok and S is not None and self.terminal_value(y, p, S) > level:
            ok, y, worst = self.solve_ellipsoid(p, S, level)
        return ok, y, worst

    def solve(self, p: np.ndarray) -> tuple[bool, np.ndarray | None, float]:
        """Return ``(ok, y, worst verified residual)``; ``y`` is None when not ok.

        The solve is :class:`pnsmpc.qp.verified.VerifiedQpSolver`'s: cached affine laws, then
        DAQP, polishing and KKT verification; only a verified answer is returned.
        """
        sol = self.verified.solve(p)
        if not sol.found:
            self.paths["failed"] += 1
            return False, None, np.inf
        self.paths["law" if sol.path == "active_set_map" else "qp"] += 1
        return True, sol.z, sol.kkt
