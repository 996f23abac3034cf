"""One way from a network to a controller: :func:`make_controller`.

Everything a controller is built from comes from the :class:`~pnsmpc.network.network.Network`:
the model (``discretize(continuous_model(network), discretization, network.Ts)``), the
horizon and weights (the network's ``[mpc]``: ``N``, ``Q``, ``R``), the bounds
(``theta_max``, ``u_max``) and, for ``mpc="full"``/``"diag"``, the certified terminal design
(:func:`pnsmpc.mpc.terminal.terminal_design`, with the input margin of the run's loads). This
module is the only place where these choices are made; the sweep, the Monte Carlo studies,
the benchmarks and the tests all go through it.

Every controller it returns carries ``.spec`` (:class:`~pnsmpc.control.protocol.ControllerSpec`),
which :func:`pnsmpc.simulate_closed_loop` reads, so the saved results record what was run.

Controller kinds: ``"centralized"`` (:class:`~pnsmpc.control.centralized.CentralizedMpc`, or
:class:`~pnsmpc.control.sparse.SparseMpc` for large zero-terminal problems), the local
controllers of :mod:`pnsmpc.distributed` (:data:`DISTRIBUTED_KINDS`), and a user's factory
``"package.module:factory"``.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from typing import Any

import numpy as np

from pnsmpc.control.agc import AgcController, AgcOptions
from pnsmpc.control.preflight import check_network, trace_nonfinite
from pnsmpc.control.protocol import Controller, ControllerSpec
from pnsmpc.distributed.admm import AdmmMpc, AdmmOptions
from pnsmpc.distributed.decentralized import DecentralizedMpc, DecentralizedOptions
from pnsmpc.distributed.jacobi import JacobiMpc, JacobiOptions
from pnsmpc.distributed.pnp_dempc import PnpDempc, PnpOptions
from pnsmpc.errors import ControllerConfigError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import SCHEMES, DiscreteModel, discretize
from pnsmpc.mpc.problem import mpc_problem
from pnsmpc.mpc.terminal import MPC_NAMES, terminal_design
from pnsmpc.network.events import network_at
from pnsmpc.network.network import Network

__all__ = ["CENTRALIZED_OPTIONS", "DISTRIBUTED_KINDS", "MPC_NAMES", "event_options", "formulation",
           "make_controller", "options_type", "supported_mpc"]

CENTRALIZED_OPTIONS = ("cache_size", "max_map_tries", "tol")
"""Keys accepted in ``options`` by the centralized controller (keywords of CentralizedMpc;
the sparse formulation takes ``tol`` only)."""

CENTRALIZED_GUARANTEES = {
    "full": "recursive feasibility and asymptotic stability (terminal set)",
    "diag": "recursive feasibility and asymptotic stability (terminal set)",
    "zero": "recursive feasibility and asymptotic stability (zero terminal constraint)",
}

_DISTRIBUTED = {  # kind: (class, options dataclass, supported terminal designs)
    "decentralized": (DecentralizedMpc, DecentralizedOptions, ("zero", "diag")),
    "jacobi": (JacobiMpc, JacobiOptions, ("zero", "diag")),
    "admm": (AdmmMpc, AdmmOptions, ("zero", "diag")),
    "pnp-dempc": (PnpDempc, PnpOptions, ("diag",)),  # always its own local terminal ingredients
    "agc": (AgcController, AgcOptions, ("zero",)),  # no terminal ingredients: a feedback law
}
DISTRIBUTED_KINDS = tuple(_DISTRIBUTED)
"""The local controllers by the name ``make_controller`` takes: those of :mod:`pnsmpc.distributed`
and the conventional AGC baseline (:mod:`pnsmpc.control.agc`)."""


def _check_kind(kind: str) -> None:
    if kind not in _DISTRIBUTED:
        raise ControllerConfigError(f"controller: expected 'centralized', one of {', '.join(DISTRIBUTED_KINDS)} "
                                    f"or 'package.module:factory', found {kind!r}")


def _check_names(network: Network, discretization: str, mpc: str, controller: str) -> None:
    if not isinstance(network, Network):
        raise ControllerConfigError(f"network: expected a pnsmpc.Network, found {type(network).__name__}")
    if discretization not in SCHEMES:
        raise ControllerConfigError(
            f"discretization: expected one of {', '.join(SCHEMES)}, found {discretization!r}")
    if mpc not in MPC_NAMES:
        raise ControllerConfigError(f"mpc: expected one of {', '.join(MPC_NAMES)}, found {mpc!r}")
    if not isinstance(controller, str) or not controller:
        raise ControllerConfigError(f"controller: expected a non-empty name, found {controller!r}")


def _user_factory(path: str) -> Any:
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ControllerConfigError(f"controller: expected 'package.module:factory', found {path!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ControllerConfigError(f"controller {path!r}: cannot import module {module_name!r} "
                                    f"({type(exc).__name__}: {exc})") from exc
    try:
        factory = getattr(module, attr)
    except AttributeError as exc:
        raise ControllerConfigError(f"controller {path!r}: module {module_name!r} has no attribute "
                                    f"{attr!r}") from exc
    if not callable(factory):
        raise ControllerConfigError(f"controller {path!r}: {attr!r} is a {type(factory).__name__}, "
                                    "expected a callable factory(network, model, options)")
    return factory


def supported_mpc(controller: str) -> tuple[str, ...]:
    """The terminal designs ``controller`` can be built with; validates the name first.

    Parameters
    ----------
    controller : str
        ``"centralized"``, a distributed kind or ``"package.module:factory"`` (imported
        here, so a bad path fails now; a user factory is offered every design).

    Returns
    -------
    tuple of str
        A subset of :data:`MPC_NAMES`.

    Raises
    ------
    ControllerConfigError
        For an unknown controller or a user factory that cannot be imported.
    """
    if not isinstance(controller, str) or not controller:
        raise ControllerConfigError(f"controller: expected a non-empty name, found {controller!r}")
    if controller == "centralized":
        return MPC_NAMES
    if ":" in controller:
        _user_factory(controller)
        return MPC_NAMES
    _check_kind(controller)
    return _DISTRIBUTED[controller][2]


def options_type(kind: str) -> type:
    """The options dataclass of the distributed ``kind``."""
    _check_kind(kind)
    return _DISTRIBUTED[kind][1]


def event_options(kind: str, mpc: str) -> dict | None:
    """Options ``kind`` needs to redesign locally on a network with events, or None.

    ``admm --mpc diag`` takes the area-by-area terminal synthesis
    (``terminal_synthesis="distributed"``): with the whole network's LMI (its default on a
    fixed network) every event redesigns every area. Other kinds need nothing.
    """
    if kind == "centralized" or ":" in kind:
        return None
    _check_kind(kind)
    return {"terminal_synthesis": "distributed"} if (kind, mpc) == ("admm", "diag") else None


def formulation(network: Network, mpc: str) -> str:
    """``"condensed"`` or ``"sparse"``: the centralized formulation for this network's size
    (:func:`pnsmpc.control.sparse.choose_formulation`; the ellipsoid terminal is condensed)."""
    from pnsmpc.control.sparse import choose_formulation

    return choose_formulation(network.n_states, network.mpc.N, mpc)


def _centralized_options(options: dict | None) -> dict:
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ControllerConfigError(f"options: expected a dict, found {type(options).__name__}")
    unknown = sorted(set(options) - set(CENTRALIZED_OPTIONS))
    if unknown:
        raise ControllerConfigError(f"options: unknown key(s) {unknown} for the centralized controller; "
                                    f"expected some of {list(CENTRALIZED_OPTIONS)}")
    return dict(options)


def _centralized(network: Network, model: DiscreteModel, mpc: str, solver: str, options: dict | None) -> Any:
    kwargs = _centralized_options(options)
    sparse = formulation(network, mpc) == "sparse"
    if sparse and sorted(set(kwargs) - {"tol"}):
        raise ControllerConfigError(f"options: {sorted(set(kwargs) - {'tol'})} do not apply to the "
                                    f"sparse formulation chosen for {network.n_states} states and "
                                    f"N = {network.mpc.N}; expected only 'tol'")
    start = time.perf_counter()
    design = terminal_design(network, model, mpc)
    design_time = time.perf_counter() - start
    settings = network.mpc
    spec = ControllerSpec(kind="centralized", mpc=mpc, model=model, N=settings.N,
                          Q=tuple(float(q) for q in settings.Q), R=float(settings.R),
                          S=None if design is None else design.S, guarantee=CENTRALIZED_GUARANTEES[mpc],
                          design_scope="whole network", terminal=design, design_time=design_time)
    problem = mpc_problem(network, model) if design is None else mpc_problem(network, model, design.S, design.level)
    if sparse:
        from pnsmpc.control.sparse import SparseMpc

        return SparseMpc(problem, "schur" if solver == "auto" else solver, spec=spec, **kwargs)
    from pnsmpc.control.centralized import CentralizedMpc

    return CentralizedMpc(problem, solver=solver, spec=spec, **kwargs)


def _distributed_options(kind: str, options: Any) -> Any:
    cls = _DISTRIBUTED[kind][1]
    if options is None:
        return cls()
    if isinstance(options, cls):
        return options
    if not isinstance(options, dict):
        raise ControllerConfigError(f"options: expected a {cls.__name__} or a dict, found "
                                    f"{type(options).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise ControllerConfigError(f"options: unknown key(s) {unknown} for controller {kind!r}; "
                                    f"expected some of {names}")
    return cls(**options)


def _distributed(kind: str, network: Network, model: DiscreteModel, mpc: str, options: Any) -> Any:
    _check_kind(kind)
    cls, _, supported = _DISTRIBUTED[kind]
    if mpc not in supported:
        raise ControllerConfigError(f"mpc: controller {kind!r} supports {', '.join(supported)}, found {mpc!r}")
    if model.scheme != "Dss" and kind != "agc":
        raise ControllerConfigError(f"discretization: controller {kind!r} needs the Dss partition, "
                                    f"found {model.scheme!r}")
    opts = _distributed_options(kind, options)
    if kind == "agc":  # a feedback law on the measured area control error: no model, no design
        return cls(network, model, opts)
    if kind == "pnp-dempc":  # its own local design, spec and guarantee (pnsmpc.distributed.pnp_dempc)
        return cls(network, model, opts)
    start = time.perf_counter()
    design = None
    if mpc == "diag" and getattr(opts, "terminal_synthesis", "centralized") == "distributed":
        from pnsmpc.mpc.distributed_terminal import distributed_terminal

        design = distributed_terminal(network, np.abs(network.load_profile()).max(axis=0))
    elif mpc == "diag":
        design = terminal_design(network, model, "diag")
    return cls(network, model, opts, design, design_time=time.perf_counter() - start)


def make_controller(network: Network, discretization: str, mpc: str = "zero", *,
                    controller: str = "centralized", solver: str = "auto",
                    options: dict | None = None) -> Controller:
    """Build a controller for ``network``, all settings taken from the network.

    Parameters
    ----------
    network : Network
        Areas, bounds (``theta_max``, ``u_max``), loads and the ``[mpc]`` settings
        (``N``, ``Q``, ``R``). A network with events (:mod:`pnsmpc.network.events`) gets the
        controller of the areas in at t = 0 (:func:`~pnsmpc.network.events.network_at`
        ``(network, 0)``), which :func:`pnsmpc.simulate_closed_loop` runs and rebuilds or
        tells of each event; a distributed kind then gets, unless ``options`` are given, the
        options of a local redesign (:func:`event_options`).
    discretization : {"D", "Dss"}
        The model the controller predicts with.
    mpc : {"full", "diag", "zero"}
        Terminal design: certified full S, certified block-diagonal S, or x(N) = x^O.
    controller : str
        ``"centralized"`` (the default), one of :data:`DISTRIBUTED_KINDS`, or a user factory
        ``"package.module:factory"`` called as ``factory(network, model, options)``.
    solver : str
        QP plugin of the centralized controller (``"auto"``: DAQP for the condensed
        formulation, the sparse Schur active-set method for the sparse one, chosen by
        :func:`formulation` for large zero-terminal problems).
    options : dict, optional
        Controller options. Centralized: some of :data:`CENTRALIZED_OPTIONS`; a distributed
        kind: fields of its options dataclass (:func:`options_type`).

    Returns
    -------
    Controller
        With ``.spec`` (:class:`ControllerSpec`: model, horizon, weights, terminal design
        and its design time).

    Raises
    ------
    ControllerConfigError
        For an unknown discretization, terminal design, controller or option, or a user
        factory that cannot be imported or returns an object without ``step``.
    NetworkError
        Before any work, when the network cannot run (:func:`pnsmpc.control.preflight.check_network`:
        memory of the trajectories or of the controller, loads, a non-finite discretization),
        naming the field.
    DesignError
        When the terminal design fails (``mpc="full"``/``"diag"``), in the network's terms.
    """
    _check_names(network, discretization, mpc, controller)
    if network.events:
        network, options = network_at(network, 0), event_options(controller, mpc) if options is None else options
    check_network(network, controller=controller, discretization=discretization, mpc=mpc)
    model = discretize(continuous_model(network), discretization, network.Ts)
    if not all(np.all(np.isfinite(getattr(model, k))) for k in ("A", "B", "L")):
        trace_nonfinite(network)
    if controller == "centralized":
        return _centralized(network, model, mpc, solver, options)
    if ":" in controller:
        ctrl = _user_factory(controller)(network, model, options)
        if not callable(getattr(ctrl, "step", None)):
            raise ControllerConfigError(f"controller {controller!r}: the factory returned a "
                                        f"{type(ctrl).__name__} without a step(x, load) method")
        return ctrl
    return _distributed(controller, network, model, mpc, options)
