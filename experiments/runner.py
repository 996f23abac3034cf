"""Run one benchmark experiment: network x discretization x MPC terminal design.

:func:`run_experiment` is a module-level function of picklable arguments, so it can be
sent to a ``concurrent.futures.ProcessPoolExecutor`` (spawn-safe). It never raises for
a failing experiment: the failure is recorded in the returned record (``status``
``"failed"`` and a ``reason``), so a sweep goes on with the other experiments.

Record keys (kept stable, other tools read them): ``scenario`` (the network's name),
``discretization``, ``mpc``, ``controller``, ``eta``, ``phi``, ``status`` (``"ok"``,
``"degraded"``: a step not solved to optimality, a design not certified or a bound violated
beyond :data:`pnsmpc.settings.CONSTRAINT_VIOLATION_TOL`; ``"failed"``: no run, or one that
stopped early), ``reason``, ``failure`` (the step, kind, detail and traceback of a run that
stopped early), ``steps``, ``steps_optimal``, ``status_counts``, ``path_counts``,
``design``, ``paper`` (the paper's values, for the centralized controller of a built-in
scenario only: the paper's tables are centralized MPC's), ``events``, the ranking's fields
(:data:`experiments.ranking.RANKING_KEYS`) and ``timings`` (the only values that change
from one run to the next).
"""

from __future__ import annotations

import math
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiments.paper import paper_values
from experiments.progress import elapsed, samples
from experiments.ranking import ranking_fields, ranking_step_times
from lmi import TerminalDesign
from pnsmpc import Network, SimulationResult, make_controller, simulate_closed_loop
from pnsmpc.control.protocol import SUCCESSFUL
from pnsmpc.factory import event_options
from pnsmpc.settings import CONSTRAINT_VIOLATION_TOL

MPC_NAMES = ("full", "diag", "zero")
DISCRETIZATION_NAMES = ("D", "Dss")


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment to run.

    Attributes
    ----------
    network : Network
        The network (a built-in scenario or one read from a user file).
    discretization : str
        ``"D"`` or ``"Dss"``.
    mpc : str
        Terminal design: ``"full"``, ``"diag"`` or ``"zero"``.
    solver : str
        QP solver name passed to the controller (``"auto"`` lets it choose).
    builtin : bool
        True for the benchmark's scenarios: the record then carries the paper's values.
    controller : str
        ``"centralized"`` or another kind of :func:`pnsmpc.make_controller`.
    progress : bool
        Show the progress of a build or a closed loop that takes more than 2 s (on stderr).
    """

    network: Network
    discretization: str
    mpc: str
    solver: str = "auto"
    builtin: bool = True
    controller: str = "centralized"
    progress: bool = False

    @property
    def key(self) -> str:
        """The output sub-folder: ``"<scenario>/<disc>_MPC<mpc>"`` for the centralized controller,
        ``"<scenario>/<disc>_<controller>_MPC<mpc>"`` otherwise (``:`` of a user factory as ``.``)."""
        return experiment_key(self.network.name, self.discretization, self.mpc, self.controller)


def experiment_key(scenario: str, discretization: str, mpc: str, controller: str = "centralized") -> str:
    """``"<scenario>/<disc>_MPC<mpc>"`` (centralized) or ``"<scenario>/<disc>_<controller>_MPC<mpc>"``."""
    if controller == "centralized":
        return f"{scenario}/{discretization}_MPC{mpc}"
    return f"{scenario}/{discretization}_{controller.replace(':', '.')}_MPC{mpc}"


@dataclass
class ExperimentOutcome:
    """What :func:`run_experiment` returns: the JSON-ready record and the result (None if failed)."""

    record: dict[str, Any]
    result: SimulationResult | None


def _finite(value: float | None) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def _build(spec: ExperimentSpec) -> tuple[Any, list[str]]:
    """The experiment's controller (via :func:`pnsmpc.make_controller`) and the design's warnings."""
    what = "building (terminal design)" if spec.mpc != "zero" else "building"
    with warnings.catch_warnings(record=True) as caught, elapsed(f"{spec.key}: {what}", enabled=spec.progress):
        warnings.simplefilter("always")  # kept in the record, not on the terminal
        # with events: the controller of the areas in at t = 0, rebuilt or told at each event
        ctrl = make_controller(spec.network, spec.discretization, spec.mpc, controller=spec.controller,
                               solver=spec.solver)
    return ctrl, sorted({str(w.message) for w in caught})


def _event_options(spec: ExperimentSpec) -> dict | None:
    """A distributed kind's options for a network with events (local redesign), else None."""
    return event_options(spec.controller, spec.mpc) if spec.network.events else None


def _rebuilder(spec: ExperimentSpec):
    """How a controller without ``handle_event`` is rebuilt after an event: as it was built."""
    def rebuild(network: Network) -> Any:
        return make_controller(network, spec.discretization, spec.mpc, controller=spec.controller,
                               solver=spec.solver, options=_event_options(spec))

    return rebuild


def _design_info(spec: ExperimentSpec, design: Any, caught: list[str]) -> dict[str, Any] | None:
    if design is None:
        return None
    cert = design.certificate
    return {"structure": spec.mpc, "lmi_status": str(design.status), "certified": bool(cert.passed),
            "level": float(design.level), "failures": list(getattr(cert, "failures", [])),
            "warnings": caught}


def _classify(result: SimulationResult, design: Any, violation: str | None) -> tuple[str, str | None]:
    if result.failure is not None:
        return "failed", f"the run stopped at {result.failure}"
    steps = len(result.status)
    bad = steps - sum(s in SUCCESSFUL for s in result.status)
    if not (math.isfinite(result.eta) and math.isfinite(result.phi)):
        return "failed", "the closed loop produced non-finite eta or Phi"
    reasons = [f"constraint violated: {violation} (tolerance {CONSTRAINT_VIOLATION_TOL:g})"] if violation else []
    if bad:
        others = Counter(s for s in result.status if s not in SUCCESSFUL)
        detail = ", ".join(f"{k}: {v}" for k, v in sorted(others.items()))
        reasons.append(f"{bad} of {steps} steps not solved to optimality ({detail})")
    if design is not None and not design.certificate.passed:
        reasons.append("terminal design not certified: " + "; ".join(design.certificate.failures))
    return ("degraded", "; ".join(reasons)) if reasons else ("ok", None)


def base_record(spec: ExperimentSpec) -> dict[str, Any]:
    """The record's identity fields and the paper's values (before running).

    Parameters
    ----------
    spec : ExperimentSpec

    Returns
    -------
    dict
        ``scenario``, ``discretization``, ``mpc``, ``paper`` and empty result fields.
    """
    comparable = spec.builtin and spec.controller == "centralized"  # the paper's tables are centralized MPC's
    paper = paper_values(spec.network.name, spec.discretization, spec.mpc) if comparable else None
    return {
        "scenario": spec.network.name, "discretization": spec.discretization, "mpc": spec.mpc,
        "controller": spec.controller,
        "eta": None, "phi": None, "status": "failed", "reason": None, "solver": spec.solver,
        "steps": 0, "steps_optimal": 0, "status_counts": {}, "path_counts": {}, "design": None,
        "paper": None if paper is None else {"eta": paper[0], "phi": paper[1]},
        "timings": {},
        "failure": None,  # a run that stopped early: {step, kind, detail, traceback}
        "events": [],  # networks with events: {time, action, area, accepted, reason, redesigned, design_time, note}
        **ranking_fields(None, None, None),
    }


def failed_outcome(spec: ExperimentSpec, reason: str) -> ExperimentOutcome:
    """The outcome of an experiment that could not run at all (``status`` ``"failed"``).

    Parameters
    ----------
    spec : ExperimentSpec
    reason : str
        Why, recorded under ``"reason"``.
    """
    record = base_record(spec)
    record["reason"] = reason
    return ExperimentOutcome(record, None)


def run_experiment(spec: ExperimentSpec) -> ExperimentOutcome:
    """Run one experiment and summarize it.

    Parameters
    ----------
    spec : ExperimentSpec

    Returns
    -------
    ExperimentOutcome
        The record (see the module docstring) and the ``SimulationResult``; a failure
        (infeasible design, solver error, ...) gives ``status == "failed"`` with a
        ``reason`` and ``result = None`` instead of raising.
    """
    return _run(spec)  # native banners are silenced where they are printed (pnsmpc.qp.backend)


def _run(spec: ExperimentSpec) -> ExperimentOutcome:
    record = base_record(spec)
    timings: dict[str, float] = {}
    record["timings"] = timings
    wall = time.perf_counter()
    net = spec.network
    try:
        start = time.perf_counter()
        ctrl, caught = _build(spec)
        build_time = time.perf_counter() - start
        record["solver"] = str(getattr(ctrl, "solver_name", spec.solver))  # the plugin "auto" chose
        ctrl_spec = getattr(ctrl, "spec", None)  # a user's object may have none
        design_time = ctrl_spec.design_time if ctrl_spec is not None else 0.0
        timings.update(design_time=design_time, controller_build_time=build_time - design_time)
        design = ctrl_spec.terminal if ctrl_spec is not None and isinstance(ctrl_spec.terminal, TerminalDesign) \
            else None  # the whole network's LMI design (area-by-area and local designs have their own records)
        if design is not None:
            timings.update(lmi_compile_time=float(design.compile_time),
                           lmi_solve_time=float(design.solve_time))
        record["design"] = _design_info(spec, design, caught)
        start = time.perf_counter()
        label = "" if ctrl_spec is not None else f"{spec.controller} MPC{spec.mpc}"  # user object
        with samples(f"{spec.key}: simulating", net.Tsim, enabled=spec.progress) as on_step:
            result = simulate_closed_loop(net, ctrl, label=label, on_step=on_step,
                                          rebuild=_rebuilder(spec) if net.events else None)
        timings["simulation_time"] = time.perf_counter() - start
    except Exception as exc:  # a failed experiment is recorded, the sweep goes on
        record["reason"] = f"{type(exc).__name__}: {exc}"
        timings["wall_time"] = time.perf_counter() - wall
        return ExperimentOutcome(record, None)
    steps = np.asarray(result.solve_time, dtype=float)[:len(result.status)]  # the steps that ran
    if steps.size:
        timings.update(step_time_mean=float(steps.mean()), step_time_median=float(np.median(steps)),
                       step_time_max=float(steps.max()))
    timings["wall_time"] = time.perf_counter() - wall
    record.update(ranking_fields(result, ctrl, net))
    timings.update(ranking_step_times(result))
    record["status"], record["reason"] = _classify(result, design, record["violation"])
    record["failure"] = None if result.failure is None else result.failure.as_record()
    record["events"] = list(result.events)
    record.update(
        eta=_finite(result.eta), phi=_finite(result.phi), steps=len(result.status),
        steps_optimal=sum(s == "optimal" for s in result.status),
        status_counts=dict(sorted(Counter(result.status).items())),
        path_counts=dict(sorted((getattr(ctrl, "path_counts", None) or Counter(result.path)).items())),
    )
    paper = record["paper"]
    if paper is not None and record["eta"] is not None and record["phi"] is not None:
        paper.update(eta_diff=record["eta"] - paper["eta"], phi_diff=record["phi"] - paper["phi"])
    return ExperimentOutcome(record, result)
