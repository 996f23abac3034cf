"""Benchmark of the distributed controllers: ranking, accuracy, rho, scaling in M.

::

    OMP_NUM_THREADS=1 python -m benchmarks.distributed [--sections ranking tight rho scaling]
        [--sizes 10 100 1000] [--scaling-tsim 30] [--scaling-load-steps per-area|one]
        [--central-max 100] [--json FILE]

Prints markdown tables of figures measured in this one run. Per step (medians):
``area total`` is the sum of the areas' compute (thread CPU) times, i.e. one core doing
every area's work; ``parallel`` the slowest area, what a parallel deployment waits for;
``step CPU`` the process CPU time of the whole step in this single process (mailbox and
orchestration included); ``wall`` its wall-clock time (inflated on a loaded machine).

* ``ranking``: Dss MPCzero and MPCdiag on the three scenarios, centralized beside
  decentralized, jacobi and admm (defaults): eta, Phi, their difference to centralized,
  iterations, floats per area and step, times, statuses.
* ``tight``: admm with tolerances 1e-10 in closed loop: largest |u - u_centralized|.
* ``rho``: admm iterations and eta against rho on scenario 2.
* ``scaling``: synthetic ring-plus-chords networks: admm iterations per step, time per
  area and iteration, per step (disturbed by M load steps, or with ``--scaling-load-steps
  one`` by one); centralized beside it up to ``--central-max`` areas
  through ``make_controller`` and up to ``--sparse-max`` as ``SparseMpc`` built directly
  (``build_s``: the controller's construction only, without the network checks and the
  discretization that ``make_controller`` adds).

Exit code 2 with one line on stderr for bad arguments (nothing run).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence

import numpy as np

import pnsmpc
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.control.protocol import ControllerSpec
from pnsmpc.control.sparse import SparseMpc
from pnsmpc.distributed.admm import AdmmMpc
from pnsmpc.factory import make_controller
from pnsmpc.io.atomic import write_text_atomic
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import discretize
from pnsmpc.mpc.problem import mpc_problem
from pnsmpc.network.synthetic import synthetic_network

SECTIONS = ("ranking", "tight", "rho", "scaling")
KINDS = ("decentralized", "jacobi", "admm")


class _CpuTimed:
    """A controller whose steps' process CPU times are recorded (``cpu``), same spec."""

    def __init__(self, inner) -> None:
        self.inner, self.cpu = inner, []
        if hasattr(inner, "spec"):
            self.spec = inner.spec

    def step(self, x, load):
        t = time.process_time()
        out = self.inner.step(x, load)
        self.cpu.append(time.process_time() - t)
        return out


def _stats(result, cpu=None) -> dict:
    """Figures of one closed loop (communication ones only for distributed controllers)."""
    out = {"eta": result.eta, "phi": result.phi, "statuses": {s: result.status.count(s) for s in set(result.status)},
           "wall_median_ms": 1e3 * float(np.median(result.solve_time))}
    if cpu:
        out["cpu_median_ms"] = 1e3 * float(np.median(cpu))
    c = result.communication
    if c is not None:
        out.update(iterations_mean=float(c.iterations.mean()), iterations_max=int(c.iterations.max()),
                   floats_per_step=float(c.floats.mean()), rounds_mean=float(c.rounds.mean()),
                   parallel_median_ms=1e3 * float(np.median(c.area_times.max(axis=1))),
                   total_median_ms=1e3 * float(np.median(c.area_times.sum(axis=1))),
                   stops={s: c.stop.count(s) for s in set(c.stop)})
    return out


def _run(net, mpc, controller="centralized", options=None):
    ctrl = _CpuTimed(make_controller(net, "Dss", mpc, controller=controller, options=options))
    result = pnsmpc.simulate_closed_loop(net, ctrl)
    result.extras["cpu"] = ctrl.cpu
    return result


def ranking() -> list[dict]:
    rows = []
    for name in pnsmpc.SCENARIO_NAMES:
        net = pnsmpc.load_scenario(name)
        for mpc in ("zero", "diag"):
            ref = _run(net, mpc)
            rows.append({"scenario": name, "mpc": mpc, "controller": "centralized", **_stats(ref, ref.extras["cpu"])})
            for kind in KINDS:
                res = _run(net, mpc, kind)
                row = {"scenario": name, "mpc": mpc, "controller": kind, **_stats(res, res.extras["cpu"])}
                row["eta_vs_central_pct"] = 100.0 * (res.eta / ref.eta - 1.0)
                row["phi_vs_central_pct"] = 100.0 * (res.phi / ref.phi - 1.0)
                rows.append(row)
    return rows


def tight() -> list[dict]:
    rows = []
    opts = {"eps_primal": 1e-10, "eps_dual": 1e-10, "max_iterations": 5000}
    for name in pnsmpc.SCENARIO_NAMES:
        net = pnsmpc.load_scenario(name)
        ref, res = _run(net, "zero"), _run(net, "zero", "admm", opts)
        rows.append({"scenario": name, "max_abs_du": float(np.abs(res.u - ref.u).max()),
                     "eta_vs_central_pct": 100.0 * (res.eta / ref.eta - 1.0), **_stats(res)})
    return rows


def rho_sweep() -> list[dict]:
    net = pnsmpc.load_scenario("scenario2")
    ref = _run(net, "zero")
    rows = []
    for rho in (1e2, 3e2, 1e3, 3e3, 1e4):
        res = _run(net, "zero", "admm", {"rho": rho})
        rows.append({"rho": rho, "eta_vs_central_pct": 100.0 * (res.eta / ref.eta - 1.0), **_stats(res, res.extras["cpu"])})
    return rows


def _centralized(net, model, sparse: bool):
    """The centralized controller, condensed or (``sparse``) the sparse formulation, built directly
    from ``mpc_problem`` (its construction alone, as for admm); returns it CPU-timed, and its
    construction time."""
    s = net.mpc
    spec = ControllerSpec(kind="centralized", mpc="zero", model=model, N=int(s.N),
                          Q=tuple(float(q) for q in s.Q), R=float(s.R), design_scope="whole network")
    problem = mpc_problem(net, model)
    start = time.perf_counter()
    cent = SparseMpc(problem, "schur", spec=spec) if sparse else CentralizedMpc(problem, spec=spec)
    return _CpuTimed(cent), time.perf_counter() - start


def scaling(sizes: Sequence[int], tsim: int, central_max: int, sparse_max: int = 0,
            load_steps: str = "per-area") -> list[dict]:
    """The scaling rows; ``load_steps``: ``"per-area"`` (the synthetic default, M load steps at
    random samples in [5, Tsim/2], so about M/6 areas step at once) or ``"one"`` (one load
    step in one area)."""
    rows = []
    for M in sizes:
        net = synthetic_network(M, seed=0, Tsim=tsim, n_load_steps=M if load_steps == "per-area" else 1)
        model = discretize(continuous_model(net), "Dss", net.Ts)
        t = time.perf_counter()
        # the class directly: build_s is the controller's construction alone (module docstring)
        ctrl = _CpuTimed(AdmmMpc(net, model))
        build = time.perf_counter() - t
        res = pnsmpc.simulate_closed_loop(net, ctrl)
        c = res.communication
        per_iter = c.area_times.sum(axis=1) / (M * np.maximum(c.iterations, 1))
        row = {"M": M, "controller": "admm", "load_steps": len(net.load_steps), "build_s": build,
               **_stats(res, ctrl.cpu),
               "area_iteration_median_us": 1e6 * float(np.median(per_iter))}
        rows.append(row)
        print(f"# done: M = {M} admm: {json.dumps(row, default=float)}", file=sys.stderr, flush=True)
        if M <= max(central_max, sparse_max):
            cent, build = _centralized(net, model, sparse=M > central_max)
            ref = pnsmpc.simulate_closed_loop(net, cent)
            rows.append({"M": M, "controller": "centralized", "build_s": build, **_stats(ref, cent.cpu)})
            row["eta_vs_central_pct"] = 100.0 * (res.eta / ref.eta - 1.0)
            row["max_abs_du"] = float(np.abs(res.u - ref.u).max())
            rows[-1]["formulation"] = type(cent.inner).__name__
            print(f"# done: M = {M} centralized: {json.dumps(rows[-1], default=float)}", file=sys.stderr, flush=True)
    return rows


def plot_scaling(rows: list[dict], path: str) -> None:
    """Iterations per step and times per step against M (log axes), written atomically."""
    from matplotlib.figure import Figure

    from pnsmpc.io.atomic import atomic_path

    admm = sorted((r for r in rows if r["controller"] == "admm"), key=lambda r: r["M"])
    cent = sorted((r for r in rows if r["controller"] != "admm"), key=lambda r: r["M"])
    fig = Figure(figsize=(10, 3.6))
    ax1, ax2 = fig.subplots(1, 2)
    Ms = [r["M"] for r in admm]
    ax1.plot(Ms, [r["iterations_mean"] for r in admm], "o-", label="mean")
    ax1.plot(Ms, [r["iterations_max"] for r in admm], "s--", label="max")
    ax1.set(xscale="log", xlabel="areas M", ylabel="ADMM iterations per step", title="iterations")
    for key, label in (("parallel_median_ms", "admm: slowest area"), ("total_median_ms", "admm: all areas, one core"),
                       ("cpu_median_ms", "admm: whole step, one process")):
        ax2.plot(Ms, [r[key] for r in admm], "o-", label=label)
    if cent:
        ax2.plot([r["M"] for r in cent], [r["cpu_median_ms"] for r in cent], "k^-", label="centralized")
    ax2.set(xscale="log", yscale="log", xlabel="areas M", ylabel="CPU per step [ms] (median)", title="time per step")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", linewidth=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")


def _fmt(value, spec=".4g") -> str:
    return "-" if value is None else format(value, spec)


def _print_ranking(rows) -> None:
    print("| scenario | MPC | controller | eta | vs cent. % | Phi | vs cent. % | iter mean/max | floats/area/step "
          "| parallel ms | area total ms | step CPU ms | wall ms | statuses |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        it = f"{r['iterations_mean']:.2f}/{r['iterations_max']}" if "iterations_mean" in r else "-"
        print(f"| {r['scenario']} | {r['mpc']} | {r['controller']} | {r['eta']:.6f} | "
              f"{_fmt(r.get('eta_vs_central_pct'), '+.4f')} | {r['phi']:.6f} | {_fmt(r.get('phi_vs_central_pct'), '+.3f')} | "
              f"{it} | {_fmt(r.get('floats_per_step'), '.1f')} | {_fmt(r.get('parallel_median_ms'), '.3f')} | "
              f"{_fmt(r.get('total_median_ms'), '.3f')} | {_fmt(r.get('cpu_median_ms'), '.3f')} | {r['wall_median_ms']:.3f} | "
              f"{r['statuses']} |")


def _print_rows(rows, keys) -> None:
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(_fmt(r.get(k)) if not isinstance(r.get(k), (str, dict)) else str(r.get(k))
                                for k in keys) + " |")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.distributed", description=__doc__.split("\n\n")[0])
    p.add_argument("--sections", nargs="+", default=list(SECTIONS), metavar="S")
    p.add_argument("--sizes", nargs="+", type=int, default=[10, 100, 1000], metavar="M")
    p.add_argument("--scaling-tsim", type=int, default=30, metavar="T")
    p.add_argument("--scaling-load-steps", default="per-area", choices=("per-area", "one"),
                   help="synthetic disturbances: M load steps (default) or one load step in one area")
    p.add_argument("--central-max", type=int, default=100, metavar="M",
                   help="centralized beside admm up to M areas, built by make_controller")
    p.add_argument("--sparse-max", type=int, default=1000, metavar="M",
                   help="beyond --central-max and up to M: the sparse centralized MPC built directly")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--plot-from", nargs="+", default=None, metavar="JSON",
                   help="only draw the scaling plot (--plot) from the scaling rows of these JSON files")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="scaling plot (with --plot-from)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    bad = [s for s in args.sections if s not in SECTIONS]
    if bad or any(M < 2 for M in args.sizes) or args.scaling_tsim < 1:
        what = (f"--sections: expected some of {', '.join(SECTIONS)}, found {bad[0]!r}" if bad
                else "--sizes: expected integers >= 2" if any(M < 2 for M in args.sizes)
                else "--scaling-tsim: expected an integer >= 1")
        print(f"{parser.prog}: error: {what}", file=sys.stderr)
        return 2
    if args.plot_from:
        if not args.plot:
            print(f"{parser.prog}: error: --plot-from needs --plot FILE.png", file=sys.stderr)
            return 2
        rows = [r for p in args.plot_from for r in json.loads(open(p, encoding="utf-8").read()).get("scaling", [])]
        plot_scaling(rows, args.plot)
        return 0
    out: dict = {}
    if "ranking" in args.sections:
        out["ranking"] = ranking()
        print("\n### Ranking (Dss)\n")
        _print_ranking(out["ranking"])
    if "tight" in args.sections:
        out["tight"] = tight()
        print("\n### admm at tolerance 1e-10 (closed loop, MPCzero)\n")
        _print_rows(out["tight"], ["scenario", "max_abs_du", "eta_vs_central_pct", "iterations_mean", "iterations_max"])
    if "rho" in args.sections:
        out["rho"] = rho_sweep()
        print("\n### admm against rho (scenario 2, MPCzero, tolerances 1e-5)\n")
        _print_rows(out["rho"], ["rho", "eta_vs_central_pct", "iterations_mean", "iterations_max",
                                 "total_median_ms", "cpu_median_ms", "statuses"])
    if "scaling" in args.sections:
        out["scaling"] = scaling(args.sizes, args.scaling_tsim, args.central_max, args.sparse_max,
                                 args.scaling_load_steps)
        print(f"\n### Scaling (ring + chords, seed 0, Tsim {args.scaling_tsim}, MPCzero)\n")
        _print_rows(out["scaling"], ["M", "controller", "load_steps", "build_s", "iterations_mean", "iterations_max",
                                     "area_iteration_median_us", "parallel_median_ms", "total_median_ms",
                                     "cpu_median_ms", "wall_median_ms", "eta_vs_central_pct", "max_abs_du", "statuses"])
    if args.json:
        write_text_atomic(args.json, json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
