"""The continuous plant driven by sampled inputs.

Paper section 3: ``u(t)`` is held constant on ``[t, t+1)`` and applied to the
continuous-time system; the load changes at sample instants. The plants:

* :class:`ExactPlant` uses the exact zero-order-hold map (the benchmark's reference runs
  match it to about 1e-14);
* :class:`SparseExactPlant` applies the same map without dense matrices (large networks);
* :class:`IntegratorPlant` integrates the CasADi model with ``cvodes`` (as the benchmark's
  Simulink model does with ``ode45``), an independent check of the first;
* :class:`~pnsmpc.model.nonideal.NonidealPlant` is the plant with the imperfections of the
  network's ``[plant]`` table (nonlinear ties, rate limits, deadbands), which the models leave out.

:func:`make_plant` gives the network's plant by default: :class:`ExactPlant` when no
imperfection acts (every ``[plant]`` option off, or no ``[plant]`` table), else the
non-ideal one.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import expm_multiply

from pnsmpc.errors import ModelError, PlantError
from pnsmpc.model.continuous import ContinuousModel, continuous_model
from pnsmpc.model.discretize import discretize
from pnsmpc.model.nonideal import NonidealPlant, nonideal_name
from pnsmpc.network.network import Network

__all__ = ["PLANT_KINDS", "EventPlant", "ExactPlant", "IntegratorPlant", "Plant", "SampledPlant", "SparseExactPlant",
           "check_plant_kind", "make_plant", "plant_name", "refuse_imperfections"]


@runtime_checkable
class Plant(Protocol):
    """A plant that owns its state and is driven one sample at a time.

    The closed loop (:func:`pnsmpc.simulate_closed_loop` with ``plant=`` such an object)
    reads :meth:`measure` at each sample t, asks the controller for ``u(t)``, and calls
    :meth:`advance`; a plant is used for one run. The measured state has the benchmark's
    layout, four entries per area in the network's state order:
    ``(dtheta_i, domega_i, dPm_i, dPv_i)``.

    Attributes
    ----------
    name : str
        What ran, stored in the records (e.g. ``"exact"``, ``"andes:kundur_full"``).
    """

    name: str

    def measure(self) -> np.ndarray:
        """The state x(t) the controllers see, shape ``(4 M,)``."""
        ...

    def advance(self, u: np.ndarray, load: np.ndarray) -> None:
        """Hold ``u`` (shape ``(M,)``) over one sample with the areas' loads ``load`` (shape ``(M,)``).

        Raises
        ------
        pnsmpc.errors.PlantError
            When the simulation cannot advance (diverged, stopped); the message names the
            time and the cause.
        """
        ...


class SampledPlant:
    """A plant given as a map ``x(k+1) = step(x(k), u, load)``, holding its state: a :class:`Plant`.

    Parameters
    ----------
    sampled : ExactPlant, IntegratorPlant, SparseExactPlant or NonidealPlant
        The map one sample ahead (its ``name`` is the plant's, its ``Ts`` the sample's length).
    x0 : ndarray, shape (n,)
        The initial state.
    """

    def __init__(self, sampled, x0: np.ndarray) -> None:
        self.sampled = sampled
        self.name = sampled.name
        self._x = np.array(x0, dtype=float)
        self._time = 0.0

    def measure(self) -> np.ndarray:
        """The current state (a copy)."""
        return self._x.copy()

    def advance(self, u: np.ndarray, load: np.ndarray) -> None:
        """One sample ahead with ``u`` and ``load`` held.

        Raises
        ------
        PlantError
            When the sampled map cannot advance (``time`` counted from the start of the run).
        """
        self._x = _step_at(self._time, self.sampled, self._x, u, load)
        self._time += self.sampled.Ts


def _step_at(time: float, sampled, x: np.ndarray, u: np.ndarray, load: np.ndarray) -> np.ndarray:
    """``sampled.step(x, u, load)`` for the sample starting at ``time`` [s] (a PlantError's time shifted to it)."""
    try:
        return sampled.step(x, u, load)
    except PlantError as exc:
        raise PlantError(time + exc.time, exc.detail) from exc


class ExactPlant:
    """Exact sampled plant ``x(k+1) = A_D x + B_D u + L_D dP_L``.

    Parameters
    ----------
    model : ContinuousModel
    Ts : float
        Sampling time [s].
    """

    name = "exact"

    def __init__(self, model: ContinuousModel, Ts: float = 1.0) -> None:
        self.Ts = Ts
        self.discrete = discretize(model, "D", Ts)

    def step(self, x: np.ndarray, u: np.ndarray, load: np.ndarray) -> np.ndarray:
        """State one sample later, inputs held."""
        return self.discrete.step(x, u, load)


class IntegratorPlant:
    """Plant integrated by CasADi ``cvodes`` over each sample, inputs held.

    Parameters
    ----------
    model : ContinuousModel
    Ts : float
        Sampling time [s].
    tol : float
        Absolute and relative tolerance of the integrator.
    """

    name = "cvodes"

    def __init__(self, model: ContinuousModel, Ts: float = 1.0, tol: float = 1e-12) -> None:
        self.Ts = Ts
        n, m = model.n_states, model.n_areas
        x = ca.SX.sym("x", n)
        p = ca.SX.sym("p", 2 * m)
        ode = {"x": x, "p": p, "ode": model.rhs(x, p[:m], p[m:])}
        self._F = ca.integrator("plant", "cvodes", ode, 0.0, Ts, {"abstol": tol, "reltol": tol})

    def step(self, x: np.ndarray, u: np.ndarray, load: np.ndarray) -> np.ndarray:
        """State one sample later, inputs held."""
        out = self._F(x0=x, p=np.concatenate([u, load]))
        return np.array(out["xf"]).ravel()


class SparseExactPlant:
    """The exact sampled plant of :class:`ExactPlant` without dense n x n matrices.

    ``x(k+1) = [I 0 0] expm(Ts [[A, B, L], [0, 0, 0]]) [x; u; dP_L]`` applied to the
    vector by ``scipy.sparse.linalg.expm_multiply`` on the sparse augmented matrix:
    O(nnz) memory. Agrees with :class:`ExactPlant` to about 1e-15 relative (not
    bit-for-bit). For large networks, where ``D``'s dense exponential costs O(n^3).

    Parameters
    ----------
    model : ContinuousModel
    Ts : float
        Sampling time [s].
    """

    name = "exact_sparse"

    def __init__(self, model: ContinuousModel, Ts: float = 1.0) -> None:
        self.Ts = Ts
        n, m = model.n_states, model.n_areas
        top = sp.hstack([model.A_sparse, model.B_sparse, model.L_sparse])
        self._aug = (sp.vstack([top, sp.csr_matrix((2 * m, n + 2 * m))]) * Ts).tocsr()
        self._n = n

    def step(self, x: np.ndarray, u: np.ndarray, load: np.ndarray) -> np.ndarray:
        """State one sample later, inputs held."""
        return expm_multiply(self._aug, np.concatenate([x, u, load]))[: self._n]


PLANT_KINDS = ("exact", "cvodes", "exact_sparse")
"""The linear plants by name; ``None`` asks for the network's plant."""


def make_plant(model: ContinuousModel, kind: str | None = None,
               Ts: float = 1.0) -> ExactPlant | IntegratorPlant | SparseExactPlant | NonidealPlant:
    """The plant of a model: the network's (``kind=None``), or a linear plant by name.

    Parameters
    ----------
    model : ContinuousModel
    kind : {None, "exact", "cvodes", "exact_sparse"}
        None: :class:`ExactPlant` when no imperfection of ``model.network.plant`` acts, else
        :class:`~pnsmpc.model.nonideal.NonidealPlant`. A name: that linear plant, for a
        network without imperfections.
    Ts : float
        Sampling time [s].

    Raises
    ------
    ModelError
        (a ``PnsmpcError`` and ``ValueError``) for an unknown kind, or a linear kind for a
        network whose ``[plant]`` table sets an imperfection (it would not be simulated).
    """
    check_plant_kind(model.network, kind)
    if kind is None:
        return ExactPlant(model, Ts) if model.network.plant.is_linear(model.network) else NonidealPlant(model, Ts)
    if kind == "exact":
        return ExactPlant(model, Ts)
    if kind == "cvodes":
        return IntegratorPlant(model, Ts)
    return SparseExactPlant(model, Ts)


def check_plant_kind(network: Network, kind: str | None) -> None:
    """Refuse an unknown plant kind, or a linear one for a network with imperfections (:func:`make_plant`)."""
    if kind is None:
        return
    if kind not in PLANT_KINDS:
        raise ModelError(f"plant: expected one of {', '.join(PLANT_KINDS)}, found {kind!r} "
                         "(or None: the network's plant)")
    refuse_imperfections(network, f"the linear plant {kind!r}")


def refuse_imperfections(network: Network, found: str) -> None:
    """Refuse ``found`` (a plant other than the network's) when the network's ``[plant]`` sets an imperfection.

    Raises
    ------
    ModelError
        Naming the network, its imperfections and ``found``.
    """
    if not network.plant.is_linear(network):
        raise ModelError(f"plant: expected None (the network's plant) for network {network.name!r}, whose [plant] "
                         f"table sets {network.plant.describe()}, found {found}, which would not simulate it")


def plant_name(network: Network, kind: str | None = None) -> str:
    """The name recorded for :func:`make_plant` ``(continuous_model(network), kind)``."""
    if kind is not None:
        return kind
    return "exact" if network.plant.is_linear(network) else nonideal_name(network.plant)


class EventPlant:
    """The plant of a network whose areas change (:mod:`pnsmpc.network.events`).

    States are full-size (every area of ``network``, in its state order); at each step only
    the areas in ``area_ids`` evolve, as the plant of the fixed sub-network of those areas
    and the ties among them (built once per set of areas; its plant options are the
    network's, restricted to those areas). Absent areas' states are NaN.

    Parameters
    ----------
    network : Network
        All areas and ties that ever exist.
    kind : {None, "exact", "cvodes", "exact_sparse"}
        The plant of each sub-network (:func:`make_plant`; None: the network's).

    Attributes
    ----------
    name : str
        The plant recorded (:func:`plant_name`).

    Raises
    ------
    ModelError
        As :func:`make_plant`, at construction.
    """

    def __init__(self, network: Network, kind: str | None = None) -> None:
        check_plant_kind(network, kind)
        self.network = network
        self.kind = kind
        self.name = plant_name(network, kind)
        self._plants: dict[tuple[int, ...], tuple[object, np.ndarray]] = {}

    def plant(self, area_ids: tuple[int, ...]):
        """The plant of these areas and the indices of their states in the full vector."""
        from pnsmpc.network.events import restrict, state_indices

        key = tuple(sorted(area_ids, key=self.network.area_index))
        if key not in self._plants:
            sub = restrict(self.network, key)
            self._plants[key] = (make_plant(continuous_model(sub), self.kind, sub.Ts),
                                 state_indices(self.network, key))
        return self._plants[key]

    def step(self, area_ids: tuple[int, ...], x: np.ndarray, u: np.ndarray, load: np.ndarray,
             time: float = 0.0) -> np.ndarray:
        """Full state one sample later; ``u`` and ``load`` are full-size (entries of absent areas unused).

        Raises
        ------
        PlantError
            When the plant cannot advance; ``time`` [s] is the sample's start, added to the error's.
        """
        sim, rows = self.plant(area_ids)
        cols = [self.network.area_index(a) for a in sorted(area_ids, key=self.network.area_index)]
        out = np.full(self.network.n_states, np.nan)
        out[rows] = _step_at(time, sim, x[rows], u[cols], load[cols])
        return out
