"""The closed loop of a network whose areas join and leave (:mod:`pnsmpc.network.events`).

:func:`pnsmpc.simulate_closed_loop` comes here when the network has events. At each sample
t: the events at t are applied (in processing order), then the controller is called with
the state and load of the areas in the network, in state order.

On each event the controller is told before the step at its time:

* a controller with ``handle_event(event, network_after) -> dict`` decides itself (keys
  ``accepted``, ``reason``, ``redesigned`` (area ids), ``design_time`` [s]); a refused
  ``plug_in`` keeps the area out (the run goes on, later events of that area are skipped
  and recorded so);
* a controller without it (the centralized one) is rebuilt for the new network by
  ``rebuild(network_after)`` (default: :func:`pnsmpc.make_controller` with the controller's
  ``spec``: its discretization, terminal design and kind). That row redesigns every area.
  A rebuild that fails refuses a plug-in; after an unplug it leaves a hold controller
  (``u = u^O`` clipped to the bounds, status ``fallback_clipped``) for the rest of the run.

An ``unplug`` always happens (the area is physically gone); ``accepted = False`` then says
that the controller could not re-certify the remaining areas. Each event is recorded:
``{time, action, area, accepted, reason, redesigned, design_time, note, rebuilt}``
(``note``: the network split into parts, or why the event was skipped; ``rebuilt``: the
controller had no ``handle_event`` and was rebuilt whole by ``rebuild``). Result layout: :mod:`pnsmpc.sim.results`.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

from lmi.errors import LmiError
from pnsmpc.control.protocol import Controller, ControlStep
from pnsmpc.errors import ControllerConfigError, NetworkError, PlantError, PnsmpcError
from pnsmpc.model.plant import EventPlant
from pnsmpc.network.events import Event, initial_areas, ordered_events, restrict, state_indices
from pnsmpc.network.network import Network
from pnsmpc.sim.checks import StepFailure, checked_step
from pnsmpc.sim.metrics import eta_index_present, phi_index_present
from pnsmpc.sim.results import SimulationResult, StepCommunication

__all__ = ["HoldController", "default_rebuild", "simulate_with_events"]


class HoldController:
    """``u = u^O = dP_L`` clipped to the input bounds (status ``fallback_clipped``): no controller left."""

    def __init__(self, network: Network, reason: str) -> None:
        self.u_max = network.u_max
        self.reason = reason

    def step(self, x: np.ndarray, load: np.ndarray) -> ControlStep:
        u = np.clip(np.asarray(load, dtype=float), -self.u_max, self.u_max)
        return ControlStep(u=u, status="fallback_clipped", solve_time=0.0, path="hold",
                           extras={"reason": self.reason})


def default_rebuild(controller: Controller) -> Callable[[Network], Controller]:
    """``network -> make_controller(network, spec.model.scheme, spec.mpc, controller=spec.kind)``."""
    spec = getattr(controller, "spec", None)
    if spec is None:
        raise ControllerConfigError("a controller without handle_event() and without .spec cannot be "
                                    "rebuilt on an event; pass rebuild=")

    def rebuild(network: Network) -> Controller:
        from pnsmpc.factory import make_controller

        return make_controller(network, spec.model.scheme, spec.mpc, controller=spec.kind)

    return rebuild


def _record(event: Event, accepted: bool, reason: str, redesigned, design_time: float, note: str = "",
            rebuilt: bool = False) -> dict:
    return {"time": int(event.time), "action": event.action, "area": int(event.area), "accepted": bool(accepted),
            "reason": str(reason), "redesigned": sorted(int(a) for a in redesigned),
            "design_time": float(design_time), "note": note, "rebuilt": bool(rebuilt)}


def _notes(network: Network, ids: tuple[int, ...]) -> str:
    from pnsmpc.network.graph import CouplingGraph

    parts = CouplingGraph.from_network(restrict(network, ids)).components()
    if len(parts) <= 1:
        return ""
    return f"the network splits into {len(parts)} parts: " + ", ".join(str(list(p)) for p in parts)


def _handle(controller: Any, event: Event, after: Network,
            rebuild: Callable[[Network], Controller]) -> tuple[Any, dict]:
    """Tell the controller about one event; return the controller to use next and its record."""
    if callable(getattr(controller, "handle_event", None)):
        out = controller.handle_event(event, after)
        return controller, _record(event, out["accepted"], out.get("reason", ""), out.get("redesigned", ()),
                                   out.get("design_time", 0.0))
    start = time.perf_counter()
    try:
        new = rebuild(after)
    except (PnsmpcError, LmiError) as exc:  # a failed design: recorded as the event's reason
        reason = f"rebuild failed ({type(exc).__name__}: {exc})"
        if event.action == "plug_in":
            return controller, _record(event, False, reason, (), time.perf_counter() - start, rebuilt=True)
        return HoldController(after, reason), _record(event, False, reason, (), time.perf_counter() - start,
                                                      rebuilt=True)
    return new, _record(event, True, "controller rebuilt for the new network (every area redesigned)",
                        after.area_ids, time.perf_counter() - start, rebuilt=True)


def _apply(network: Network, ids: tuple[int, ...], event: Event, controller: Any,
           rebuild: Callable[[Network], Controller]) -> tuple[tuple[int, ...], Any, dict]:
    """Apply one event to the set of areas in; returns the new set, controller and record."""
    inside = set(ids)
    if (event.action == "plug_in") == (event.area in inside):
        why = "already in" if event.area in inside else "out (its plug-in was refused)"
        return ids, controller, _record(event, False, f"skipped: area {event.area} is {why}", (), 0.0,
                                        note="skipped")
    new_ids = tuple(a for a in network.area_ids if (a in inside) != (a == event.area))
    after = restrict(network, new_ids, f"{network.name}@t{event.time}")
    controller, rec = _handle(controller, event, after, rebuild)
    if event.action == "plug_in" and not rec["accepted"]:
        return ids, controller, rec
    rec["note"] = _notes(network, new_ids)
    return new_ids, controller, rec


def simulate_with_events(
    network: Network,
    controller: Controller,
    *,
    rebuild: Callable[[Network], Controller] | None = None,
    label: str = "",
    plant: str | None = None,
    x0: np.ndarray | None = None,
    on_step: Callable[[int], None] | None = None,
    plant_network: Network | None = None,
    measurement_noise: np.ndarray | None = None,
) -> SimulationResult:
    """Closed loop of a network with events (module docstring).

    Parameters
    ----------
    network : Network
        Every area and tie that ever exists, the loads and the events.
    controller : Controller
        Built for the network at t = 0 (:func:`pnsmpc.network.events.network_at` ``(network, 0)``).
    rebuild : callable, optional
        ``network_after -> controller`` for a controller without ``handle_event``
        (default :func:`default_rebuild`).
    label, on_step
        As in :func:`pnsmpc.simulate_closed_loop`.
    plant : {None, "exact", "cvodes", "exact_sparse"}
        The plant of each fixed sub-network (:class:`pnsmpc.model.plant.EventPlant`); None:
        the network's (with its ``[plant]`` imperfections, restricted to the areas in).
    x0 : ndarray, optional
        Initial state of the areas in at t = 0 (zero by default).
    plant_network, measurement_noise
        As in :func:`pnsmpc.simulate_closed_loop` (checked there): the plant's parameters
        (same areas, ties and events) and the noise added to the full state, of which the
        controller sees the entries of the areas in.

    Returns
    -------
    SimulationResult
        Full-size arrays (NaN for absent areas), ``present``, ``area_ids`` and ``events``.
    """
    plant_net = network if plant_network is None else plant_network
    sim = EventPlant(plant_net, plant)
    if rebuild is None and not callable(getattr(controller, "handle_event", None)):
        rebuild = default_rebuild(controller)
    spec = getattr(controller, "spec", None)
    T, M = network.Tsim, network.n_areas
    ids = initial_areas(network)
    loads = network.load_profile()
    x = np.full((T + 1, network.n_states), np.nan)
    x[0, state_indices(network, ids)] = 0.0 if x0 is None else _checked_x0(x0, 4 * len(ids))
    u = np.full((T, M), np.nan)
    present = np.zeros((T + 1, M), dtype=bool)
    pending = ordered_events(network)
    records, status, path, extras, solve_time = [], [], [], [], np.full(T, np.nan)
    failure = None
    for k in range(T + 1):
        ids, controller = _events_at(k, pending, network, ids, controller, rebuild, x, records)
        cols = [network.area_index(a) for a in ids]
        present[k, cols] = True
        if k == T:
            break
        rows = state_indices(network, ids)
        seen = x[k, rows] if measurement_noise is None else x[k, rows] + measurement_noise[k, rows]
        start = time.perf_counter()
        step = checked_step(controller, seen, loads[k, cols], k, network.u_max[cols], ids)
        if isinstance(step, StepFailure):
            failure = step
            break
        solve_time[k] = time.perf_counter() - start
        u[k, cols] = step.u
        status.append(step.status)
        path.append(step.path)
        extras.append(_full_extras(step.extras or {}, cols, M))
        try:
            x[k + 1] = sim.step(ids, x[k], np.nan_to_num(u[k]), loads[k], time=k * network.Ts)
        except PlantError as exc:
            failure = StepFailure(k, "plant", str(exc), traceback.format_exc())
            break
        if on_step is not None:
            on_step(k)
    return _result(network, x, u, loads, present, records, status, path, solve_time,
                   label or (spec.label if spec is not None else ""), spec,
                   StepCommunication.from_extras(extras, M), failure, sim.name, plant_net)


def _events_at(k: int, pending: list[Event], network: Network, ids: tuple[int, ...], controller: Any,
               rebuild, x: np.ndarray, records: list[dict]) -> tuple[tuple[int, ...], Any]:
    """Apply (and pop) the pending events at sample k: joined areas start at 0, left ones become NaN."""
    while pending and pending[0].time == k:
        before = set(ids)
        ids, controller, rec = _apply(network, ids, pending.pop(0), controller, rebuild)
        records.append(rec)
        x[k, state_indices(network, sorted(set(ids) - before, key=network.area_index))] = 0.0
        x[k, state_indices(network, sorted(before - set(ids), key=network.area_index))] = np.nan
    return ids, controller


def _checked_x0(x0, n: int) -> np.ndarray:
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (n,) or not np.all(np.isfinite(x0)):
        raise NetworkError("x0", f"expected {n} finite values (the states of the areas in at t = 0), "
                           f"found shape {x0.shape}")
    return x0


def _full_extras(extras: dict, cols: list[int], M: int) -> dict:
    """A step's per-area records spread to every area of the network (an area out sends and computes nothing: 0)."""
    out = dict(extras)
    for key, fill in (("messages", 0), ("floats", 0), ("area_times", 0.0)):
        if key in extras:
            full = np.full(M, fill, dtype=float if key == "area_times" else int)
            full[cols] = np.asarray(extras[key])
            out[key] = full
    return out


def _result(network: Network, x, u, loads, present, records, status, path, solve_time, label, spec,
            communication: StepCommunication | None, failure: StepFailure | None, plant: str,
            plant_net: Network) -> SimulationResult:
    T = network.Tsim
    Ex, Eu = network.equilibrium_maps()
    load = np.where(present[:T], loads, np.nan)
    xO = np.where(np.repeat(present[:T], Ex.shape[0] // Ex.shape[1], axis=1), loads @ Ex.T, np.nan)
    uO = np.where(present[:T], loads @ Eu.T, np.nan)
    Q, R = network.Q_matrix(), network.R_matrix()
    theta = x[:, network.theta_indices()]
    return SimulationResult(
        name=network.name, scheme=spec.model.scheme if spec is not None else "", controller=label,
        x=x, u=u, load=load, xO=xO, uO=uO,
        eta=eta_index_present(x, u, xO, uO, Q, R, present) if failure is None else math.nan,
        phi=phi_index_present(theta, plant_net.tie_indices(), network.Ts, T, present) if failure is None else math.nan,
        status=status, path=path, solve_time=solve_time, Ts=network.Ts, N=network.mpc.N,
        setup={"Q": Q, "R": R}, present=present, area_ids=network.area_ids, events=records,
        communication=communication, plant=plant, failure=failure)
