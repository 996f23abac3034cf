"""Networks that change while running: timed ``plug_in`` / ``unplug`` events.

A network file may list events (tables counted from 1 in messages, ``event[2].area``)::

    [[event]]
    time = 50              # integer sample, 0 < time < Tsim
    action = "plug_in"     # or "unplug"
    area = 5

Semantics (the :class:`~pnsmpc.network.network.Network` holds every area that is ever
present, in state order, and every tie that ever exists):

* An area whose first event is ``plug_in`` is out of the network before it; every other
  area is in from t = 0.
* An event at sample ``t`` acts between the plant steps ``t-1 -> t`` and ``t -> t+1``: the
  state ``x(t)`` is the old network's, then the event applies, then the controller is called
  with the new network. A plugged-in area starts from ``x_i(t) = 0``; an unplugged area's
  states are dropped (recorded as NaN from ``t`` on).
* A tie is active when both its areas are in the network.
* Events are processed in time order; events at the same sample in file order (at most
  one event per area and sample).
* A load step of an area that is out at its time is kept (the level holds once the area is
  in) and stated (:func:`load_step_notes`); loads of absent areas are ignored by the plant
  and recorded as NaN.
* An event after which an area has no path to the others is allowed; it is stated in
  :func:`event_notes` (and in the closed loop's event record, ``note``).

Validation (:func:`validate_events`) raises :class:`~pnsmpc.errors.NetworkError` naming
``event[k].time`` / ``.action`` / ``.area``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pnsmpc.errors import NetworkError
from pnsmpc.network.layout import STATES_PER_AREA

if TYPE_CHECKING:
    from pnsmpc.network.network import Network

__all__ = ["ACTIONS", "Event", "active_areas", "event_notes", "load_step_notes", "network_at", "presence",
           "restrict", "segments", "state_indices", "validate_events"]

ACTIONS = ("plug_in", "unplug")


@dataclass(frozen=True)
class Event:
    """At sample ``time``, area ``area`` (an id) is plugged in or unplugged."""

    time: int
    action: str
    area: int


def ordered_events(network: Network) -> list[Event]:
    """The events in processing order: by time, ties in file order."""
    return sorted(network.events, key=lambda e: e.time)


def initial_areas(network: Network) -> tuple[int, ...]:
    """Ids of the areas in the network at t = 0 (all but those whose first event is a plug-in)."""
    first: dict[int, str] = {}
    for e in ordered_events(network):
        first.setdefault(e.area, e.action)
    return tuple(a.id for a in network.areas if first.get(a.id) != "plug_in")


def validate_events(network: Network) -> None:
    """Check the events of a network; raise :class:`NetworkError` naming ``event[k].field``.

    Raises
    ------
    NetworkError
        For a time outside ``0 < time < Tsim``, an unknown action or area id, two events of
        one area at the same sample, a plug-in of an area already in, an unplug of an area
        that is out, or an unplug of the last area.
    """
    ids = set(network.area_ids)
    at: dict[tuple[int, int], int] = {}
    for k, e in enumerate(network.events, start=1):
        if isinstance(e.time, bool) or not isinstance(e.time, (int, np.integer)) or not 0 < e.time < network.Tsim:
            raise NetworkError(f"event[{k}].time", f"expected an integer sample with 0 < time < Tsim={network.Tsim}, "
                               f"found {e.time!r}")
        if e.action not in ACTIONS:
            raise NetworkError(f"event[{k}].action", f"expected one of {', '.join(ACTIONS)}, found {e.action!r}")
        if e.area not in ids:
            raise NetworkError(f"event[{k}].area", f"expected the id of an existing area, found unknown id {e.area!r}")
        first = at.setdefault((e.time, e.area), k)
        if first != k:
            raise NetworkError(f"event[{k}]", f"expected at most one event per area and sample, found a "
                               f"{e.action} of area {e.area} at t={e.time} after the "
                               f"{network.events[first - 1].action} of event[{first}]")
    position = {id(e): k for k, e in enumerate(network.events, start=1)}
    active = set(initial_areas(network))
    for e in ordered_events(network):
        k = position[id(e)]
        if e.action == "plug_in":
            if e.area in active:
                raise NetworkError(f"event[{k}].area", f"expected an area that is out of the network at t={e.time} "
                                   f"(plug_in), found area {e.area}, which is already in")
            active.add(e.area)
        else:
            if e.area not in active:
                raise NetworkError(f"event[{k}].area", f"expected an area that is in the network at t={e.time} "
                                   f"(unplug), found area {e.area}, which is out")
            if len(active) == 1:
                raise NetworkError(f"event[{k}].area", f"expected at least one area left after the unplug at "
                                   f"t={e.time}, found area {e.area} is the last one")
            active.discard(e.area)


def active_areas(network: Network, time: int) -> tuple[int, ...]:
    """Ids of the areas in the network at sample ``time`` (after the events at ``time``), in state order."""
    active = set(initial_areas(network))
    for e in ordered_events(network):
        if e.time > time:
            break
        (active.add if e.action == "plug_in" else active.discard)(e.area)
    return tuple(a.id for a in network.areas if a.id in active)


def presence(network: Network) -> np.ndarray:
    """Boolean mask of shape ``(Tsim + 1, M)``: area (column, state order) in the network at sample k."""
    out = np.zeros((network.Tsim + 1, network.n_areas), dtype=bool)
    for start, stop, ids in segments(network):
        cols = [network.area_index(a) for a in ids]
        out[start:stop, cols] = True
    out[network.Tsim, [network.area_index(a) for a in active_areas(network, network.Tsim)]] = True
    return out


def segments(network: Network) -> list[tuple[int, int, tuple[int, ...]]]:
    """The samples between events: ``(start, stop, area ids)`` with ``start <= k < stop``, covering 0..Tsim."""
    bounds = sorted({0, network.Tsim} | {e.time for e in network.events})
    return [(a, b, active_areas(network, a)) for a, b in zip(bounds[:-1], bounds[1:])]


def network_at(network: Network, time: int) -> Network:
    """The fixed sub-network in force at sample ``time`` (after the events at ``time``), see :func:`restrict`."""
    return restrict(network, active_areas(network, time), f"{network.name}@t{time}")


def restrict(network: Network, area_ids, name: str | None = None) -> Network:
    """The fixed sub-network of these areas: the ties among them, their load steps and plant
    options (:meth:`~pnsmpc.network.plant_options.PlantOptions.restrict`), no events.

    Its state order is the parent's order restricted to ``area_ids``; its name is ``name``
    (default ``"<name>[ids]"``).

    Raises
    ------
    NetworkError
        If an id is not an area of ``network``.
    """
    keep = set(area_ids)
    unknown = sorted(keep - set(network.area_ids))
    if unknown:
        raise NetworkError("area_ids", f"expected ids of areas of {network.name!r}, found unknown {unknown}")
    label = name if name is not None else f"{network.name}{sorted(keep)}"
    return dataclasses.replace(
        network, name=label, areas=tuple(a for a in network.areas if a.id in keep),
        ties=tuple(t for t in network.ties if set(t.between) <= keep),
        load_steps=tuple(s for s in network.load_steps if s.area in keep), events=(),
        plant=network.plant.restrict(keep))


def event_notes(network: Network) -> list[str]:
    """One sentence per event after which some area has no path to the others (allowed, stated)."""
    from pnsmpc.network.graph import CouplingGraph

    notes = []
    for e in ordered_events(network):
        sub = network_at(network, e.time)
        graph = CouplingGraph.from_network(sub)
        parts = graph.components()
        if len(parts) > 1:
            notes.append(f"after the {e.action} of area {e.area} at t={e.time} the network splits into "
                         f"{len(parts)} parts: " + ", ".join(str(list(p)) for p in parts))
    return notes


def load_step_notes(network: Network) -> list[str]:
    """One sentence per load step of an area that is out of the network at its time (allowed:
    the level holds from when the area is in, if it ever is again), naming ``load_step[k]``."""
    if not network.events:
        return []
    mask = presence(network)
    notes = []
    for k, step in enumerate(network.load_steps, start=1):
        col = network.area_index(step.area)
        if mask[step.time, col]:
            continue
        later = np.flatnonzero(mask[step.time:, col])
        when = f"it is in from t={step.time + int(later[0])}, when the level applies" if later.size \
            else "it is never in again: the level never applies"
        notes.append(f"load_step[{k}] of area {step.area} at time {step.time}: the area is out of the "
                     f"network then ({when})")
    return notes


def state_indices(network: Network, area_ids) -> np.ndarray:
    """Indices, in ``network``'s full state vector, of the states of these areas (in state order)."""
    cols = sorted(network.area_index(a) for a in area_ids)
    return (STATES_PER_AREA * np.repeat(cols, STATES_PER_AREA)
            + np.tile(np.arange(STATES_PER_AREA), len(cols))).astype(int)
