"""One Monte Carlo run, the unit of work: draws, every controller on the same draws, one row each.

The functions here are module-level and take picklable arguments, so Dask can send them to
any worker. A controller is built once per process and scenario
(:func:`pristine_controller`, cached) on the *nominal* model with
:func:`pnsmpc.make_controller`; every run then starts from a copy of that pristine
controller, ``reset()`` between runs (warm starts, previous plans, solver state), so a
run's numbers depend on its draws only. (What ``reset()`` keeps, e.g. the centralized
controller's cache of affine laws, changes only how an optimum is found, not its value:
``tests/test_montecarlo.py`` checks that reused and freshly built controllers agree bit for bit.)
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
from lmi.errors import LmiError
from pnsmpc import make_controller, simulate_closed_loop
from pnsmpc.control.protocol import STATUSES
from pnsmpc.errors import PnsmpcError
from pnsmpc.io.native import native_stdout_silenced
from pnsmpc.network.network import LoadStep, Network
from pnsmpc.network.scenarios import load_scenario
from pnsmpc.sim.results import SimulationResult

__all__ = ["COLUMNS", "RUN_ERRORS", "TIMING_COLUMNS", "StudyConfig", "controller_for", "design_network",
           "draw_for", "run_chunk", "run_controller", "scenario_load_max"]

COLUMNS = ("scenario", "run", "F", "controller", "mpc", "seed", "eta", "phi", "status", "steps", "steps_optimal",
           "max_constraint_violation", "mismatch", "solve_time_mean", "solve_time_median", "solve_time_p95",
           "solve_time_max", "sim_time", "reason")
"""Columns of ``runs.csv``: one row per run, mismatch level ``F`` and controller. ``mismatch`` is the
run's actual deviation (rms of plant/nominal - 1); times in seconds."""

TIMING_COLUMNS = ("solve_time_mean", "solve_time_median", "solve_time_p95", "solve_time_max", "sim_time")
"""The columns that differ from one execution to the next (everything else is reproducible)."""

RUN_ERRORS = (PnsmpcError, LmiError, ArithmeticError, np.linalg.LinAlgError, RuntimeError)
"""Errors of one run that are recorded (status ``"error"``) instead of stopping the study:
pnsmpc's and lmi's own errors (e.g. no certified terminal design for the load range),
numerical errors, and CasADi's (it raises ``RuntimeError``)."""


@dataclass(frozen=True)
class StudyConfig:
    """What defines a study's numbers (stored in ``DIR/study.json``; a resume must match).

    Attributes
    ----------
    scenarios : tuple of int
        Benchmark scenario numbers (1, 2, 3).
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

    def to_json(self) -> dict[str, Any]:
        """The configuration as JSON-ready data (lists for tuples)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @property
    def variants(self) -> tuple[tuple[str, str, float], ...]:
        """(controller, mpc, F) of every closed loop of a run, in row order."""
        return tuple((c, m, f) for f in self.mismatch for c in self.controllers for m in self.mpc)


@functools.lru_cache(maxsize=8)
def _nominal(scenario: int) -> Network:
    return load_scenario(int(scenario))


def scenario_load_max(config: StudyConfig, scenario: int) -> float:
    """The study's largest ``|level|`` of a load step in this scenario."""
    return default_load_max(_nominal(scenario)) if config.load_max is None else float(config.load_max)


def design_network(network: Network, load_max: float) -> Network:
    """The nominal network the controllers are built on, with an envelope of the drawn loads.

    Its load steps put every area at ``load_max`` from sample 0, so a terminal design's
    input margin (each area's largest ``|dP_L|``, see :func:`pnsmpc.mpc.terminal.terminal_design`)
    covers every load a run can draw. The load profile plays no other part in the design.
    """
    steps = tuple(LoadStep(time=0, area=i, level=float(load_max)) for i in network.area_ids)
    return dataclasses.replace(network, load_steps=steps)


@functools.lru_cache(maxsize=32)
def _cached_controller(scenario: int, kind: str, mpc: str, discretization: str, solver: str,
                       load_max: float) -> Any:
    net = design_network(_nominal(scenario), load_max)
    try:
        with native_stdout_silenced():
            return make_controller(net, discretization, mpc, controller=kind, solver=solver)
    except RUN_ERRORS as exc:  # cached too: a design that failed is not attempted again for every run
        return exc


def controller_for(config: StudyConfig, scenario: int, kind: str, mpc: str) -> Any:
    """The controller of this scenario, built once per process on the nominal model (cached).

    Raises
    ------
    One of RUN_ERRORS
        The error of the build (e.g. ``lmi.LmiInfeasibleError``), raised again on every call.
    """
    ctrl = _cached_controller(int(scenario), kind, mpc, config.discretization, config.solver,
                              scenario_load_max(config, scenario))
    if isinstance(ctrl, BaseException):
        raise ctrl
    return ctrl


def _severity(status: list[str]) -> str:
    worst = max((STATUSES.index(s) if s in STATUSES else len(STATUSES) for s in status), default=0)
    if worst == len(STATUSES):
        return next(s for s in status if s not in STATUSES)
    return STATUSES[worst]


def _row(draw: RunDraw, variant: tuple[str, str, float], result: SimulationResult, network: Network,
         sim_time: float) -> dict[str, Any]:
    x, u = result.x, result.u
    over = max(float((np.abs(x[:, network.theta_indices()]) - network.theta_max).max()),
               float((np.abs(u) - network.u_max).max()), 0.0)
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


def draw_for(config: StudyConfig, scenario: int, run: int, F: float) -> RunDraw:
    """The draws of run ``run`` of ``scenario`` at mismatch level ``F`` in this study."""
    return draw_run(_nominal(scenario), config.seed, scenario, run, mismatch=F,
                    load_max=scenario_load_max(config, scenario), noise=config.noise)


def run_controller(config: StudyConfig, scenario: int, run: int, kind: str, mpc: str,
                   F: float) -> tuple[dict[str, Any], SimulationResult | None]:
    """Run one controller on one run's draws at level ``F``: its ``runs.csv`` row and the closed loop.

    A failure of the run (:data:`RUN_ERRORS`, e.g. a controller that cannot be built for
    this scenario) gives a row with status ``"error"`` and its reason, and no result.
    """
    draw = draw_for(config, scenario, run, F)
    run_net, plant = run_networks(_nominal(scenario), draw)
    try:
        ctrl = controller_for(config, scenario, kind, mpc)
        if callable(getattr(ctrl, "reset", None)):
            ctrl.reset()
        start = time.perf_counter()
        with native_stdout_silenced():
            result = simulate_closed_loop(run_net, ctrl, plant_network=plant, measurement_noise=draw.noise)
    except RUN_ERRORS as exc:
        return _error_row(draw, (kind, mpc, F), f"{type(exc).__name__}: {exc}"), None
    if result.failure is not None:  # the harness rejected a step (or the controller raised): an error row
        f = result.failure
        row = _error_row(draw, (kind, mpc, F), f"{f.detail} (step {f.step}, {f.kind})")
        row.update(steps=len(result.status), steps_optimal=sum(s == "optimal" for s in result.status))
        return row, result
    return _row(draw, (kind, mpc, F), result, run_net, time.perf_counter() - start), result


def run_chunk(config: StudyConfig, scenario: int, runs: tuple[int, ...]) -> list[dict[str, Any]]:
    """Every controller and mismatch level of the study on each of these runs of ``scenario``: the rows."""
    return [run_controller(config, scenario, r, *variant)[0] for r in runs for variant in config.variants]
