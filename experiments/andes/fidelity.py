"""Fidelity of a reduction: its linear model against ANDES after a small load step, primary control only.

A load step ``dP`` in one area is held from t = 0 with ``u = 0``. ANDES
(:class:`~experiments.andes.plant.AndesPlant`, advanced every ``dt``) and the reduced
network's exact zero-order-hold model (:func:`pnsmpc.discretize`, scheme ``"D"``, the same
``dt``) give each area's frequency deviation at ``dt, 2 dt, ..., tf``; ANDES's is the
area's centre-of-inertia speed. The fidelity of area i is

    rms_i = sqrt(mean_k (f_lin,i(k) - f_andes,i(k))^2) / max_k |f_andes,i(k)|,

the RMS error relative to ANDES's peak deviation; ``worst`` is the largest over the areas.
The same measure of the whole system's centre of inertia (the areas' frequencies weighted
by their ``H``), ``system_rms``, leaves the swings of the areas against each other out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from experiments.andes.plant import DEFAULT_STEP, AndesPlant
from experiments.andes.reduce import Reduction
from pnsmpc.errors import ModelError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import discretize

__all__ = ["DEFAULT_DT", "DEFAULT_STEP_SHARE", "DEFAULT_TF", "Fidelity", "fidelity", "load_step"]

DEFAULT_TF = 30.0
DEFAULT_DT = 0.125
DEFAULT_STEP_SHARE = 0.01


@dataclass(frozen=True, eq=False)
class Fidelity:
    """Frequency deviations of ANDES and of the reduced model after one load step.

    Attributes
    ----------
    area : int
        Id of the stepped area.
    step : float
        The load step [p.u., system base].
    time : ndarray, shape (n,)
        Sample times [s].
    andes, linear : ndarray, shape (n, M)
        Frequency deviation of each area [Hz].
    rms : ndarray, shape (M,)
        RMS error relative to ANDES's peak deviation, per area (module docstring).
    system_rms : float
        The same for the system's centre of inertia (``H``-weighted mean of the areas).
    """

    area: int
    step: float
    time: np.ndarray
    andes: np.ndarray
    linear: np.ndarray
    rms: np.ndarray
    system_rms: float

    @property
    def worst(self) -> float:
        """The largest relative RMS error over the areas."""
        return float(np.max(self.rms))


def load_step(reduction: Reduction, area: int, share: float = DEFAULT_STEP_SHARE) -> float:
    """``share`` of the area's load at the power flow [p.u.]."""
    return share * reduction.areas[reduction.network.area_index(area)].load


def fidelity(reduction: Reduction, area: int, step: float | None = None, *, tf: float = DEFAULT_TF,
             dt: float = DEFAULT_DT, plant_step: float = DEFAULT_STEP) -> Fidelity:
    """Compare the reduced model with ANDES after a load step in one area (module docstring).

    Parameters
    ----------
    reduction : Reduction
    area : int
        Id of the area whose load steps.
    step : float, optional
        Load step [p.u., system base]; default 1 % of the area's load (:func:`load_step`).
    tf : float
        Length of the comparison [s].
    dt : float
        Sample spacing [s], a multiple of ``plant_step``.
    plant_step : float
        ANDES's integration step [s] (:class:`~experiments.andes.plant.AndesPlant`).

    Raises
    ------
    pnsmpc.errors.NetworkError
        If no area has this id.
    ModelError
        If ``tf`` is not a positive multiple of ``dt``, or ``dt`` of ``plant_step``.
    pnsmpc.errors.PlantError
        If ANDES stops.
    """
    net = reduction.network
    k = net.area_index(area)
    n = tf / dt if dt > 0 else 0.0
    if n < 1 or abs(n - round(n)) > 1e-9:
        raise ModelError(f"fidelity: expected tf a positive multiple of dt = {dt:g} s, found tf = {tf:g}")
    load = np.zeros(net.n_areas)
    load[k] = load_step(reduction, area) if step is None else step
    plant = AndesPlant(reduction, Ts=dt, tf_max=tf, step=plant_step)
    model = discretize(continuous_model(net), "D", dt)
    u, x = np.zeros(net.n_areas), np.zeros(net.n_states)
    andes, linear = [], []
    for _ in range(round(n)):
        plant.advance(u, load)
        x = model.step(x, u, load)
        andes.append(plant.measure()[1::4])
        linear.append(x[1::4])
    andes, linear = np.array(andes) * reduction.frequency, np.array(linear) * reduction.frequency
    H = np.array([a.H for a in net.areas]) / sum(a.H for a in net.areas)
    return Fidelity(area=area, step=float(load[k]), time=dt * np.arange(1, len(andes) + 1), andes=andes,
                    linear=linear, rms=_relative_rms(linear, andes),
                    system_rms=float(_relative_rms(linear @ H, andes @ H)))


def _relative_rms(model: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """RMS of ``model - reference`` over the samples (axis 0) relative to ``max |reference|``."""
    return np.sqrt(np.mean((model - reference) ** 2, axis=0)) / np.max(np.abs(reference), axis=0)
