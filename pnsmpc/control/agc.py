"""The conventional baseline: integral (PI) automatic generation control on the area control error.

What grid operators run (Saadat, *Power System Analysis*, sections 12.6-12.8; Kundur, *Power
System Stability and Control*, section 11.1.6): each area measures its net tie-line export
and its frequency deviation, forms its area control error ::

    ACE_i = dP_tie,i + B_i domega_i,      dP_tie,i = sum_j P_ij (dtheta_i - dtheta_j),

and moves its generation reference against it, integral (plus optional proportional) action::

    u_i(k) = I_i(k) - Kp_i ACE_i(k),      I_i(k+1) = clip(I_i(k) - Ts / T_i ACE_i(k), -u_max_i, u_max_i).

The integrator is clipped to the input bound (anti-windup by conditional integration) and so
is ``u``. No area needs another area's data or the load: the scheme is decentralized and
offset-free by construction (at rest ACE_i = 0, i.e. domega = 0 and every tie at schedule).

Tuning rule (the defaults). The frequency bias is the area's frequency response
characteristic, ``B_i = beta_i = 1 / R_i + D_i``. With it, in the quasi-steady state of
primary control (frequency common to the interconnection, tie flows settled), area i's
power balance ``u_i - dP_L,i - beta_i domega = dP_tie,i`` gives ``ACE_i = u_i - dP_L,i``:
each area's integral loop is decoupled from the others' and ``u_i`` approaches ``dP_L,i``
with time constant ``T_i``. The rule keeps that loop slower than the primary response it
relies on: ``T_i = max(10 Ts, 5 (Tg_i + Tt_i + 2 H_i / beta_i))`` (governor, turbine and
the area's frequency-response time ``2 H / beta``), and no proportional action.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pnsmpc.control.protocol import ControllerSpec, ControlStep
from pnsmpc.errors import ControllerConfigError, ModelError
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.network.layout import OMEGA, STATES_PER_AREA, THETA
from pnsmpc.network.network import Network

__all__ = ["AgcController", "AgcOptions", "agc_time_constants", "frequency_bias"]


@dataclass(frozen=True)
class AgcOptions:
    """Settings of :class:`AgcController`.

    Attributes
    ----------
    time_constant : float or None
        The integral time ``T_i`` [s] of every area; None: the tuning rule of the module
        docstring, area by area.
    proportional : float
        Proportional gain ``Kp`` on ACE (p.u. of input per p.u. of ACE); 0 is pure integral.
    """

    time_constant: float | None = None
    proportional: float = 0.0

    def __post_init__(self) -> None:
        T = self.time_constant
        if T is not None and not (isinstance(T, (int, float)) and np.isfinite(T) and T > 0):
            raise ControllerConfigError(f"options.time_constant: expected a finite number > 0 or None, found {T!r}")
        kp = self.proportional
        if not (isinstance(kp, (int, float)) and np.isfinite(kp) and kp >= 0):
            raise ControllerConfigError(f"options.proportional: expected a finite number >= 0, found {kp!r}")


def frequency_bias(network: Network) -> np.ndarray:
    """``B_i = 1 / R_i + D_i`` of every area (p.u. power per p.u. speed)."""
    return np.array([1.0 / a.R + a.D for a in network.areas])


def agc_time_constants(network: Network) -> np.ndarray:
    """The rule's integral times ``T_i = max(10 Ts, 5 (Tg_i + Tt_i + 2 H_i / B_i))`` [s]."""
    beta = frequency_bias(network)
    slow = np.array([a.Tg + a.Tt + 2.0 * a.H / b for a, b in zip(network.areas, beta)])
    return np.maximum(10.0 * network.Ts, 5.0 * slow)


class AgcController:
    """Decentralized integral AGC on the area control error (module docstring).

    Parameters
    ----------
    network : Network
        Areas (R, D, H, Tt, Tg, u_max) and tie-lines (P_ij) of the network.
    model : DiscreteModel
        Recorded in :attr:`spec` (the law does not predict).
    options : AgcOptions, optional

    Attributes
    ----------
    spec : ControllerSpec
        ``kind = "agc"``, ``mpc = "zero"`` (no terminal ingredients), design scope
        ``"own model"``.
    bias, time_constants : ndarray, shape (M,)
        ``B_i`` and ``T_i``.
    """

    def __init__(self, network: Network, model: DiscreteModel, options: AgcOptions | None = None) -> None:
        self.options = AgcOptions() if options is None else options
        M = network.n_areas
        self.bias = frequency_bias(network)
        T = self.options.time_constant
        self.time_constants = agc_time_constants(network) if T is None else np.full(M, float(T))
        self.u_max = network.u_max.astype(float)
        self._gain = network.Ts / self.time_constants
        self._ties = np.zeros((M, M))  # dP_tie = ties @ theta
        for i, j, P in network.tie_indices():
            self._ties[i, i] += P
            self._ties[j, j] += P
            self._ties[i, j] -= P
            self._ties[j, i] -= P
        self._n = network.n_states
        s = network.mpc
        self.spec = ControllerSpec(kind="agc", mpc="zero", model=model, N=int(s.N), Q=tuple(float(q) for q in s.Q),
                                   R=float(s.R), guarantee="none (a linear feedback law, offset-free at rest)",
                                   design_scope="own model")
        self.reset()

    def reset(self) -> None:
        """Zero the integrators."""
        self.integral = np.zeros(len(self.u_max))

    def area_control_error(self, x: np.ndarray) -> np.ndarray:
        """``ACE_i = dP_tie,i + B_i domega_i`` from the measured state, shape (M,)."""
        theta, omega = x[THETA::STATES_PER_AREA], x[OMEGA::STATES_PER_AREA]
        return self._ties @ theta + self.bias * omega

    def step(self, x: np.ndarray, load: np.ndarray) -> ControlStep:
        """One sample of every area's law; ``load`` is not used (the law needs only ACE)."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float)
        if x.shape != (self._n,) or not np.all(np.isfinite(x)):
            raise ModelError(f"x has shape {x.shape} but should be ({self._n},), finite")
        ace = self.area_control_error(x)
        u = np.clip(self.integral - self.options.proportional * ace, -self.u_max, self.u_max)
        self.integral = np.clip(self.integral - self._gain * ace, -self.u_max, self.u_max)
        return ControlStep(u=u, status="feedback", solve_time=time.perf_counter() - t0, path="agc",
                           extras={"ace": ace})
