"""Throughput of Monte Carlo studies and the overhead of the Dask path, measured in one run.

::

    python -m benchmarks.montecarlo [--runs 300] [--scenario 2] [--controller centralized]
                                           [--out bench_montecarlo.json]

Measured on the same runs (one scenario, one controller, MPCzero, F = 0.2):

* ``direct``: the closed loop called directly in this process (draws, plant network,
  ``reset()``, :func:`pnsmpc.simulate_closed_loop`), the controller built beforehand;
* ``serial``: the study in this process (``--workers 0``: rows, CSV streaming);
* ``local-1``, ``local-2``: an embedded ``LocalCluster`` of 1 and 2 worker processes;
* ``external-2``: ``dask scheduler`` and two ``dask worker`` processes on loopback,
  started here with a scheduler file and stopped afterwards.

For the Dask paths a short warm-up study on the same cluster builds each worker's
controller first, so the timed study measures the steady state; the cluster start-up is
reported separately. Each path is measured in wall time and in CPU time (user + system of
this process and all its child processes: client, scheduler, nannies, workers, via
psutil). Overhead per run = (Dask 1-worker - direct) / runs, in both. On a shared,
loaded machine the wall times swing with the other users' load; the CPU times do not
(much), so the overhead is judged on CPU time. Every process runs BLAS single-threaded
(as Dask's workers do).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from benchmarks import ROOT

__all__ = ["main"]

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
IDLE_SECONDS = 5.0  # the idle cluster's own CPU use (heartbeats, event loops) is measured this long


def _cpu() -> float:
    """CPU seconds (user + system) of this process and its live descendants."""
    import psutil

    me = psutil.Process()
    total = 0.0
    for proc in [me, *me.children(recursive=True)]:
        try:
            t = proc.cpu_times()
        except psutil.NoSuchProcess:
            continue
        total += t.user + t.system
    return total


def _direct(config, scenario: int, kind: str) -> tuple[float, float]:
    from experiments.montecarlo.draws import run_networks
    from experiments.montecarlo.task import controller_for, draw_for, nominal
    from pnsmpc import simulate_closed_loop

    ctrl = controller_for(config, scenario, kind, "zero")
    cpu, start = _cpu(), time.perf_counter()
    for r in range(config.runs):
        draw = draw_for(config, scenario, r, 0.2)
        run_net, plant = run_networks(nominal(config, scenario), draw)
        ctrl.reset()
        simulate_closed_loop(run_net, ctrl, plant_network=plant, measurement_noise=draw.noise)
    return time.perf_counter() - start, _cpu() - cpu


def _study(config, scheduler: str | None, workers: int, tmp: Path, name: str, chunk: int) -> dict:
    """Warm-up study, then the timed one, on the same cluster."""
    import dataclasses

    from experiments.montecarlo.execution import run_study

    idle = {}
    if scheduler is not None:
        warm = dataclasses.replace(config, runs=2 * max(workers, 1))
        run_study(warm, tmp / f"{name}-warmup", scheduler=scheduler, chunk=1, quiet=True)
        cpu, start = _cpu(), time.perf_counter()
        time.sleep(IDLE_SECONDS)
        idle = {"idle_cpu_per_s": (_cpu() - cpu) / (time.perf_counter() - start)}
    cpu = _cpu()
    outcome = run_study(config, tmp / name, workers=workers, scheduler=scheduler, chunk=chunk, quiet=True)
    cpu = _cpu() - cpu
    return {"seconds": outcome.compute_time, "runs": outcome.runs_done, "cpu_seconds": cpu,
            "runs_per_s": outcome.runs_done / outcome.compute_time, **idle}


@contextlib.contextmanager
def _local_cluster(workers: int) -> Iterator[tuple[str, float]]:
    import logging

    import dask
    from distributed import LocalCluster

    from experiments.montecarlo.execution import QUIET_CLUSTER

    start = time.perf_counter()
    with dask.config.set(QUIET_CLUSTER), LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=logging.ERROR) as cluster:
        yield cluster.scheduler_address, time.perf_counter() - start


@contextlib.contextmanager
def _external_cluster(tmp: Path, workers: int) -> Iterator[tuple[str, float]]:
    """``dask scheduler`` + ``workers`` ``dask worker`` processes on loopback; stopped on exit."""
    from distributed import Client

    from experiments.montecarlo.execution import QUIET_CLUSTER

    dask = str(Path(sys.executable).with_name("dask"))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.update({"DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
                for key, value in QUIET_CLUSTER.items()})
    file = tmp / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": ROOT, "env": env}
    start = time.perf_counter()
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(file)], **quiet)]
    try:
        while not file.exists():
            time.sleep(0.1)
        procs += [subprocess.Popen([dask, "worker", "--scheduler-file", str(file), "--nworkers", "1",
                                    "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"], **quiet)
                  for _ in range(workers)]
        with Client(scheduler_file=str(file), timeout="60s") as client:
            client.wait_for_workers(workers, timeout=120)
        yield str(file), time.perf_counter() - start
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=60)


def _same_tables(tmp: Path, names: tuple[str, ...]) -> bool:
    """Whether the studies' tables agree bit for bit outside the timing columns (NaN equal to NaN)."""
    from experiments.montecarlo.store import RUNS_FILE, read_rows
    from experiments.montecarlo.task import TIMING_COLUMNS

    def numbers(name: str) -> list[list[str]]:
        rows = read_rows(tmp / name / RUNS_FILE)
        return [[repr(v) for k, v in row.items() if k not in TIMING_COLUMNS] for row in rows]

    first = numbers(names[0])
    return all(numbers(name) == first for name in names[1:])


def measure(runs: int, scenario: int, kind: str, chunk: int) -> dict:
    """All the figures of the module docstring, as a dict."""
    from experiments.montecarlo.task import StudyConfig

    config = StudyConfig(scenarios=(scenario,), controllers=(kind,), runs=runs, mismatch=(0.2,), seed=2026)
    out: dict = {"runs": runs, "scenario": scenario, "controller": kind, "mpc": "zero", "chunk": chunk,
                 "cpu_count": os.cpu_count(), "load_average": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="mc-bench-") as name:
        tmp = Path(name)
        direct, direct_cpu = _direct(config, scenario, kind)
        out["direct"] = {"seconds": direct, "cpu_seconds": direct_cpu, "runs_per_s": runs / direct}
        out["serial"] = _study(config, None, 0, tmp, "serial", chunk)
        for workers in (1, 2):
            with _local_cluster(workers) as (address, startup):
                out[f"local-{workers}"] = dict(_study(config, address, workers, tmp, f"local-{workers}", chunk),
                                               startup_s=startup)
        with _external_cluster(tmp, 2) as (file, startup):
            out["external-2"] = dict(_study(config, file, 2, tmp, "external-2", chunk), startup_s=startup)
        out["tables_equal_bit_for_bit"] = _same_tables(tmp, ("serial", "local-1", "local-2", "external-2"))
    one, one_cpu = out["local-1"]["seconds"], out["local-1"]["cpu_seconds"]
    out["overhead_per_run_s"] = (one - direct) / runs
    out["overhead_fraction"] = (one - direct) / direct
    out["cpu_overhead_per_run_s"] = (one_cpu - direct_cpu) / runs
    out["cpu_overhead_fraction"] = (one_cpu - direct_cpu) / direct_cpu
    # split: the idle cluster's background CPU (grows with wall time, which the other users' load
    # stretches) and the rest (submission, transfer, rows); on a quiet machine, wall ~ CPU
    idle = out["local-1"]["idle_cpu_per_s"]
    active = one_cpu - idle * one - direct_cpu
    out["active_cpu_overhead_per_run_s"] = active / runs
    out["quiet_machine_overhead_fraction"] = (active + idle * direct_cpu) / direct_cpu
    out["hours_for_10000_runs_local_2"] = 10000 / out["local-2"]["runs_per_s"] / 3600
    return out


def _print(figures: dict) -> None:
    print(f"{figures['runs']} runs of scenario {figures['scenario']}, {figures['controller']} MPCzero, "
          f"load average {', '.join(f'{x:.1f}' for x in figures['load_average'])} on {figures['cpu_count']} cores")
    for key in ("direct", "serial", "local-1", "local-2", "external-2"):
        f = figures[key]
        extra = f", cluster start-up {f['startup_s']:.1f} s" if "startup_s" in f else ""
        print(f"  {key:<11} {f['seconds']:8.2f} s wall  {f['runs_per_s']:7.1f} runs/s  {f['cpu_seconds']:8.2f} s CPU"
              f"{extra}")
    print(f"  Dask overhead per run (local-1 vs direct): wall {figures['overhead_per_run_s'] * 1e3:.2f} ms "
          f"({figures['overhead_fraction']:.1%}), CPU {figures['cpu_overhead_per_run_s'] * 1e3:.2f} ms "
          f"({figures['cpu_overhead_fraction']:.1%})")
    print(f"  of which the idle cluster's background: {figures['local-1']['idle_cpu_per_s'] * 1e3:.1f} CPU-ms per s; "
          f"the rest {figures['active_cpu_overhead_per_run_s'] * 1e3:.2f} ms per run; on a quiet machine "
          f"(wall = CPU): {figures['quiet_machine_overhead_fraction']:.1%}")
    print(f"  10,000 runs at the local-2 rate: {figures['hours_for_10000_runs_local_2'] * 60:.1f} min")
    print("  tables of serial, local-1, local-2 and external-2 equal bit for bit:",
          figures["tables_equal_bit_for_bit"])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.montecarlo", description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=300)
    p.add_argument("--scenario", type=int, default=2, choices=(1, 2, 3))
    p.add_argument("--controller", default="centralized")
    p.add_argument("--chunk", type=int, default=10)
    p.add_argument("--out", default=None, metavar="FILE.json")
    args = p.parse_args(argv)
    if args.runs < 1 or args.chunk < 1:
        p.error(f"--runs and --chunk: expected integers >= 1, found {args.runs} and {args.chunk}")
    figures = measure(args.runs, args.scenario, args.controller, args.chunk)
    _print(figures)
    if args.out:
        from pnsmpc.io.atomic import write_text_atomic

        write_text_atomic(args.out, json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    for _name in THREAD_VARIABLES:  # before numpy is imported, as in experiments.montecarlo.__main__
        os.environ[_name] = "1"
    sys.exit(main())
