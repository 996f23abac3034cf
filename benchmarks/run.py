"""One whole harness run: every section, then ``bench.json``, ``bench.md`` and the plots."""

from __future__ import annotations

import datetime
import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from benchmarks import scaling
from benchmarks.lmi_design import design_lmi
from benchmarks.machine import machine_info
from benchmarks.mpc import bench_variant
from benchmarks.report import markdown, plot_mpc
from benchmarks.sweep import run_sweep
from benchmarks.targets import evaluate_targets
from pnsmpc.io.atomic import write_text_atomic

__all__ = ["QUICK", "TERMINALS", "run_bench"]

TERMINALS = ("zero", "full", "diag")
#: what ``--quick`` runs (the tests' harness check)
QUICK = {"scenarios": ("scenario1",), "discretizations": ("D",), "steps": 25, "terminals": ("zero", "diag"),
         "sizes": (2, 4), "topologies": ("ring_chords",), "budget": 120.0, "Tsim": 20,
         "cases": ("model:dss", "condensed:daqp", "sparse:schur", "lmi:block")}


def _mpc_sections(report: dict, scenarios, discretizations, terminals, steps, log) -> None:
    from pnsmpc import continuous_model, discretize, load_scenario

    for sc in scenarios:
        net = load_scenario(sc)
        cont = continuous_model(net)
        plant = discretize(cont, "D", net.Ts)
        for disc in discretizations:
            model = discretize(cont, disc, net.Ts)
            designs = {}
            for terminal in (t for t in terminals if t != "zero"):
                rec, designs[terminal] = design_lmi(net, model, terminal)
                report["lmi"].append(rec)
                log(f"lmi   {sc} {disc} {terminal:4s} {rec['status'][:60]} {rec['wall_time']:.2f} s")
            for terminal in terminals:
                rec = bench_variant(net, model, plant, terminal, designs.get(terminal), steps)
                report["mpc"].append(rec)
                if "controller" in rec:
                    log(f"mpc   {sc} {disc} MPC{terminal:4s} ours {rec['controller']['median_us']:.0f} us, "
                        f"Clarabel {rec['cvxpy_clarabel']['median_us']:.0f} us, "
                        f"Opti {rec['opti_qpoases']['median_us']:.0f} us (median)")
                else:
                    log(f"mpc   {sc} {disc} MPC{terminal} error: {rec.get('error')}")


def run_bench(out: Path, *, quick: bool = False, scenarios: Sequence[str] = ("scenario1", "scenario2", "scenario3"),
              sizes: Sequence[int] = scaling.DEFAULT_SIZES, topologies: Sequence[str] = scaling.DEFAULT_TOPOLOGIES,
              budget: float = scaling.DEFAULT_BUDGET, cases: Sequence[str] = scaling.DEFAULT_CASES,
              sweep: bool = True, with_scaling: bool = True, log: Callable[[str], None] = print,
              command: str | None = None) -> dict:
    """Run the sections (``quick``: :data:`QUICK` replaces the sizes, scenarios and cases) and write the outputs.

    ``command`` is recorded as the run's command line (default ``python -m benchmarks [--quick]``).
    """
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    discretizations, steps, terminals, Tsim = ("D", "Dss"), None, TERMINALS, scaling.SCALING_TSIM
    if quick:
        scenarios, discretizations, steps, terminals = (QUICK[k] for k in ("scenarios", "discretizations", "steps",
                                                                          "terminals"))
        sizes, topologies, budget, cases, Tsim = (QUICK[k] for k in ("sizes", "topologies", "budget", "cases", "Tsim"))
        sweep = False
    if command is None:
        command = "python -m benchmarks" + (" --quick" if quick else "")
    report: dict = {"command": command, "quick": quick,
                    "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                    "machine": machine_info(), "mpc": [], "lmi": []}
    _mpc_sections(report, scenarios, discretizations, terminals, steps, log)
    report["sweep"] = run_sweep() if sweep else {"skipped": "skipped: --quick / --no-sweep"}
    if sweep:
        log(f"sweep {report['sweep']}")
    study = None
    if with_scaling:
        study = scaling.run_scaling(sizes, topologies, ("Dss",), cases, budget, Tsim=Tsim,
                                    progress=lambda r: log("scale " + scaling.progress_line(r)))
        scaling.plot_scaling(study, out / "scaling.png")
    report["scaling"] = study
    report["targets"] = evaluate_targets(report["mpc"], study)
    report["machine"]["loadavg_end"] = list(os.getloadavg())
    report["wall_time_s"] = time.perf_counter() - t_start
    plot_mpc(report, out / "mpc_times.png")
    write_text_atomic(out / "bench.json", json.dumps(report, indent=1, default=_json_default))
    write_text_atomic(out / "bench.md", markdown(report) + "\n")
    return report


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
