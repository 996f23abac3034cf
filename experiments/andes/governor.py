"""Governor-turbine equivalents: each model's linear response and the benchmark's cascade fitted to an area.

The benchmark represents an area's governors and turbines by one cascade
``dPm = 1 / ((1 + s Tg)(1 + s Tt)) (u - domega / R)``. The ANDES models linearized about
the power flow (limits and rate limits inactive; ANDES model docs) have the speed-to-power
responses ``dPm_k = -(1/R_k) G_k(s) domega`` with ``G_k(0) = 1``:

* TGOV1, TGOV1N: ``G = (1 + s T2) / ((1 + s T1)(1 + s T3))`` (valve lag, reheat lead-lag);
* IEEEG1: ``G = (1 + s T2) / (1 + s T1) * 1 / (1 + s T3) * sum_n K_n prod_{m=4..n} 1 / (1 + s T_m)``
  (speed lead-lag, valve servo, the turbine stages ``T4..T7`` with the normalized fractions
  ``K1..K8``, high- and low-pressure outputs together).

A cascade of two lags has no zero and cannot follow a reheat lead-lag exactly (a
fraction ``T2/T3`` of its response is immediate). :func:`fit_cascade` chooses ``Tg`` and
``Tt`` so that the isolated area's frequency response to a load step,
``2 H domega' = -(sum_k (1/R_k) G_k) domega - D domega - dP_L``, is reproduced best: the
RMS difference over ``FIT_HORIZON`` relative to the peak deviation is minimized
(Nelder-Mead on the logarithms, from the valve time constant and the first moment
``Tg + Tt = -G'(0)``, the mean delay of the step response). The target is the area's
system frequency response in the sense of Anderson & Mirheydar (a low-order model of
the average frequency that keeps the reheat lead-lag; IEEE Trans. Power Systems 5(3),
1990); the benchmark's cascade has no zero, hence the fit, whose residual is reported
(:attr:`CascadeFit.residual`). The cascade is symmetric in ``Tg``
and ``Tt``; the fit keeps the roles of its starting point. Both are at least
``MIN_TIME_CONSTANT``: for reheat units the fit drives one of them to that floor (the
fastest response the cascade can give to the immediate share).

Matching the first moment alone (``Tt = T3 - T2`` for TGOV1) or fixing ``Tg`` to the
valve and fitting ``Tt`` leaves the reduced area much less damped: on Kundur the
fidelity of :mod:`experiments.andes.fidelity` (1 % step in area 1, worst area) is 0.47 and
0.57 against 0.19 with the fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.optimize as so
import scipy.signal as sig

__all__ = ["FIT_HORIZON", "FIT_STEP", "MIN_TIME_CONSTANT", "CascadeFit", "fit_cascade", "ieeeg1_response",
           "primary_response", "tgov1_response"]

FIT_HORIZON = 30.0
FIT_STEP = 0.05
MIN_TIME_CONSTANT = 0.05

Polynomial = tuple[float, ...]


def _lag(T: float) -> np.ndarray:
    return np.array([T, 1.0])


def tgov1_response(T1: float, T2: float, T3: float) -> tuple[Polynomial, Polynomial]:
    """``(num, den)`` of TGOV1's (and TGOV1N's) ``G(s)``, coefficients in descending powers."""
    return tuple(_lag(T2)), tuple(np.polymul(_lag(T1), _lag(T3)))


def ieeeg1_response(T: dict[str, float], K: np.ndarray) -> tuple[Polynomial, Polynomial]:
    """``(num, den)`` of IEEEG1's ``G(s)``.

    Parameters
    ----------
    T : dict
        ``T1`` ... ``T7`` [s].
    K : ndarray, shape (8,)
        ``K1`` ... ``K8`` (normalized here to sum 1).
    """
    stage = np.asarray(K, float).reshape(4, 2).sum(axis=1) / np.sum(K)
    lags = [_lag(T[f"T{m}"]) for m in range(4, 8)]
    den_turbine = np.polymul(np.polymul(lags[0], lags[1]), np.polymul(lags[2], lags[3]))
    num_turbine = np.zeros(1)
    for n in range(4):
        rest = np.ones(1)
        for m in range(n + 1, 4):
            rest = np.polymul(rest, lags[m])
        num_turbine = np.polyadd(num_turbine, stage[n] * rest)
    num = np.polymul(_lag(T["T2"]), num_turbine)
    den = np.polymul(np.polymul(_lag(T["T1"]), _lag(T["T3"])), den_turbine)
    return tuple(num), tuple(den)


def _state_space(num: Polynomial, den: Polynomial):
    num, den = np.trim_zeros(np.asarray(num, float), "f"), np.trim_zeros(np.asarray(den, float), "f")
    if len(den) == 1:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[0]]])
    return sig.tf2ss(num, den)


def primary_response(H: float, D: float, gains, responses, horizon: float = FIT_HORIZON,
                     step: float = FIT_STEP) -> np.ndarray:
    """Frequency deviation of an isolated area after a unit load step [p.u.], at ``step, 2 step, ...``.

    ``2 H domega' = sum_k gains[k] y_k - D domega - 1`` with ``y_k = G_k (-domega)``.

    Parameters
    ----------
    H, D : float
        Inertia [s] and damping [p.u.] of the area.
    gains : sequence of float
        ``1/R_k``.
    responses : sequence of (num, den)
        ``G_k(s)``.
    horizon, step : float
        Length and spacing of the samples [s].
    """
    blocks = [_state_space(*r) for r in responses]
    n = 1 + sum(b[0].shape[0] for b in blocks)
    A = np.zeros((n, n))
    b_load = np.zeros(n)
    b_load[0] = -1 / (2 * H)
    A[0, 0] = -D / (2 * H)
    row = 1
    for g, (a, b, c, d) in zip(gains, blocks):
        k = a.shape[0]
        A[row:row + k, row:row + k] = a
        A[row:row + k, 0] = -b[:, 0]
        A[0, row:row + k] += g * c[0] / (2 * H)
        A[0, 0] -= g * d[0, 0] / (2 * H)
        row += k
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A, b_load
    phi = sla.expm(aug * step)
    Ad, bd = phi[:n, :n], phi[:n, n]
    x = np.zeros(n)
    out = np.empty(round(horizon / step))
    for k in range(len(out)):
        x = Ad @ x + bd
        out[k] = x[0]
    return out


@dataclass(frozen=True)
class CascadeFit:
    """The benchmark cascade fitted to an area.

    Attributes
    ----------
    Tg, Tt : float
        Governor and turbine time constants [s].
    residual : float
        RMS difference of the two primary responses over ``FIT_HORIZON``, relative to
        the peak deviation of the area's own one.
    start : tuple of float
        ``(Tg, Tt)`` the fit started from (the first-moment split).
    """

    Tg: float
    Tt: float
    residual: float
    start: tuple[float, float]


def _first_moment(num: Polynomial, den: Polynomial) -> float:
    """``-G'(0)`` of ``G = num / den`` with ``G(0) = 1``: the mean delay of its step response."""
    return float(den[-2] / den[-1] - num[-2] / num[-1]) if len(num) > 1 else float(den[-2] / den[-1])


def fit_cascade(H: float, D: float, gains, responses, valves) -> CascadeFit:
    """Fit ``(Tg, Tt)`` of the benchmark cascade to an area's primary response (module docstring).

    Parameters
    ----------
    H, D : float
        Inertia [s] and damping [p.u.].
    gains : sequence of float
        ``1/R_k`` of the governors.
    responses : sequence of (num, den)
        Their ``G_k(s)``.
    valves : sequence of float
        Their valve time constants [s] (TGOV1 ``T1``, IEEEG1 ``T3``). The fit starts from
        ``Tg`` = their gain-weighted mean and ``Tt`` = the gain-weighted mean first moment
        less that (both at least ``MIN_TIME_CONSTANT``).
    """
    gains = np.asarray(gains, float)
    total = gains.sum()
    valve = float(gains @ np.asarray(valves, float) / total)
    moment = float(gains @ np.array([_first_moment(*r) for r in responses]) / total)
    start = (max(valve, MIN_TIME_CONSTANT), max(moment - valve, MIN_TIME_CONSTANT))
    target = primary_response(H, D, gains, responses)
    scale = np.max(np.abs(target))

    def times(p: np.ndarray) -> np.ndarray:
        return np.maximum(np.exp(p), MIN_TIME_CONSTANT)

    def misfit(p: np.ndarray) -> float:
        Tg, Tt = times(p)
        cascade = (1.0,), tuple(np.polymul(_lag(Tg), _lag(Tt)))
        return float(np.sqrt(np.mean((primary_response(H, D, [total], [cascade]) - target) ** 2)) / scale)

    best = so.minimize(misfit, np.log(start), method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-7})
    Tg, Tt = times(best.x)
    return CascadeFit(Tg=float(Tg), Tt=float(Tt), residual=float(best.fun), start=start)
