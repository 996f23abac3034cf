"""One Monte Carlo run, the unit of work: draws, every controller on the same draws, one row each.

The functions here are module-level and take picklable arguments, so Dask can send them to
any worker. Each controller is built on the *nominal* model with :func:`pnsmpc.make_controller`
(with an envelope of the drawn loads, :func:`design_network`), so that a run's numbers depend
on its draws only, whatever the worker, the chunking or the order of the runs:

* pnsmpc's own controllers are built once per process and scenario (cached) and ``reset()``
  before every run (warm starts, previous plans, solver state). What ``reset()`` keeps, e.g.
  the centralized controller's cache of affine laws, changes only how an optimum is found,
  not its value: ``tests/test_montecarlo.py`` checks that reused and freshly built
  controllers agree bit for bit;
* a user's controller (``"package.module:factory"``), whose state the study cannot know, and
  any controller of a network with events (which its events change) are built afresh for
  every run: the factory is called once per run. A controller without ``handle_event`` is
  rebuilt the same way after each event of the run (on the network after it).

A scenario is a benchmark scenario number (1, 2, 3), the name of a built-in network
(``"pnp"``) or the name of one of the study's own network files (stored in the study's
arguments, :attr:`StudyConfig.networks`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiments.montecarlo.draws import RunDraw, default_load_max, draw_run, run_networks
from experiments.ranking import constraint_violation
from lmi.errors import LmiError
from pnsmpc import make_controller, simulate_closed_loop
from pnsmpc.control.protocol import STATUSES
from pnsmpc.errors import PnsmpcError
from pnsmpc.factory import event_options
from pnsmpc.io.native import native_stdout_silenced
from pnsmpc.network.netfile import network_from_text
from pnsmpc.network.network import LoadStep, Network
from pnsmpc.network.scenarios import load_scenario
from pnsmpc.sim.results import SimulationResult

__all__ = ["COLUMNS", "RUN_ERRORS", "TIMING_COLUMNS", "StudyConfig", "controller_for", "design_network",
           "draw_for", "nominal", "run_chunk", "run_controller", "scenario_load_max"]

COLUMNS = ("scenario", "run", "F", "controller", "mpc", "seed", "eta", "phi", "status", "steps", "steps_optimal",
           "max_constraint_violation", "mismatch", "solve_time_mean", "solve_time_median", "solve_time_p95",
           "solve_time_max", "sim_time", "reason")
"""Columns of ``runs.csv``: one row per run, mismatch level ``F`` and controller. ``mismatch`` is the
run's actual deviation (rms of plant/nominal - 1); times in seconds."""

TIMING_COLUMNS = ("solve_time_mean", "solve_time_median", "solve_time_p95", "solve_time_max", "sim_time")
"""The columns that differ from one execution to the next (everything else is reproducible)."""

RUN_ERRORS = (PnsmpcError, LmiError, ArithmeticError, np.linalg.LinAlgError, RuntimeError)
"""Errors of building pnsmpc's own controllers that are cached and raised again for every run
(e.g. no certified terminal design for the load range): pnsmpc's and lmi's own errors,
numerical errors and CasADi's (it raises ``RuntimeError``). Any error of a run (a user's
factory or controller included) is recorded as the row's status ``"error"`` with its reason;
the harness's own rejections of a step too (:mod:`pnsmpc.sim.checks`)."""


@dataclass(frozen=True)
class StudyConfig:
    """What defines a study's numbers (stored in ``DIR/study.json``; a resume must match).

    Attributes
    ----------
    scenarios : tuple of int or str
        Benchmark scenario numbers (1, 2, 3), built-in network names (``"pnp"``) and the
        names of :attr:`networks`.
    controllers : tuple of str
        Controller kinds of :func:`pnsmpc.make_controller`.
    mpc : tuple of str
        Terminal designs (``"full"``, ``"diag"``, ``"zero"``); every controller runs each.
    runs : int
        Runs per scenario (run numbers ``0 .. runs - 1``).
    mismatch : tuple of float
        Levels ``F``: plant parameters deviate by a factor in ``[1 - F, 1 + F]``. Run ``r`` at
        every level uses the same variates (scaled by ``F``), so levels pair up too.
    seed : int
        ``K`` of ``SeedSequence([K, s, r])``.
    noise : float
        Standard deviation of the measurement noise on x.
    load_max : float or None
        Largest ``|level|`` of a drawn load step; None: each scenario's own largest.
    discretization : str
        Model the controllers predict with (``"D"`` or ``"Dss"``).
    solver : str
        QP plugin of the centralized controller.
    networks : tuple of (str, str)
        The study's own networks (``--network FILE``): name and TOML text, so that every
        worker and a later resume or replay run the same network.
    """

    scenarios: tuple[int, ...]
    controllers: tuple[str, ...]
    mpc: tuple[str, ...] = ("zero",)
    runs: int = 100
    mismatch: tuple[float, ...] = (0.1,)
    seed: int = 0
    noise: float = 0.0
    load_max: float | None = None
    discretization: str = "Dss"
    solver: str = "auto"
    networks: tuple[tuple[str, str], ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The configuration as JSON-ready data (lists for tuples)."""
        return {k: [list(x) if isinstance(x, tuple) else x for x in v] if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> StudyConfig:
        """The configuration stored by :meth:`to_json`."""
        fields = {k: tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
                  for k, v in data.items()}
        return cls(**fields)

    @property
    def variants(self) -> tuple[tuple[str, str, float], ...]:
        """(controller, mpc, F) of every closed loop of a run, in row order."""
        return tuple((c, m, f) for f in self.mismatch for c in self.controllers for m in self.mpc)


@functools.lru_cache(maxsize=8)
def _nominal(networks: tuple[tuple[str, str], ...], scenario: int | str) -> Network:
    texts = dict(networks)
    if scenario in texts:
        return network_from_text(texts[scenario], f"study network {scenario!r}")
    return load_scenario(scenario)


def nominal(config: StudyConfig, scenario: int | str) -> Network:
    """The nominal network of a scenario of the study (cached per process)."""
    return _nominal(config.networks, scenario)


def scenario_load_max(config: StudyConfig, scenario: int | str) -> float:
    """The study's largest ``|level|`` of a load step in this scenario."""
    return default_load_max(nominal(config, scenario)) if config.load_max is None else float(config.load_max)


def design_network(network: Network, load_max: float) -> Network:
    """The nominal network the controllers are built on, with an envelope of the drawn loads.

    Its load steps put every area at ``load_max`` from sample 0, so a terminal design's
    input margin (each area's largest ``|dP_L|``, see :func:`pnsmpc.mpc.terminal.terminal_design`)
    covers every load a run can draw. The load profile plays no other part in the design.
    """
    steps = tuple(LoadStep(time=0, area=i, level=float(load_max)) for i in network.area_ids)
    return dataclasses.replace(network, load_steps=steps)


def _build(config: StudyConfig, scenario: int | str, kind: str, mpc: str, network: Network | None = None) -> Any:
    """``make_controller`` on ``network`` (default the scenario's nominal one) with the load envelope."""
    net = design_network(nominal(config, scenario) if network is None else network,
                         scenario_load_max(config, scenario))
    options = event_options(kind, mpc) if network is not None else None  # a rebuild after an event
    with native_stdout_silenced():
        return make_controller(net, config.discretization, mpc, controller=kind, solver=config.solver,
                               options=options)


@functools.lru_cache(maxsize=32)
def _cached_controller(config: StudyConfig, scenario: int | str, kind: str, mpc: str) -> Any:
    try:
        return _build(config, scenario, kind, mpc)
    except RUN_ERRORS as exc:  # cached too: a design that failed is not attempted again for every run
        return exc


def controller_for(config: StudyConfig, scenario: int | str, kind: str, mpc: str) -> Any:
    """The controller of this scenario, built once per process on the nominal model (cached).

    Raises
    ------
    One of RUN_ERRORS
        The error of the build (e.g. ``lmi.LmiInfeasibleError``), raised again on every call.
    """
    ctrl = _cached_controller(config, scenario, kind, mpc)
    if isinstance(ctrl, BaseException):
        raise ctrl
    return ctrl


def _run_controller(config: StudyConfig, scenario: int | str, kind: str, mpc: str) -> Any:
    """The controller a run starts from (module docstring): the cached one reset, or a fresh one."""
    if ":" in kind or nominal(config, scenario).events:
        return _build(config, scenario, kind, mpc)
    ctrl = controller_for(config, scenario, kind, mpc)
    if callable(getattr(ctrl, "reset", None)):
        ctrl.reset()
        return ctrl
    return _build(config, scenario, kind, mpc)


def _severity(status: list[str]) -> str:
    worst = max((STATUSES.index(s) if s in STATUSES else len(STATUSES) for s in status), default=0)
    if worst == len(STATUSES):
        return next(s for s in status if s not in STATUSES)
    return STATUSES[worst]


def _row(draw: RunDraw, variant: tuple[str, str, float], result: SimulationResult, network: Network,
         sim_time: float) -> dict[str, Any]:
    over = constraint_violation(result, network)
    bad = Counter(s for s in result.status if s != "optimal")
    reason = "; ".join(f"{k}: {v}" for k, v in sorted(bad.items()))
    st = np.asarray(result.solve_time, dtype=float)
    kind, mpc, F = variant
    return {"scenario": draw.scenario, "run": draw.run, "F": F, "controller": kind, "mpc": mpc, "seed": draw.seed,
            "eta": float(result.eta), "phi": float(result.phi), "status": _severity(result.status),
            "steps": len(result.status), "steps_optimal": len(result.status) - sum(bad.values()),
            "max_constraint_violation": over, "mismatch": draw.mismatch,
            "solve_time_mean": float(st.mean()), "solve_time_median": float(np.median(st)),
            "solve_time_p95": float(np.percentile(st, 95)), "solve_time_max": float(st.max()),
            "sim_time": sim_time, "reason": reason}


def _error_row(draw: RunDraw, variant: tuple[str, str, float], reason: str) -> dict[str, Any]:
    row = dict.fromkeys(COLUMNS, float("nan"))
    kind, mpc, F = variant
    row.update(scenario=draw.scenario, run=draw.run, F=F, controller=kind, mpc=mpc, seed=draw.seed,
               status="error", steps=0, steps_optimal=0, mismatch=draw.mismatch,
               reason=" ".join(reason.split())[:300])
    return row


def draw_for(config: StudyConfig, scenario: int | str, run: int, F: float) -> RunDraw:
    """The draws of run ``run`` of ``scenario`` at mismatch level ``F`` in this study."""
    return draw_run(nominal(config, scenario), config.seed, scenario, run, mismatch=F,
                    load_max=scenario_load_max(config, scenario), noise=config.noise)


def run_controller(config: StudyConfig, scenario: int | str, run: int, kind: str, mpc: str,
                   F: float) -> tuple[dict[str, Any], SimulationResult | None]:
    """Run one controller on one run's draws at level ``F``: its ``runs.csv`` row and the closed loop.

    Any failure of the run (a controller that cannot be built, a factory or step that
    raises, a step the harness rejects) gives a row with status ``"error"`` and its reason;
    the result is the closed loop up to the failure, or None when there was none.
    """
    draw = draw_for(config, scenario, run, F)
    run_net, plant = run_networks(nominal(config, scenario), draw)
    try:
        ctrl = _run_controller(config, scenario, kind, mpc)
        start = time.perf_counter()
        rebuild = (lambda after: _build(config, scenario, kind, mpc, after)) if run_net.events else None
        with native_stdout_silenced():
            result = simulate_closed_loop(run_net, ctrl, plant_network=plant, measurement_noise=draw.noise,
                                          rebuild=rebuild)
    except Exception as exc:  # a user's factory may raise anything: recorded, the study goes on
        return _error_row(draw, (kind, mpc, F), f"{type(exc).__name__}: {exc}"), None
    if result.failure is not None:  # the harness rejected a step (or the controller raised): an error row
        f = result.failure
        row = _error_row(draw, (kind, mpc, F), f"{f.detail} (step {f.step}, {f.kind})")
        row.update(steps=len(result.status), steps_optimal=sum(s == "optimal" for s in result.status))
        return row, result
    return _row(draw, (kind, mpc, F), result, run_net, time.perf_counter() - start), result


def run_chunk(config: StudyConfig, scenario: int | str, runs: tuple[int, ...]) -> list[dict[str, Any]]:
    """Every controller and mismatch level of the study on each of these runs of ``scenario``: the rows."""
    return [run_controller(config, scenario, r, *variant)[0] for r in runs for variant in config.variants]
