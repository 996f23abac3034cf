"""Loading an ANDES case: resolve the name, load quietly, check the devices, solve the power flow.

A case is a file path or the name of a case bundled with ANDES (``andes.get_case``, e.g.
``kundur/kundur_full.xlsx``); a PSS/E ``.raw`` takes its dynamic data from ``addfile``
(a ``.dyr``). ANDES reports through the ``andes`` logger; :func:`andes_messages` keeps
those records (nothing is printed) so that a failure is raised with ANDES's own message.

Devices (:func:`check_devices`): the machines ``GENCLS`` and ``GENROU``, the governors
``TGOV1``, ``TGOV1N`` and ``IEEEG1``, and the network (buses, lines, loads ``PQ``, static
generators, shunts, areas) are represented by the reduction. Exciters and power system
stabilizers are accepted: they act on the field voltage, so on the area's frequency only
through the loads' voltage dependence and the machines' electrical power, which the
reduction neglects (they stay in the ANDES plant). Measurement and calculation devices
(bus frequency, PMU, COI, ACE) and timed events (``Toggle``, ``Fault``, ``Alter``) do not
change the grid's dynamics; the events are disabled in the plant by :func:`disable_events`.
Any other device with entries (another governor, machine, dynamic load, renewable, motor,
switched shunt, ...) is refused with :class:`UnsupportedDeviceError` naming it.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path

import andes
import numpy as np

from experiments.andes.errors import AndesCaseError, UnsupportedDeviceError

__all__ = [
    "GOVERNOR_MODELS",
    "MACHINE_MODELS",
    "andes_messages",
    "check_devices",
    "disable_events",
    "load_case",
    "resolve_case",
]

MACHINE_MODELS = ("GENCLS", "GENROU")
GOVERNOR_MODELS = ("TGOV1", "TGOV1N", "IEEEG1")
_NETWORK_MODELS = ("Bus", "Line", "PQ", "PV", "Slack", "Shunt", "Area", "Summary", "Output")
_PASSIVE_GROUPS = ("Exciter", "PSS", "FreqMeasurement", "PhasorMeasurement", "Calculation", "TimedEvent")


@contextlib.contextmanager
def andes_messages() -> Iterator[list[str]]:
    """Collect ANDES's log messages (warning and above) instead of printing them.

    While the context is open, the ``andes`` logger writes only to the yielded list
    (its own handlers and propagation are restored on exit).
    """
    messages: list[str] = []

    class _Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            messages.append(record.getMessage())

    logger = logging.getLogger("andes")
    saved = (logger.handlers[:], logger.propagate, logger.level)
    keep = _Keep(logging.WARNING)
    logger.handlers[:] = [keep]
    logger.propagate = False
    logger.setLevel(logging.WARNING)
    try:
        yield messages
    finally:
        handlers, propagate, level = saved
        logger.handlers[:] = handlers
        logger.propagate = propagate
        logger.setLevel(level)


def resolve_case(case: str | Path) -> Path:
    """The file of ``case``: an existing path, else a case bundled with ANDES.

    Raises
    ------
    AndesCaseError
        If it is neither.
    """
    path = Path(case)
    if path.is_file():
        return path
    try:
        return Path(andes.get_case(str(case)))
    except (FileNotFoundError, OSError) as exc:
        raise AndesCaseError(str(case), "expected a case file or the name of a case bundled with ANDES "
                                        "(andes.get_case), found neither") from exc


def _last(messages: list[str], fallback: str) -> str:
    return messages[-1].strip().splitlines()[0] if messages else fallback


def _andes_call(case, expected: str, call):
    """``call()``, an exception inside ANDES re-raised as :class:`AndesCaseError` naming the case."""
    try:
        return call()
    except Exception as exc:  # ANDES's readers, setup and solvers raise what their parts raise
        raise AndesCaseError(str(case), f"expected {expected}, found {type(exc).__name__}: {exc}") from exc


def load_case(case: str | Path, addfile: str | Path | None = None, *, constant_power: bool = False):
    """Load a case, check its devices and solve its power flow.

    Parameters
    ----------
    case : str or path
        A case file or the name of a bundled case (:func:`resolve_case`).
    addfile : str or path, optional
        Dynamic data of a PSS/E ``.raw`` case (its ``.dyr``).
    constant_power : bool
        Keep the loads' active power constant in the time-domain simulation
        (``PQ.config.p2p = 1``; reactive power stays constant-impedance, ``q2z = 1``).
        ANDES's default converts both to constant impedance.

    Returns
    -------
    andes.system.System
        Set up, power flow solved, no output files.

    Raises
    ------
    AndesCaseError
        If the case or ``addfile`` cannot be read or set up, or the power flow does not
        converge (the message is ANDES's own).
    UnsupportedDeviceError
        For a device the reduction does not represent (:func:`check_devices`).
    """
    path = resolve_case(case)
    if addfile is not None and not Path(addfile).is_file():
        raise AndesCaseError(str(addfile), "expected the dynamic data file (--addfile), found no such file")
    with andes_messages() as messages, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # ANDES's readers call deprecated pandas API
        ss = _andes_call(case, "a readable ANDES case", lambda: andes.load(
            str(path), addfile=None if addfile is None else str(addfile), setup=False, no_output=True,
            default_config=True))
        if ss is None:
            raise AndesCaseError(str(case), f"expected a readable ANDES case: {_last(messages, 'load failed')}")
        if constant_power:
            ss.PQ.config.p2p, ss.PQ.config.p2i, ss.PQ.config.p2z = 1.0, 0.0, 0.0
        ss.TDS.config.no_tqdm = 1
        if not _andes_call(case, "a case ANDES can set up", ss.setup):
            raise AndesCaseError(str(case), f"expected a case ANDES can set up: {_last(messages, 'setup failed')}")
        check_devices(ss, str(case))
        _andes_call(case, "a power flow", ss.PFlow.run)
        if not ss.PFlow.converged:
            raise AndesCaseError(str(case), "expected a converged power flow: "
                                            f"{_last(messages, 'the power flow did not converge')}")
    return ss


def check_devices(ss, case: str) -> None:
    """Refuse a device that changes the frequency dynamics and that the reduction does not represent.

    Raises
    ------
    UnsupportedDeviceError
        Naming the model and the idx of its first device.
    """
    allowed = set(MACHINE_MODELS) | set(GOVERNOR_MODELS) | set(_NETWORK_MODELS)
    first = ("SynGen", "TurbineGov")  # name an unknown machine or governor before anything else
    for name, model in sorted(ss.models.items(), key=lambda item: item[1].group not in first):
        if model.n and name not in allowed and model.group not in _PASSIVE_GROUPS:
            raise UnsupportedDeviceError(
                case, name, model.idx.v[0],
                f"expected machines {'/'.join(MACHINE_MODELS)}, governors {'/'.join(GOVERNOR_MODELS)}, "
                f"the network, exciters, stabilizers and measurements, found {name} (group {model.group}) "
                f"{model.idx.v[0]!r}")
    machines = {idx for m in MACHINE_MODELS for idx, u in zip(getattr(ss, m).gen.v, getattr(ss, m).u.v) if u}
    for name in ("PV", "Slack"):
        model = getattr(ss, name)
        bare = [idx for idx, u in zip(model.idx.v, model.u.v) if u and idx not in machines]
        if bare:
            raise UnsupportedDeviceError(case, name, bare[0], f"expected a machine on every static generator, "
                                                              f"found {name} {bare[0]!r} without one")


def disable_events(ss) -> None:
    """Switch off the case's timed events (``Toggle``, ``Fault``, ``Alter``) before a simulation."""
    for model in ss.models.values():
        if model.group == "TimedEvent" and model.n:
            model.u.v[:] = np.zeros(model.n)
