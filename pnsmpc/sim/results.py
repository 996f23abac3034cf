"""Closed-loop results as data, saved in the layout of the benchmark's ``dataSim.mat``.

The ``.mat`` file holds the same variables as the reference files (``Ac, Bc, Lc, Cc, Dc,
A, B, L, C, D, Ts, Q, R, S, N, xO, uO, Tsim, eta, Phi`` and the Simulink
"structure with time" signals ``x``, ``deltaPref``, ``deltaPload``), so the benchmark's
Simulink models can load it, plus pnsmpc's own per-step ``status``, ``path`` and
``solveTime``.

A run with events (:mod:`pnsmpc.network.events`) keeps full-size arrays over every area
that is ever present (state order of the network file): ``x``, ``u``, ``load``, ``xO``, ``uO``
are NaN where an area is out. ``present`` (``(Tsim + 1, M)`` booleans, row k: the areas in
at sample k), ``areaIds`` and ``events`` (one struct per event: ``time``, ``action``,
``area``, ``accepted``, ``reason``, ``redesigned``, ``design_time``, ``note``, ``rebuilt``) are added to
the file; the model matrices ``Ac ... D`` and ``S`` are then omitted (they change during
the run), ``Q`` and ``R`` are the full-size weights.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.io as sio

from pnsmpc.control.protocol import equal_values
from pnsmpc.errors import ResultFileError
from pnsmpc.io.atomic import atomic_path
from pnsmpc.sim.checks import StepFailure

__all__ = ["SETUP_NAMES", "SimulationResult", "StepCommunication", "load_mat", "result_to_mat_dict", "save_mat"]

SETUP_NAMES = ("Ac", "Bc", "Lc", "Cc", "Dc", "A", "B", "L", "C", "D", "Q", "R", "S")


@dataclass(eq=False)
class SimulationResult:
    """One closed-loop experiment.

    Attributes
    ----------
    name : str
        Network (scenario) name.
    scheme : str
        Discretization used by the controller, ``"D"`` or ``"Dss"``.
    controller : str
        Controller label, e.g. ``"MPCzero"``.
    x : ndarray, shape (Tsim + 1, n)
        State ``x(k)``, k = 0..Tsim.
    u : ndarray, shape (Tsim, m)
        Applied input ``u(k)`` (``deltaPref``).
    load : ndarray, shape (Tsim, p)
        Load level ``dP_L(k)`` (``deltaPload``).
    xO, uO : ndarray, shapes (Tsim, n), (Tsim, m)
        Equilibrium state and input at each step.
    eta, phi : float
        Performance indexes (:mod:`pnsmpc.sim.metrics`).
    status : list of str
        Controller status of each step (``"optimal"`` when the step was solved exactly).
    path : list of str
        How each step was solved (e.g. ``"active_set_map"``, ``"qp"``, ``"socp"``).
    solve_time : ndarray, shape (Tsim,)
        Wall time of each controller call [s].
    Ts : float
    N : int
        MPC horizon.
    setup : dict of str to ndarray
        Model and weight matrices, stored under the reference files' names.
    extras : dict
        Anything else (not written to the ``.mat`` file).
    communication : StepCommunication or None
        Distributed controllers: iterations, rounds, messages, floats, area times per step.
    present : ndarray of bool, shape (Tsim + 1, M), or None
        Runs with events: the areas in the network at each sample (None: all, always).
    area_ids : tuple of int
        Runs with events: the ids of the columns of ``u`` (every area ever present).
    events : list of dict
        Runs with events: ``{time, action, area, accepted, reason, redesigned, design_time,
        note, rebuilt}`` per event, in processing order.
    plant : str
        The plant that ran (``"exact"``, ``"cvodes"``, ... or a plant object's ``name``).
    failure : StepFailure or None
        Why the run ended before ``Tsim`` (:mod:`pnsmpc.sim.checks`): a rejected controller
        step or a plant that could not advance. The arrays then hold NaN from that step on,
        ``status`` and ``path`` the steps that ran, and ``eta``, ``phi`` are NaN.
    """

    name: str
    scheme: str
    controller: str
    x: np.ndarray
    u: np.ndarray
    load: np.ndarray
    xO: np.ndarray
    uO: np.ndarray
    eta: float
    phi: float
    status: list[str]
    path: list[str]
    solve_time: np.ndarray
    Ts: float = 1.0
    N: int = 15
    setup: dict[str, np.ndarray] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)
    communication: StepCommunication | None = None
    present: np.ndarray | None = None
    area_ids: tuple[int, ...] = ()
    events: list[dict[str, Any]] = field(default_factory=list)
    plant: str = "exact"
    failure: StepFailure | None = None

    def __eq__(self, other: object) -> bool:
        """Equal fields, arrays element by element, NaN equal to NaN
        (:func:`pnsmpc.control.protocol.equal_values`)."""
        return equal_values(self, other) if isinstance(other, SimulationResult) else NotImplemented

    @property
    def Tsim(self) -> int:
        return self.u.shape[0]

    @property
    def complete(self) -> bool:
        """True when the run reached ``Tsim`` (no :attr:`failure`)."""
        return self.failure is None

    @property
    def all_optimal(self) -> bool:
        """True when the run is complete and every step was solved to optimality."""
        return self.complete and all(s == "optimal" for s in self.status)


@dataclass(eq=False)
class StepCommunication:
    """Per-step records of a distributed controller (its ``ControlStep.extras``).

    Attributes
    ----------
    iterations, rounds : ndarray of int, shape (Tsim,)
    messages, floats : ndarray of int, shape (Tsim, M)
        Messages and floats each area sent at each step.
    area_times : ndarray, shape (Tsim, M)
        Each area's compute time at each step [s].
    stop : list of str
        Why each step's iteration stopped (``"converged"``, ``"max_iterations"``, ...).
    """

    iterations: np.ndarray
    rounds: np.ndarray
    messages: np.ndarray
    floats: np.ndarray
    area_times: np.ndarray
    stop: list[str]

    def __eq__(self, other: object) -> bool:
        return equal_values(self, other) if isinstance(other, StepCommunication) else NotImplemented

    @classmethod
    def from_extras(cls, extras: list[dict[str, Any]], M: int) -> StepCommunication | None:
        """Collect the records from each step's extras; None when no step reports ``iterations``."""
        if not any("iterations" in e for e in extras):
            return None

        def rows(key: str, dtype) -> np.ndarray:
            return np.array([np.broadcast_to(np.asarray(e.get(key, 0), dtype=dtype), (M,)) for e in extras])

        return cls(iterations=np.array([int(e.get("iterations", 0)) for e in extras]),
                   rounds=np.array([int(e.get("rounds", 0)) for e in extras]),
                   messages=rows("messages", int), floats=rows("floats", int),
                   area_times=rows("area_times", float), stop=[str(e.get("stop", "")) for e in extras])


def _signal(values: np.ndarray, time: np.ndarray, with_label: bool) -> dict[str, Any]:
    signals: dict[str, Any] = {"values": values, "dimensions": np.array([[values.shape[1]]], dtype=float)}
    if with_label:
        signals["label"] = ""
    out: dict[str, Any] = {"time": time.reshape(1, -1).astype(float), "signals": signals}
    if with_label:
        out["blockName"] = "simulatorPNS/To Workspace"
    return out


def result_to_mat_dict(result: SimulationResult) -> dict[str, Any]:
    """The variables of the ``.mat`` file, as a dict for :func:`scipy.io.savemat`."""
    T = result.Tsim
    data: dict[str, Any] = {name: np.asarray(value, dtype=float) for name, value in result.setup.items()}
    data.update({
        "Ts": np.array([[result.Ts]]), "N": np.array([[float(result.N)]]), "Tsim": np.array([[float(T)]]),
        "xO": result.xO, "uO": result.uO, "eta": np.array([[result.eta]]), "Phi": np.array([[result.phi]]),
        "x": _signal(result.x, np.arange(T + 1), True),
        "deltaPref": _signal(result.u, np.arange(T), False),
        "deltaPload": _signal(result.load, np.arange(T), False),
        "solveTime": result.solve_time.reshape(-1, 1),
        "status": np.array(result.status, dtype=object).reshape(-1, 1),
        "path": np.array(result.path, dtype=object).reshape(-1, 1),
        "scenario": result.name, "discretization": result.scheme, "controller": result.controller,
        "plant": result.plant,
    })
    if result.failure is not None:
        f = result.failure
        data["failure"] = {"step": float(f.step), "kind": f.kind, "detail": f.detail, "traceback": f.traceback}
    if result.communication is not None:
        c = result.communication
        data.update(iterations=c.iterations.reshape(-1, 1).astype(float), rounds=c.rounds.reshape(-1, 1).astype(float),
                    messages=c.messages.astype(float), floats=c.floats.astype(float), areaTimes=c.area_times,
                    stop=np.array(c.stop, dtype=object).reshape(-1, 1))
    if result.present is not None:
        data.update(present=np.asarray(result.present, dtype=float),
                    areaIds=np.array(result.area_ids, dtype=float).reshape(1, -1),
                    events=_events_struct(result.events))
    return data


def _events_struct(events: list[dict[str, Any]]) -> np.ndarray:
    """The event records as a MATLAB struct array (``redesigned`` a row of area ids)."""
    keys = ("time", "action", "area", "accepted", "reason", "redesigned", "design_time", "note", "rebuilt")
    out = np.zeros((1, len(events)), dtype=[(k, object) for k in keys])
    for n, e in enumerate(events):
        for k in keys:
            value = e.get(k, "")
            if k == "redesigned":
                value = np.array(value, dtype=float).reshape(1, -1)
            elif k in ("accepted", "rebuilt"):
                value = bool(value)
            elif value is None:
                value = ""
            out[0, n][k] = value
    return out


def save_mat(result: SimulationResult, path: str | os.PathLike) -> None:
    """Write a result as a ``dataSim.mat``-style file, atomically.

    Parameters
    ----------
    result : SimulationResult
    path : str or path-like
        Target file; written through a temporary file in the same folder, so an
        interrupted write leaves no partial file.
    """
    with atomic_path(path) as tmp:
        sio.savemat(tmp, result_to_mat_dict(result), do_compression=True, oned_as="column")


def _get(data: dict, name: str, path: str) -> Any:
    if name not in data:
        raise ResultFileError(f"{path}: variable {name!r} is missing")
    return data[name]


def _values(data: dict, name: str, path: str) -> np.ndarray:
    value = _get(data, name, path)
    try:
        return np.asarray(value[0, 0]["signals"][0, 0]["values"], dtype=float)
    except (IndexError, KeyError, ValueError, TypeError) as exc:
        raise ResultFileError(f"{path}: {name}.signals.values: expected a structure with time, "
                              f"found {type(value).__name__}") from exc


def _text(data: dict, name: str) -> str:
    value = np.asarray(data.get(name, ""))
    return str(value.ravel()[0]) if value.size else ""


def _strings(data: dict, name: str, count: int) -> list[str]:
    if name not in data:
        return [""] * count
    return [str(np.asarray(s).ravel()[0]) if np.asarray(s).size else "" for s in np.asarray(data[name]).ravel()]


def load_mat(path: str | os.PathLike) -> SimulationResult:
    """Read a result written by :func:`save_mat` (or a reference ``dataSim.mat``).

    Raises
    ------
    ResultFileError
        If the file cannot be read or a required variable is missing or malformed.
    """
    p = str(path)
    try:
        data = sio.loadmat(p)
    except (OSError, ValueError) as exc:
        raise ResultFileError(f"{p}: cannot read a .mat file ({exc})") from exc
    x, u, load = _values(data, "x", p), _values(data, "deltaPref", p), _values(data, "deltaPload", p)
    T = u.shape[0]
    if x.shape[0] != T + 1 or load.shape[0] != T:
        raise ResultFileError(f"{p}: x has {x.shape[0]} rows and deltaPload {load.shape[0]} "
                              f"but should have {T + 1} and {T} (deltaPref has {T})")
    return SimulationResult(
        name=_text(data, "scenario"), scheme=_text(data, "discretization"), controller=_text(data, "controller"),
        x=x, u=u, load=load,
        xO=np.asarray(_get(data, "xO", p), dtype=float), uO=np.asarray(_get(data, "uO", p), dtype=float),
        eta=float(_get(data, "eta", p)[0, 0]), phi=float(_get(data, "Phi", p)[0, 0]),
        status=_strings(data, "status", T), path=_strings(data, "path", T),
        solve_time=np.asarray(data.get("solveTime", np.full((T, 1), np.nan)), dtype=float).ravel(),
        Ts=float(_get(data, "Ts", p)[0, 0]), N=int(_get(data, "N", p)[0, 0]),
        setup={name: np.asarray(data[name], dtype=float) for name in SETUP_NAMES if name in data},
        plant=_text(data, "plant") or "exact", failure=_failure(data),
        communication=_communication(data, p, u.shape[1]),
        **_event_fields(data, p, T, u.shape[1]),
    )


def _communication(data: dict, path: str, M: int) -> StepCommunication | None:
    """The distributed controller's per-step records (None when the file has none)."""
    if "iterations" not in data:
        return None
    steps = np.asarray(data["iterations"]).size

    def rows(name: str, dtype) -> np.ndarray:
        value = np.asarray(_get(data, name, path), dtype=float)
        if value.size != steps * M:
            raise ResultFileError(f"{path}: {name} has shape {value.shape} but should be {(steps, M)}")
        return value.reshape(steps, M).astype(dtype)

    return StepCommunication(
        iterations=np.asarray(data["iterations"], dtype=float).ravel().astype(int),
        rounds=np.asarray(_get(data, "rounds", path), dtype=float).ravel().astype(int),
        messages=rows("messages", int), floats=rows("floats", int), area_times=rows("areaTimes", float),
        stop=_strings(data, "stop", steps))


def _failure(data: dict) -> StepFailure | None:
    if "failure" not in data:
        return None
    item = np.asarray(data["failure"]).ravel()[0]

    def text(name: str) -> str:
        value = np.asarray(item[name]).ravel()
        return str(value[0]) if value.size else ""

    return StepFailure(step=int(np.asarray(item["step"]).ravel()[0]), kind=text("kind"), detail=text("detail"),
                       traceback=text("traceback"))


def _event_fields(data: dict, path: str, T: int, M: int) -> dict[str, Any]:
    """``present``, ``area_ids`` and ``events`` of a run with events (nothing for a fixed network)."""
    if "present" not in data:
        return {}
    present = np.asarray(data["present"]).astype(bool)
    if present.shape != (T + 1, M):
        raise ResultFileError(f"{path}: present has shape {present.shape} but should be {(T + 1, M)}")
    ids = tuple(int(a) for a in np.asarray(_get(data, "areaIds", path)).ravel())
    raw = np.asarray(data.get("events", np.zeros((1, 0))))
    events = []
    for item in raw.ravel():
        rec = {}
        for k in item.dtype.names:
            value = np.asarray(item[k]).ravel()
            if k == "redesigned":
                rec[k] = [int(a) for a in value]
            elif k in ("action", "reason", "note"):
                rec[k] = str(value[0]) if value.size else ""
            elif k in ("accepted", "rebuilt"):
                rec[k] = bool(value[0])
            else:
                rec[k] = value[0].item() if value.size else None
        rec["time"], rec["area"] = int(rec["time"]), int(rec["area"])
        events.append(rec)
    return {"present": present, "area_ids": ids, "events": events}
