"""A plant that is not the model: nonlinear ties, generation rate limits, governor deadbands.

The imperfections are the network's :class:`~pnsmpc.network.plant_options.PlantOptions`
(``[plant]`` in a network file). The plant's right-hand side is the model's
``f(x, u, dP_L)`` (:func:`pnsmpc.model.continuous.network_rhs`, paper eq. 1-2) plus one
deviation per imperfection, for area i with neighbours j:

* nonlinear coupling, tie power ``P_ij sin(dtheta_i - dtheta_j)`` (Saadat, *Power System
  Analysis*, ch. 12.8; ``P_ij`` is the synchronizing coefficient at a zero operating angle)::

      e_domega_i = sum_j P_ij ((dtheta_i - dtheta_j) - sin(dtheta_i - dtheta_j)) / (2 H_i)

* generation rate constraint ``|dPm_i'| <= r_i`` on the turbine output (Saadat ch. 12.9;
  Kundur, *Power System Stability and Control*, ch. 11.1)::

      dPm_i' = clip(s_i, -r_i, r_i),   s_i = (dPv_i - dPm_i) / Tt_i

* governor deadband of half-width ``d_i`` on the speed signal (Saadat ch. 12.9; Kundur
  ch. 11.1)::

      dPv_i' = (u_i - dPv_i - db(domega_i) / R_i) / Tg_i,   db(w) = sign(w) max(|w| - d_i, 0)

Integration. The right-hand side is continuous but not smooth on the surfaces
``|s_i| = r_i`` and ``|domega_i| = d_i``: each of these *bands* ``|v| <= w`` has a mode
``k in {-1, 0, 1}`` (below, inside, above), and in a fixed mode the right-hand side is
smooth (``clip(s) = k r - k^2 s + s``, ``db(w) = k^2 w - k d``). Over a sample, with ``u``
and ``dP_L`` held, the plant integrates the field of the current modes with CasADi
``cvodes`` (absolute and relative tolerance ``tol``) and watches each band's margins
(``w - v`` and ``w + v`` inside, ``k v - w`` outside) at output times at most
:data:`GRID_SPACING` apart. A margin that turns negative, or whose cubic Hermite
interpolant (values and time derivatives at the output times) dips below zero between two
of them, marks a switching instant. It is located by a safeguarded Newton iteration on the
margin of fresh integrations from the output time before it (started at the interpolant's
zero), the state is taken there, the band takes the mode its motion points to, and the
integration restarts. Every smooth piece is thus integrated without a kink inside. As the
right-hand side is continuous, an instant off by ``dt`` perturbs the state by
``O(dt^2)`` only. A graze (a margin that dips below zero and back between two output
times) is found down to a depth of about 1e-10; a shallower one is not seen and perturbs
the state by far less than the integration tolerance (3e-13 for a 1e-11 graze of a
deadband). The state is the only memory: the modes at the start of a sample follow from
it (and, on a surface, from the direction of motion).

Accuracy: one sample agrees with an independent integration (scipy's DOP853 with event
location, ``rtol = 1e-13``) to about 1e-11 with ``tol = 1e-12``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import scipy.sparse as sp

from pnsmpc.errors import PlantError
from pnsmpc.model.continuous import ContinuousModel
from pnsmpc.network.layout import OMEGA, PM, PV, STATES_PER_AREA, THETA
from pnsmpc.network.network import Network
from pnsmpc.network.plant_options import PlantOptions

__all__ = ["GRID_SPACING", "MAX_SWITCHES", "NonidealPlant", "nonideal_name"]

GRID_SPACING = 0.02
"""Largest time [s] between two output times at which the switching margins are checked."""

MAX_SWITCHES = 1000
"""Most mode switches within one sample before the plant gives up (a trajectory along a switching surface)."""

_MARGIN_TOL = 1e-11
"""Margins within this of zero are on their surface: a band there takes the mode its motion points to,
and a margin is crossed only below ``-_MARGIN_TOL`` (the integrator's round-off is not a crossing)."""

_ROOT_ITERATIONS = 8
"""Most Newton steps locating one switching instant (each one integration)."""


class NonidealPlant:
    """The network's plant with the imperfections of ``model.network.plant`` (module docstring).

    A sampled map ``x(k+1) = step(x(k), u, dP_L)`` like :class:`pnsmpc.model.plant.ExactPlant`.

    Parameters
    ----------
    model : ContinuousModel
        The linear model; its network's ``plant`` options are the imperfections.
    Ts : float
        Sampling time [s].
    tol : float
        Absolute and relative tolerance of ``cvodes`` (Adams method).

    Attributes
    ----------
    name : str
        ``"nonideal(<options>)"``, e.g. ``"nonideal(coupling=nonlinear, rate_limit=0.0017)"``.
    switches : int
        Mode switches located so far (all samples).
    """

    def __init__(self, model: ContinuousModel, Ts: float = 1.0, tol: float = 1e-12) -> None:
        net = model.network
        self.name = nonideal_name(net.plant)
        self.Ts = Ts
        self.switches = 0
        self._m = net.n_areas
        self._bands = _Bands(net)
        x = ca.SX.sym("x", net.n_states)
        p = ca.SX.sym("p", 4 * self._m + 1)  # u, dP_L, rate-limit modes, deadband modes, duration
        f = _plant_rhs(model, x, p)
        opts = {"abstol": tol, "reltol": tol, "linear_multistep_method": "adams"}
        dae = {"x": x, "p": p, "ode": p[-1] * f}  # time scaled to [0, 1]: one integrator for every duration
        self._grid = np.arange(1, _grid_points(Ts) + 1) / _grid_points(Ts)
        self._flow_grid = ca.integrator("nonideal_grid", "cvodes", dae, 0.0, self._grid.tolist(), opts)
        self._flow_to = ca.integrator("nonideal", "cvodes", dae, 0.0, 1.0, opts)
        self._rhs = ca.Function("nonideal_rhs", [x, p], [f])
        self._rhs_grid = self._rhs.map(len(self._grid) + 1)

    def step(self, x: np.ndarray, u: np.ndarray, load: np.ndarray) -> np.ndarray:
        """State one sample later, ``u`` and ``load`` held.

        Raises
        ------
        PlantError
            When ``cvodes`` fails or the trajectory stays on a switching surface (more than
            :data:`MAX_SWITCHES` switches, or a switch that changes no mode); ``time`` is
            counted from the start of the sample.
        """
        fixed, x, t = np.concatenate([u, load]), np.asarray(x, dtype=float), 0.0
        modes = self._modes(fixed, x)
        for _ in range(MAX_SWITCHES + 1):
            seg = _Segment(self, fixed, x, modes, t)
            crossing = seg.first_crossing()
            if crossing is None:
                return seg.end
            tau, x, band = crossing
            t += tau
            before, modes = modes, self._modes(fixed, x, modes, band)
            if np.array_equal(before, modes):
                break
            self.switches += 1
        raise PlantError(t, "the trajectory stays on a switching surface of the rate limits and deadbands "
                         f"(a switch that changes no mode, or more than {MAX_SWITCHES} in one sample)")

    def params(self, fixed: np.ndarray, modes: np.ndarray, duration: float) -> np.ndarray:
        """The integrators' parameters: ``u``, ``dP_L``, the areas' modes and the duration [s]."""
        return np.concatenate([fixed, self._bands.parameters(modes, self._m), [duration]])

    def derivative(self, fixed: np.ndarray, modes: np.ndarray, X: np.ndarray) -> np.ndarray:
        """``x'`` in these modes at a state ``X`` (shape ``(1, n)``) or at a segment's output times
        (shape ``(1 + len(grid), n)``: one state per row)."""
        rhs = self._rhs if len(X) == 1 else self._rhs_grid
        return np.array(rhs(X.T, self.params(fixed, modes, 1.0))).T

    def integrate(self, F: ca.Function, x0: np.ndarray, p: np.ndarray, t: float) -> np.ndarray:
        """``F(x0, p)`` as an array; a cvodes failure as a :class:`PlantError` at time ``t``."""
        try:
            return np.array(F(x0=x0, p=p)["xf"])
        except RuntimeError as exc:
            raise PlantError(t, f"cvodes failed ({exc})") from exc

    def _modes(self, fixed: np.ndarray, x: np.ndarray, previous: np.ndarray | None = None,
               crossed: int | None = None) -> np.ndarray:
        """The bands' modes at ``x``. A band on its surface (within :data:`_MARGIN_TOL`, or the band
        ``crossed`` just now) takes the side its motion points to, in the field of the ``previous``
        modes (every mode's field is the same there, up to the margin)."""
        bands = self._bands
        v = bands.values(x)
        modes = np.where(np.abs(v) > bands.w, np.sign(v), 0.0)
        near = np.abs(np.abs(v) - bands.w) <= _MARGIN_TOL
        if crossed is not None:
            near[crossed] = True
        if near.any():
            dv = bands.values(self.derivative(fixed, modes if previous is None else previous, x[None, :])[0])
            modes = np.where(near, np.where(v * dv > 0, np.sign(v), 0.0), modes)
        return modes


class _Segment:
    """The integration of one sample from ``t0`` [s] on, in fixed modes, until its first switch."""

    def __init__(self, plant: NonidealPlant, fixed: np.ndarray, x0: np.ndarray, modes: np.ndarray,
                 t0: float) -> None:
        self.plant, self.fixed, self.modes, self.t0 = plant, fixed, modes, t0
        self.taus = (plant.Ts - t0) * np.concatenate([[0.0], plant._grid])
        self.X = np.vstack([x0, plant.integrate(plant._flow_grid, x0, plant.params(fixed, modes, plant.Ts - t0),
                                                t0).T])

    @property
    def end(self) -> np.ndarray:
        return self.X[-1]

    def first_crossing(self) -> tuple[float, np.ndarray, int] | None:
        """The segment's earliest switch ``(tau, x, band)``, ``tau`` from ``t0``; None if it has none."""
        bands = self.plant._bands
        if not bands.n:
            return None
        g = bands.margins(self.X, self.modes)
        dg = bands.margins(self.plant.derivative(self.fixed, self.modes, self.X), self.modes, rate=True)
        dt = np.diff(self.taus)[:, None]
        dip, s_dip = _hermite_min(g[:-1], dg[:-1], g[1:], dg[1:], dt)
        suspect = (g[1:] < -_MARGIN_TOL) | ((dip < -_MARGIN_TOL) & (s_dip > 0))
        for i in np.flatnonzero(suspect.any(axis=1)):
            found = [(root, c // 2) for c in np.flatnonzero(suspect[i])
                     if (root := self._root(i, c, g[i : i + 2, c], dg[i : i + 2, c], dt[i, 0], s_dip[i, c]))]
            if found:
                (tau, x), band = min(found, key=lambda r: r[0][0])
                return self.taus[i] + tau, x, band
        return None

    def _margin(self, i: int, tau: float, c: int) -> tuple[np.ndarray, float, float]:
        """The state ``tau`` after output time ``i``, margin ``c`` there and its time derivative."""
        plant, bands = self.plant, self.plant._bands
        x = plant.integrate(plant._flow_to, self.X[i], plant.params(self.fixed, self.modes, tau),
                            self.t0 + self.taus[i]).ravel()
        rate = bands.margins(plant.derivative(self.fixed, self.modes, x[None, :]), self.modes, rate=True)[0, c]
        return x, bands.margins(x[None, :], self.modes)[0, c], rate

    def _root(self, i: int, c: int, g, dg, dt: float, s_dip: float) -> tuple[float, np.ndarray] | None:
        """The first zero ``(tau, x)`` of margin ``c`` within ``dt`` after output time ``i``, or None.

        Safeguarded Newton (bisection when a step leaves the bracket) from the first zero of
        the margin's cubic Hermite interpolant, until the margin is within a tenth of
        :data:`_MARGIN_TOL` of zero (at most :data:`_ROOT_ITERATIONS` steps: the closest).
        """
        lo, hi = 0.0, dt
        if g[1] >= -_MARGIN_TOL:  # a dip of the interpolant between the output times: is it in the solution?
            hi = s_dip * dt
            if self._margin(i, hi, c)[1] >= -_MARGIN_TOL:
                return None
        tau, best = _hermite_first_zero(g, dg, dt, hi), None
        for _ in range(_ROOT_ITERATIONS):
            x, m, rate = self._margin(i, tau, c)
            if best is None or abs(m) < abs(best[2]):
                best = (tau, x, m)
            if abs(m) <= 0.1 * _MARGIN_TOL:
                break
            lo, hi = (tau, hi) if m > 0 else (lo, tau)
            newton = tau - m / rate if rate else math.nan
            tau = newton if lo < newton < hi else 0.5 * (lo + hi)
        return best[0], best[1]


def nonideal_name(options: PlantOptions) -> str:
    """The recorded name of the plant with these options, ``"nonideal(<options.describe()>)"``."""
    return f"nonideal({options.describe()})"


def _grid_points(Ts: float) -> int:
    return max(1, math.ceil(Ts / GRID_SPACING))


def _hermite_coefficients(g, dg, dt):
    """``(a, b, m0, g0)`` of the cubic ``a s^3 + b s^2 + m0 s + g0``, ``s in [0, 1]``, with values
    ``g0, g1`` and time derivatives ``d0, d1`` at the ends of an interval of ``dt`` seconds."""
    (g0, g1), (d0, d1) = g, dg
    m0, m1 = d0 * dt, d1 * dt
    return 2 * g0 + m0 - 2 * g1 + m1, -3 * g0 - 2 * m0 + 3 * g1 - m1, m0, g0


def _hermite_min(g0, d0, g1, d1, dt):
    """Minimum over ``s in [0, 1]`` of the cubic Hermite interpolant of each margin, and its ``s`` (elementwise)."""
    a, b, m0, _ = _hermite_coefficients((g0, g1), (d0, d1), dt)
    best, where = np.minimum(g0, g1), np.where(g0 <= g1, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.maximum(b * b - 3 * a * m0, 0.0))
        # the critical points of the cubic (a = 0: of the quadratic); extra points do not lower the minimum
        for s in ((-b + disc) / (3 * a), (-b - disc) / (3 * a), -m0 / (2 * b)):
            s = np.where((s > 0) & (s < 1), s, np.nan)
            val = np.nan_to_num(((a * s + b) * s + m0) * s + g0, nan=np.inf)
            best, where = np.where(val < best, val, best), np.where(val < best, s, where)
    return best, where


def _hermite_first_zero(g, dg, dt: float, hi: float, samples: int = 64) -> float:
    """Where one margin's cubic Hermite interpolant first turns negative in ``[0, hi]`` [s] (its start
    counted as non-negative), by linear interpolation between ``samples`` points; ``hi`` if it does not."""
    a, b, m0, g0 = _hermite_coefficients(g, dg, dt)
    s = np.linspace(0.0, hi / dt, samples + 1)
    p = ((a * s + b) * s + m0) * s + g0
    p[0] = max(p[0], 0.0)
    below = np.flatnonzero((p[1:] < 0) & (p[:-1] >= 0))
    if not below.size:
        return hi
    k = below[0]
    return float((s[k] + (s[k + 1] - s[k]) * p[k] / (p[k] - p[k + 1])) * dt)


def _plant_rhs(model: ContinuousModel, x: ca.SX, p: ca.SX) -> ca.SX:
    """The model's right-hand side plus the imperfections' deviations, in the modes of ``p``."""
    net, M = model.network, model.n_areas
    u, load, k_rate, k_dead = p[:M], p[M : 2 * M], p[2 * M : 3 * M], p[3 * M : 4 * M]
    omega, pm, pv = x[OMEGA::STATES_PER_AREA], x[PM::STATES_PER_AREA], x[PV::STATES_PER_AREA]
    H, R, Tt, Tg = (np.array([getattr(a, k) for a in net.areas]) for k in ("H", "R", "Tt", "Tg"))
    r, d = net.plant.rate_limits(net), net.plant.deadbands(net)
    s = (pv - pm) / Tt
    e_omega = _coupling_deviation(net, x) / (2 * H) if net.plant.coupling == "nonlinear" else ca.SX.zeros(M)
    e_pm = k_rate * np.where(np.isfinite(r), r, 0.0) - k_rate**2 * s
    e_pv = ((1 - k_dead**2) * omega + k_dead * d) / (R * Tg)
    e = ca.vec(ca.horzcat(ca.SX.zeros(M), e_omega, e_pm, e_pv).T)  # area after area, layout order
    return model.rhs(x, u, load) + e


def _coupling_deviation(net: Network, x: ca.SX) -> ca.SX:
    """``sum_j P_ij ((theta_i - theta_j) - sin(theta_i - theta_j))`` of every area i."""
    ties = net.tie_indices()
    if not ties:
        return ca.SX.zeros(net.n_areas)
    i, j, P = (np.array(c) for c in zip(*ties))
    theta = x[THETA::STATES_PER_AREA]
    delta = theta[i.tolist()] - theta[j.tolist()]
    flow = P * (delta - ca.sin(delta))
    ties_ = np.arange(len(P))
    E = sp.csc_matrix((np.r_[np.ones(len(P)), -np.ones(len(P))], (np.r_[i, j], np.r_[ties_, ties_])),
                      shape=(net.n_areas, len(P)))  # +1 at area i, -1 at area j of each tie
    return ca.mtimes(ca.DM(E), flow)


class _Bands:
    """The switching bands ``|v_b| <= w_b`` of a network: rate limits, then deadbands.

    ``v_b = a_b x[i_b] + c_b x[j_b]``: ``(dPv - dPm) / Tt`` of a rate-limited area, ``domega``
    of an area with a deadband. A band's mode is ``k in {-1, 0, 1}``; its two margins
    (``c = 2 b`` and ``2 b + 1``) are ``(w - v, w + v)`` inside and ``(k v - w, k v - w)``
    outside, non-negative in its mode.
    """

    def __init__(self, net: Network) -> None:
        r, d = net.plant.rate_limits(net), net.plant.deadbands(net)
        rate, dead = np.flatnonzero(np.isfinite(r)), np.flatnonzero(d > 0)
        inv_Tt = 1 / np.array([a.Tt for a in net.areas])[rate]
        self._i = np.concatenate([STATES_PER_AREA * rate + PV, STATES_PER_AREA * dead + OMEGA])
        self._j = np.concatenate([STATES_PER_AREA * rate + PM, STATES_PER_AREA * dead + OMEGA])
        self._a = np.concatenate([inv_Tt, np.ones(len(dead))])
        self._c = np.concatenate([-inv_Tt, np.zeros(len(dead))])
        self.w = np.concatenate([r[rate], d[dead]])
        self.area = np.concatenate([rate, dead])
        self.is_rate = np.arange(len(self.w)) < len(rate)
        self.n = len(self.w)

    def values(self, X: np.ndarray) -> np.ndarray:
        """``v`` of each band for the states (or state derivatives) ``X``, one per row."""
        return X[..., self._i] * self._a + X[..., self._j] * self._c

    def parameters(self, modes: np.ndarray, M: int) -> np.ndarray:
        """The rate-limit and deadband modes of every area (0 and 1 where an area has none: no deviation)."""
        k_rate, k_dead = np.zeros(M), np.ones(M)
        k_rate[self.area[self.is_rate]] = modes[self.is_rate]
        k_dead[self.area[~self.is_rate]] = modes[~self.is_rate]
        return np.concatenate([k_rate, k_dead])

    def margins(self, X: np.ndarray, modes: np.ndarray, rate: bool = False) -> np.ndarray:
        """Margins of the states ``X`` (one per row), shape ``(len(X), 2 n)``; with ``rate``, their time
        derivatives given the state derivatives ``X``."""
        v = self.values(X)
        inside = modes == 0
        w = 0.0 if rate else self.w
        lo, hi = np.where(inside, w - v, modes * v - w), np.where(inside, w + v, modes * v - w)
        return np.stack([lo, hi], axis=-1).reshape(len(X), -1)

