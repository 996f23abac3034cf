"""Read and write network description files (TOML).

Format (tables are counted from 1 in error messages, e.g. ``area[2].H``)::

    name = "scenario1"          # required
    Ts = 1.0                    # sampling time [s], default 1.0
    Tsim = 100                  # simulation length in samples, default 100
    [[area]]                    # one table per area, in state order
    id = 1                      # integer, unique
    H = 12.0                    # inertia constant [s], > 0
    R = 0.05                    # speed regulation, > 0
    D = 0.7                     # load damping, >= 0
    Tt = 0.65                   # prime-mover time constant [s], > 0
    Tg = 0.1                    # governor time constant [s], > 0
    theta_max = 0.1             # |dtheta| bound, > 0, default 0.1
    u_max = 0.5                 # |dP_ref| bound, > 0
    [[tie]]
    between = [1, 2]            # two distinct existing area ids; one tie per pair
    P = 4.0                     # > 0
    [[load_step]]
    time = 5                    # integer sample, 0 <= time < Tsim
    area = 1
    level = 0.15                # absolute load level of the area from `time` on
    [[event]]                   # optional timed events (pnsmpc.network.events)
    time = 50                   # integer sample, 0 < time < Tsim
    action = "plug_in"          # or "unplug"
    area = 5
    [mpc]                       # optional; defaults are the benchmark's
    N = 15
    Q = [500.0, 0.01, 0.01, 10.0]
    R = 10.0
    [plant]                     # optional imperfections of the simulated plant, all off by default
    coupling = "nonlinear"      # tie power P_ij sin(dtheta_i - dtheta_j); default "linear"
    rate_limit = 0.0017         # |d dPm/dt| <= rate_limit [p.u./s] in every area, > 0; default none
    deadband = 0.0005           # governor deadband on domega [p.u.], >= 0; default 0
    [[plant.area]]              # optional per-area overrides (pnsmpc.network.plant_options)
    id = 2                      # an existing area id, one table per area
    rate_limit = 0.1            # and/or deadband

The controllers are designed on the linear model whatever ``[plant]`` says; the plant they
run on is :mod:`pnsmpc.model.nonideal` when an imperfection acts.

Every malformed file raises :class:`~pnsmpc.errors.NetworkFileError` naming the file,
the field, what was expected and what was found. Unknown keys are errors.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from pnsmpc.errors import NetworkError, NetworkFileError
from pnsmpc.io.atomic import write_text_atomic
from pnsmpc.network.events import Event
from pnsmpc.network.network import Area, LoadStep, MpcSettings, Network, TieLine
from pnsmpc.network.plant_options import AreaPlantOptions, PlantOptions

_REQUIRED, _OPTIONAL = True, False
_TOP = {"name": _REQUIRED, "Ts": _OPTIONAL, "Tsim": _OPTIONAL, "area": _REQUIRED,
        "tie": _OPTIONAL, "load_step": _OPTIONAL, "mpc": _OPTIONAL, "event": _OPTIONAL, "plant": _OPTIONAL}
_AREA = {"id": _REQUIRED, "H": _REQUIRED, "R": _REQUIRED, "D": _REQUIRED, "Tt": _REQUIRED,
         "Tg": _REQUIRED, "theta_max": _OPTIONAL, "u_max": _REQUIRED}
_TIE = {"between": _REQUIRED, "P": _REQUIRED}
_STEP = {"time": _REQUIRED, "area": _REQUIRED, "level": _REQUIRED}
_EVENT = {"time": _REQUIRED, "action": _REQUIRED, "area": _REQUIRED}
_MPC = {"N": _OPTIONAL, "Q": _OPTIONAL, "R": _OPTIONAL}
_PLANT = {"coupling": _OPTIONAL, "rate_limit": _OPTIONAL, "deadband": _OPTIONAL, "area": _OPTIONAL}
_PLANT_AREA = {"id": _REQUIRED, "rate_limit": _OPTIONAL, "deadband": _OPTIONAL}


class _Reader:
    """Typed access to a parsed TOML table, raising errors that name the field."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, field: str | None, detail: str) -> NetworkFileError:
        return NetworkFileError(self.path, field, detail)

    def check_keys(self, table: Any, spec: dict[str, bool], where: str) -> None:
        if not isinstance(table, dict):
            raise self.fail(where or None, f"expected a table, found {_kind(table)}")
        prefix = f"{where}." if where else ""
        for key in table:
            if key not in spec:
                allowed = ", ".join(spec)
                raise self.fail(f"{prefix}{key}", f"unknown key (expected one of: {allowed})")
        for key, required in spec.items():
            if required and key not in table:
                raise self.fail(f"{prefix}{key}", "required field is missing")

    def number(self, table: dict, key: str, where: str, default: float | None = None) -> float:
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(_join(where, key), f"expected a number, found {_kind(value)}")
        return float(value)

    def integer(self, table: dict, key: str, where: str, default: int | None = None) -> int:
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(_join(where, key), f"expected an integer, found {_kind(value)}")
        return value

    def tables(self, doc: dict, key: str) -> list:
        value = doc.get(key, [])
        if not isinstance(value, list):
            raise self.fail(key, f"expected an array of tables [[{key}]], found {_kind(value)}")
        return value


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _kind(value: Any) -> str:
    if value is None:
        return "nothing"
    return f"{type(value).__name__} {value!r}"


def _parse_area(r: _Reader, t: Any, where: str) -> Area:
    r.check_keys(t, _AREA, where)
    return Area(id=r.integer(t, "id", where), H=r.number(t, "H", where), R=r.number(t, "R", where),
                D=r.number(t, "D", where), Tt=r.number(t, "Tt", where), Tg=r.number(t, "Tg", where),
                u_max=r.number(t, "u_max", where), theta_max=r.number(t, "theta_max", where, 0.1))


def _parse_tie(r: _Reader, t: Any, where: str) -> TieLine:
    r.check_keys(t, _TIE, where)
    ends = t["between"]
    if (not isinstance(ends, list) or len(ends) != 2
            or any(isinstance(e, bool) or not isinstance(e, int) for e in ends)):
        raise r.fail(f"{where}.between", f"expected two integer area ids, found {_kind(ends)}")
    return TieLine(between=(ends[0], ends[1]), P=r.number(t, "P", where))


def _parse_step(r: _Reader, t: Any, where: str) -> LoadStep:
    r.check_keys(t, _STEP, where)
    return LoadStep(time=r.integer(t, "time", where), area=r.integer(t, "area", where),
                    level=r.number(t, "level", where))


def _parse_event(r: _Reader, t: Any, where: str) -> Event:
    r.check_keys(t, _EVENT, where)
    action = t["action"]
    if not isinstance(action, str):
        raise r.fail(f"{where}.action", f"expected a string (plug_in or unplug), found {_kind(action)}")
    return Event(time=r.integer(t, "time", where), action=action, area=r.integer(t, "area", where))


def _parse_mpc(r: _Reader, t: Any) -> MpcSettings:
    r.check_keys(t, _MPC, "mpc")
    default = MpcSettings()
    Q = t.get("Q", list(default.Q))
    if not isinstance(Q, list) or len(Q) != 4:
        raise r.fail("mpc.Q", f"expected an array of 4 numbers, found {_kind(Q)}")
    q = tuple(r.number({f"Q[{k}]": v}, f"Q[{k}]", "mpc") for k, v in enumerate(Q))
    return MpcSettings(N=r.integer(t, "N", "mpc", default.N), Q=q, R=r.number(t, "R", "mpc", default.R))


def _optional_number(r: _Reader, t: dict, key: str, where: str) -> float | None:
    return r.number(t, key, where) if key in t else None


def _parse_plant(r: _Reader, t: Any) -> PlantOptions:
    r.check_keys(t, _PLANT, "plant")
    coupling = t.get("coupling", "linear")
    if not isinstance(coupling, str):
        raise r.fail("plant.coupling", f"expected a string (linear or nonlinear), found {_kind(coupling)}")
    overrides = t.get("area", [])
    if not isinstance(overrides, list):
        raise r.fail("plant.area", f"expected an array of tables [[plant.area]], found {_kind(overrides)}")
    areas = []
    for k, o in enumerate(overrides, 1):
        where = f"plant.area[{k}]"
        r.check_keys(o, _PLANT_AREA, where)
        areas.append(AreaPlantOptions(id=r.integer(o, "id", where), rate_limit=_optional_number(r, o, "rate_limit", where),
                                      deadband=_optional_number(r, o, "deadband", where)))
    return PlantOptions(coupling=coupling, rate_limit=_optional_number(r, t, "rate_limit", "plant"),
                        deadband=r.number(t, "deadband", "plant", 0.0), areas=tuple(areas))


def network_from_dict(doc: dict, path: str = "<network>") -> Network:
    """Build a :class:`Network` from a parsed TOML document, validating every field.

    Raises
    ------
    NetworkFileError
    """
    r = _Reader(str(path))
    r.check_keys(doc, _TOP, "")
    name = doc["name"]
    if not isinstance(name, str) or not name:
        raise r.fail("name", f"expected a non-empty string, found {_kind(name)}")
    areas = tuple(_parse_area(r, t, f"area[{k}]") for k, t in enumerate(r.tables(doc, "area"), 1))
    ties = tuple(_parse_tie(r, t, f"tie[{k}]") for k, t in enumerate(r.tables(doc, "tie"), 1))
    steps = tuple(_parse_step(r, t, f"load_step[{k}]") for k, t in enumerate(r.tables(doc, "load_step"), 1))
    events = tuple(_parse_event(r, t, f"event[{k}]") for k, t in enumerate(r.tables(doc, "event"), 1))
    mpc = _parse_mpc(r, doc["mpc"]) if "mpc" in doc else MpcSettings()
    plant = _parse_plant(r, doc["plant"]) if "plant" in doc else PlantOptions()
    try:
        return Network(name=name, areas=areas, ties=ties, load_steps=steps, Ts=r.number(doc, "Ts", "", 1.0),
                       Tsim=r.integer(doc, "Tsim", "", 100), mpc=mpc, events=events, plant=plant)
    except NetworkFileError:
        raise
    except NetworkError as exc:
        raise NetworkFileError(str(path), exc.field, exc.detail) from exc


def read_network(path: str | os.PathLike) -> Network:
    """Read a network description file.

    Parameters
    ----------
    path : str or path-like
        A TOML file in the format above.

    Returns
    -------
    Network

    Raises
    ------
    NetworkFileError
        If the file cannot be read, is not TOML, or any field is malformed.
    """
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise NetworkFileError(str(path), None, f"cannot read the file ({exc.__class__.__name__}: {exc})") from exc
    return network_from_text(text, str(path))


def network_from_text(text: str, path: str = "<network>") -> Network:
    """Parse the TOML text of a network description (``path`` is used in messages)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise NetworkFileError(path, None, f"expected valid TOML, found a syntax error: {exc}") from exc
    return network_from_dict(doc, path)


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def network_to_text(network: Network) -> str:
    """TOML text of a network, read back by :func:`network_from_text` to an equal Network."""
    lines = [f"name = {_toml_value(network.name)}", f"Ts = {network.Ts!r}", f"Tsim = {network.Tsim}", ""]
    for a in network.areas:
        lines += ["[[area]]", f"id = {a.id}"]
        lines += [f"{k} = {float(getattr(a, k))!r}" for k in ("H", "R", "D", "Tt", "Tg", "theta_max", "u_max")]
        lines.append("")
    for t in network.ties:
        lines += ["[[tie]]", f"between = {_toml_value(list(t.between))}", f"P = {float(t.P)!r}", ""]
    for s in network.load_steps:
        lines += ["[[load_step]]", f"time = {s.time}", f"area = {s.area}", f"level = {float(s.level)!r}", ""]
    for e in network.events:
        lines += ["[[event]]", f"time = {e.time}", f"action = {_toml_value(e.action)}", f"area = {e.area}", ""]
    m = network.mpc
    lines += ["[mpc]", f"N = {m.N}", f"Q = {_toml_value([float(q) for q in m.Q])}", f"R = {float(m.R)!r}", ""]
    if network.plant != PlantOptions():
        lines += _plant_lines(network.plant)
    return "\n".join(lines)


def _plant_lines(p: PlantOptions) -> list[str]:
    """The ``[plant]`` table of these options (``rate_limit`` and the overrides' keys only when set)."""
    lines = ["[plant]", f"coupling = {_toml_value(p.coupling)}", f"deadband = {float(p.deadband)!r}"]
    lines += [f"rate_limit = {float(p.rate_limit)!r}"] if p.rate_limit is not None else []
    for o in p.areas:
        lines += ["", "[[plant.area]]", f"id = {o.id}"]
        lines += [f"{k} = {float(getattr(o, k))!r}" for k in ("rate_limit", "deadband") if getattr(o, k) is not None]
    return lines + [""]


def write_network(network: Network, path: str | os.PathLike) -> None:
    """Write a network description file atomically (no half-written file survives)."""
    write_text_atomic(Path(path), network_to_text(network))
