"""Closed-loop simulation of a network under a sampled controller (paper section 3).

At each sample t the controller sees the state ``x(t)`` and the current load
``dP_L(t)`` and returns ``u(t)``; the plant holds ``u(t)`` over ``[t, t+1)``.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable

import numpy as np

from pnsmpc.control.preflight import check_trajectories
from pnsmpc.control.protocol import Controller, ControllerSpec
from pnsmpc.errors import ControllerConfigError, ModelError, NetworkError, PlantError
from pnsmpc.model.continuous import ContinuousModel, continuous_model
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.model.plant import PLANT_KINDS, Plant, SampledPlant, make_plant, refuse_imperfections
from pnsmpc.network.network import Network
from pnsmpc.sim.checks import StepFailure, checked_step
from pnsmpc.sim.metrics import eta_index, phi_index
from pnsmpc.sim.results import SimulationResult, StepCommunication


def simulate_closed_loop(
    network: Network,
    controller: Controller,
    *,
    model: DiscreteModel | None = None,
    S: np.ndarray | None = None,
    label: str = "",
    plant: str | Plant | None = None,
    x0: np.ndarray | None = None,
    on_step: Callable[[int], None] | None = None,
    plant_network: Network | None = None,
    measurement_noise: np.ndarray | None = None,
    rebuild: Callable[[Network], Controller] | None = None,
) -> SimulationResult:
    """Run the benchmark's closed loop for ``network.Tsim`` samples.

    Parameters
    ----------
    network : Network
        Network, load steps and weights.
    controller : Controller
        Object with ``step(x, load)`` returning a :class:`~pnsmpc.control.protocol.ControlStep`.
        A controller from :func:`pnsmpc.make_controller` carries ``.spec``: the model, S and
        label recorded in the result are then taken from it, and its horizon and weights
        must be the network's ``[mpc]`` ones.
    model : DiscreteModel, optional
        Only for a controller without ``.spec`` (a user's object): the model it predicts
        with (stored in the result's ``A, B, L``). With a spec, it must be the spec's model.
    S : ndarray, optional
        Only for a controller without ``.spec``: terminal weight (stored as ``S``; zeros
        when omitted). With a spec, it must equal the spec's S.
    label : str
        Controller label stored in the result, e.g. ``"MPCzero"`` (default: ``spec.label``).
    plant : {None, "exact", "cvodes", "exact_sparse"} or Plant
        None (default): the network's plant (:func:`pnsmpc.model.plant.make_plant`): the exact
        sampled plant, or, when its ``[plant]`` table sets an imperfection (nonlinear ties,
        rate limits, deadbands), :class:`pnsmpc.model.nonideal.NonidealPlant`. A name: the
        exact sampled plant, the cvodes-integrated one or the sparse exact one (networks
        without imperfections). Or an object that owns its state
        (:class:`pnsmpc.model.plant.Plant`: ``measure()``, ``advance(u, load)``; e.g. an
        external simulator; networks without imperfections), used for this one run.
        ``result.plant`` records which plant ran, e.g. ``"exact"`` or
        ``"nonideal(coupling=nonlinear, rate_limit=0.0017)"``.
    x0 : ndarray, optional
        Initial state of a plant given by name (zero by default, as in the benchmark).
    on_step : callable, optional
        Called with the step index after each step (progress display).
    plant_network : Network, optional
        The plant actually simulated, when it differs from the model (robustness studies):
        same area ids, tie pairs, events and ``Ts`` as ``network``, other parameters (H, R,
        D, Tt, Tg, P_ij, ``[plant]`` imperfections) free. The loads, weights and bounds stay
        ``network``'s; the result's ``Ac, Bc, Lc`` (the plant's linear model) and Phi's tie
        coefficients are the plant's. Default: ``network``.
    measurement_noise : ndarray, shape (Tsim, n), optional
        Added to ``x(k)`` before the controller sees it (the plant and the indexes use the
        true state). Default: none.
    rebuild : callable, optional
        Networks with events only (:mod:`pnsmpc.sim.events_loop`, which runs them): how a
        controller without ``handle_event`` is rebuilt for the network after an event
        (default: ``make_controller`` with the controller's spec). ``controller`` is then
        the one of ``network_at(network, 0)`` (what :func:`pnsmpc.make_controller` builds
        for a network with events); ``model``, ``S`` and a plant object are not supported
        with events.

    Returns
    -------
    SimulationResult
        Every step the controller returns is checked (:func:`pnsmpc.sim.checks.checked_step`:
        a ControlStep, u of shape (M,), finite, within the input bounds, a known status). A
        step that fails the check, or a plant that cannot advance, ends the run: the result
        then has ``failure`` (a :class:`~pnsmpc.sim.checks.StepFailure`), the trajectory up
        to that step (NaN after it), and eta and Phi NaN.

    Raises
    ------
    ModelError
        For an unknown plant name, or a plant name or object for a plant network whose
        ``[plant]`` table sets an imperfection.
    ControllerConfigError
        If the controller's spec differs from the network's ``[mpc]`` (horizon ``N``, ``Q``,
        ``R``), from its size (with events: of the areas in at t = 0) or from the
        ``model``/``S`` passed.
    NetworkError
        If ``plant_network`` has other areas, ties or ``Ts`` than ``network``, or
        ``measurement_noise`` has the wrong shape or non-finite values; before the first
        step, if the trajectories of ``Tsim`` samples would not fit in memory (``Tsim``).
    """
    check_trajectories(network)  # refuse a run whose trajectories cannot be held, before any step
    plant_net = _check_plant(network, plant_network, measurement_noise)
    if network.events:
        return _with_events(network, controller, rebuild, label, plant, x0, on_step, plant_net,
                            measurement_noise, (model, S))
    spec = getattr(controller, "spec", None)
    if spec is not None:
        model, S = _from_spec(network, spec, model, S)
        label = label or spec.label
    cont: ContinuousModel = continuous_model(plant_net)
    sim = _plant(plant, cont, network, x0)
    T, n, M = network.Tsim, network.n_states, network.n_areas
    loads = network.load_profile()
    Ex, Eu = network.equilibrium_maps()
    x = np.full((T + 1, n), np.nan)
    u = np.full((T, M), np.nan)
    status, path, solve_time, step_extras = [], [], np.full(T, np.nan), []
    failure = None
    u_max, ids = network.u_max, network.area_ids
    for k in range(T):
        x[k] = sim.measure()
        start = time.perf_counter()
        step = checked_step(controller, x[k] if measurement_noise is None else x[k] + measurement_noise[k],
                                loads[k], k, u_max, ids)
        if isinstance(step, StepFailure):
            failure = step
            break
        solve_time[k] = time.perf_counter() - start
        u[k] = step.u
        status.append(step.status)
        path.append(step.path)
        step_extras.append(step.extras or {})
        try:
            sim.advance(u[k], loads[k])
        except PlantError as exc:
            failure = StepFailure(k, "plant", str(exc), traceback.format_exc())
            break
        if on_step is not None:
            on_step(k)
    else:
        x[T] = sim.measure()
    xO, uO = loads @ Ex.T, loads @ Eu.T
    Q, R = network.Q_matrix(), network.R_matrix()
    setup = {"Ac": cont.A, "Bc": cont.B, "Lc": cont.L, "Cc": np.eye(n), "Dc": np.zeros((n, M)),
             "C": np.eye(n), "D": np.zeros((n, M)), "Q": Q, "R": R,
             "S": np.zeros((n, n)) if S is None else _dense(S)}
    if model is not None:
        setup.update(A=model.A, B=model.B, L=model.L)
    complete = failure is None
    return SimulationResult(
        name=network.name, scheme=model.scheme if model is not None else "", controller=label,
        x=x, u=u, load=loads, xO=xO, uO=uO,
        eta=eta_index(x, u, xO, uO, Q, R) if complete else math.nan,
        phi=phi_index(x[:, network.theta_indices()], plant_net.tie_indices(), network.Ts, T) if complete else math.nan,
        status=status, path=path, solve_time=solve_time, Ts=network.Ts, N=network.mpc.N, setup=setup,
        communication=StepCommunication.from_extras(step_extras, M), plant=sim.name, failure=failure,
    )


def _plant(plant: str | Plant | None, cont: ContinuousModel, network: Network, x0: np.ndarray | None) -> Plant:
    """The plant the loop drives: the network's or a linear plant by name, started at ``x0``, or the caller's object."""
    if plant is None or isinstance(plant, str):
        return SampledPlant(make_plant(cont, plant, network.Ts), np.zeros(network.n_states) if x0 is None else x0)
    if not isinstance(plant, Plant):
        raise ModelError(f"plant: expected one of {', '.join(PLANT_KINDS)}, None (the network's plant) or an object "
                         f"with name, measure() and advance(u, load), found {type(plant).__name__}")
    refuse_imperfections(cont.network, f"the plant object {plant.name!r}")
    if x0 is not None:
        raise ModelError("x0: expected none with a plant object (the plant owns its state)")
    return plant


def _with_events(network, controller, rebuild, label, plant, x0, on_step, plant_net, noise,
                 unsupported) -> SimulationResult:
    """A network with events: :func:`pnsmpc.sim.events_loop.simulate_with_events`, after the
    controller's spec is checked against the network at t = 0."""
    from pnsmpc.network.events import network_at
    from pnsmpc.sim.events_loop import simulate_with_events

    names = [n for n, v in zip(("model", "S"), unsupported) if v is not None]
    if plant is not None and not isinstance(plant, str):
        names.append("a plant object")
    if names:
        raise NetworkError("events", f"expected none of model=, S=, a plant object with a network with events "
                           f"({network.name!r}), found {', '.join(names)}")
    spec = getattr(controller, "spec", None)
    if spec is not None:
        _from_spec(network_at(network, 0), spec, None, None)
    return simulate_with_events(network, controller, rebuild=rebuild, label=label, plant=plant, x0=x0,
                                on_step=on_step, plant_network=plant_net, measurement_noise=noise)


def _check_plant(network: Network, plant: Network | None, noise: np.ndarray | None) -> Network:
    """The plant network (``network`` when None), checked against ``network``; the noise's shape."""
    if noise is not None:
        shape = (network.Tsim, network.n_states)
        if np.shape(noise) != shape or not np.all(np.isfinite(noise)):
            raise NetworkError("measurement_noise", f"expected finite values of shape {shape}, "
                               f"found shape {np.shape(noise)}")
    if plant is None:
        return network
    pairs = [frozenset(t.between) for t in plant.ties]
    if plant.area_ids != network.area_ids or pairs != [frozenset(t.between) for t in network.ties] \
            or plant.Ts != network.Ts or plant.events != network.events:
        raise NetworkError("plant_network", f"expected the areas {list(network.area_ids)}, ties, events and "
                           f"Ts = {network.Ts} of network {network.name!r}, found areas "
                           f"{list(plant.area_ids)}, {len(plant.ties)} ties, {len(plant.events)} events, "
                           f"Ts = {plant.Ts}")
    return plant


def _dense(S) -> np.ndarray:
    """A terminal weight as a dense array (distributed designs may give a scipy.sparse S)."""
    return np.asarray(S.toarray() if hasattr(S, "toarray") else S, dtype=float)


def _same_model(a: DiscreteModel, b: DiscreteModel) -> bool:
    return a is b or (a.scheme == b.scheme and a.Ts == b.Ts and all(
        np.array_equal(getattr(a, k), getattr(b, k)) for k in ("A", "B", "L")))


def _from_spec(network: Network, spec: ControllerSpec, model: DiscreteModel | None,
               S: np.ndarray | None) -> tuple[DiscreteModel, np.ndarray | None]:
    """The spec's model and S, after checking them against the network and the keywords."""
    mpc = network.mpc
    diffs = []
    if spec.N != mpc.N:
        diffs.append(f"horizon N = {spec.N}, the network's mpc.N = {mpc.N}")
    if tuple(spec.Q) != tuple(mpc.Q):
        diffs.append(f"Q = {list(spec.Q)}, the network's mpc.Q = {list(mpc.Q)}")
    if spec.R != mpc.R:
        diffs.append(f"R = {spec.R}, the network's mpc.R = {mpc.R}")
    if spec.model is not None and spec.model.B.shape != (network.n_states, network.n_areas):
        diffs.append(f"model B has shape {spec.model.B.shape} but the network has "
                     f"{network.n_states} states and {network.n_areas} areas (build the controller with "
                     f"pnsmpc.make_controller(network, ...), which takes a network with events at t = 0)")
    if model is not None and not _same_model(model, spec.model):
        diffs.append("model= differs from the controller's spec.model (omit model=)")
    if S is not None and (spec.S is None or not np.array_equal(_dense(S), _dense(spec.S))):
        diffs.append("S= differs from the controller's spec.S (omit S=)")
    if diffs:
        raise ControllerConfigError(f"controller {spec.label!r} does not match network "
                                      f"{network.name!r}: " + "; ".join(diffs))
    return spec.model, spec.S
