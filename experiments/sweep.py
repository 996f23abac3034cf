"""Command line: run the benchmark's experiments and compare them with the paper.

::

    python -m experiments.sweep [--scenario 1 2 3 pnp | --network FILE.toml ...]
                                [--discretization D Dss] [--mpc full diag zero]
                                [--controller centralized ...] [--solver daqp]
                                [--jobs N] [--out DIR] [--no-plots] [--quiet]

With no arguments: the 18 experiments of the paper (3 scenarios x D/Dss x
MPCfull/MPCdiag/MPCzero), tables printed with the paper's values beside ours. Into
``--out`` (default ``results/``): ``results.json``, ``results.csv``, ``tables.md``,
``<scenario>/<D|Dss>_MPC<mpc>/dataSim.mat`` per experiment (``<D|Dss>_<controller>_MPC<mpc>``
for a controller other than the centralized one), ``<scenario>/<D|Dss>.png`` plots and
``manifest.json``, the list of this run's files: a later sweep into the same folder
replaces the files an earlier one listed and leaves every other file alone. List flags
add up (``--mpc full --mpc zero`` is ``--mpc full zero``). Each controller runs every
discretization and terminal design asked for (or the defaults) that it supports; the others
are skipped and stated up front, in ``results.json`` and in ``tables.md``. Every argument,
network and experiment is validated before anything runs (the memory of its trajectories
and controller, values against what the numerics carry); what runs but may not be what was
meant (load steps beyond an area's ``u_max``, load steps of areas out of the network, an
implausible ``theta_max``) is stated up front, and it still runs. Every step of every
controller is checked (:mod:`pnsmpc.sim.checks`): a rejected step ends that experiment as
failed (step, kind, detail, traceback in its record; the partial ``dataSim.mat`` kept), the
others and every report are still written. Builds and closed loops longer than 2 s show
their progress on stderr.
"""


from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import sys
import tempfile
import time

if __name__ == "__main__":
    # The command line works on small dense matrices (4-20 states per LMI cone, 10 x 10
    # exponentials), where OpenBLAS's threads only cost: on this 2-core machine one diag design
    # took 1.5 s with the default threads and 0.56 s with one (measured). Set before numpy is
    # imported; a value the user set is kept. Library imports never touch these variables.
    for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_name, "1")

from collections.abc import Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from pathlib import Path

from experiments.cli import OneLineErrorParser, UsageError
from experiments.manifest import read_manifest, remove_stale, write_manifest
from experiments.report import console_text, write_reports
from experiments.runner import (
    DISCRETIZATION_NAMES,
    MPC_NAMES,
    ExperimentOutcome,
    ExperimentSpec,
    experiment_key,
    failed_outcome,
    run_experiment,
)
from pnsmpc import (
    SCENARIO_NAMES,
    Network,
    NetworkError,
    NetworkFileError,
    PnsmpcError,
    load_scenario,
    read_network,
    save_mat,
)
from pnsmpc.control.preflight import check_network, network_notes
from pnsmpc.factory import DISTRIBUTED_KINDS, supported_mpc
from pnsmpc.network.scenarios import BUILTIN_NAMES

EXIT_CODES = """\
exit codes:
  0    every experiment ok
  1    some experiment failed or was degraded (recorded in the outputs; the others still ran)
  2    bad usage or input, refused before any work (one line on stderr, nothing written)
  130  interrupted"""
_COST = {"full": 0, "diag": 1, "zero": 2}  # submission rank in a process pool
LOCAL_DISCRETIZATIONS = ("Dss",)
"""The model of every distributed controller (:func:`pnsmpc.make_controller` refuses ``D``:
their local problems are the Dss partition's)."""
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m experiments.sweep``."""
    from pnsmpc import __version__

    p = OneLineErrorParser(prog="python -m experiments.sweep", description=__doc__.split("\n\n")[0],
                epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s (pnsmpc {__version__})")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", nargs="+", action="extend", default=None, metavar="S",
                     help="built-in scenarios: 1 2 3 or scenario1 ..., or pnp (areas join and leave; "
                          "default: the three scenarios)")
    src.add_argument("--network", nargs="+", action="extend", default=None, metavar="FILE.toml",
                     help="user network files instead of the built-in scenarios (no paper comparison)")
    p.add_argument("--discretization", nargs="+", action="extend", default=None, metavar="D",
                   help="D and/or Dss (default: both)")
    p.add_argument("--mpc", nargs="+", action="extend", default=None, metavar="M",
                   help="full, diag and/or zero (default: all three)")
    p.add_argument("--controller", nargs="+", action="extend", default=None, metavar="C",
                   help="centralized (default), a distributed kind, or package.module:factory; each runs the "
                        "discretizations and MPC designs it supports (the others are skipped, and said so)")
    p.add_argument("--solver", default="auto", help="QP solver of the controller (default: auto = daqp, the fastest measured)")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="parallel worker processes (default 1)")
    p.add_argument("--out", default="results", metavar="DIR", help="output folder (default: results/)")
    p.add_argument("--no-plots", action="store_true", help="do not draw the PNG plots")
    p.add_argument("--quiet", action="store_true",
                   help="no progress (experiments, long builds and closed loops) and no tables on the terminal; "
                        "refusals and notes are still printed")
    return p


def _pick(values: Sequence[str], allowed: Sequence[str], what: str, aliases: dict[str, str]) -> list[str]:
    chosen = []
    for value in values:
        key = aliases.get(str(value).lower())
        if key is None:
            raise UsageError(f"unknown {what} {value!r}: expected one of {', '.join(allowed)}")
        chosen.append(key)
    return [a for a in allowed if a in chosen]  # canonical order, duplicates dropped


def _networks(args: argparse.Namespace) -> tuple[list[tuple[Network, str]], bool]:
    """The networks to run with where each comes from (its file, or the built-in name)."""
    if args.network is None:
        aliases = {n: n for n in BUILTIN_NAMES} | {n[-1]: n for n in SCENARIO_NAMES}  # and "pnp" (events)
        names = _pick(args.scenario or SCENARIO_NAMES, BUILTIN_NAMES, "scenario", aliases)
        return [(load_scenario(n), n) for n in names], True
    nets, seen = [], {}
    for path in args.network:
        try:
            net = read_network(path)
        except NetworkFileError as exc:
            raise UsageError(str(exc)) from None
        if not _SAFE_NAME.match(net.name):
            raise UsageError(f"{path}: name: expected letters, digits, '.', '_' or '-' (it names the output "
                             f"folder), found {net.name!r}")
        if net.name in seen:
            raise UsageError(f"{path}: name: expected a name not used by another network file, "
                             f"found {net.name!r} (also in {seen[net.name]})")
        seen[net.name] = path
        nets.append((net, path))
    return nets, False


def _preflight(specs: Sequence[ExperimentSpec], where: dict[str, str]) -> None:
    """Refuse, before any work, an experiment that cannot run (memory of its trajectories and
    controller, numerics), naming the network and the field."""
    done = set()
    for spec in specs:
        key = (spec.network.name, spec.controller, spec.discretization, spec.mpc)
        if key in done:
            continue
        done.add(key)
        try:
            check_network(spec.network, controller=spec.controller, discretization=spec.discretization,
                          mpc=spec.mpc)
        except NetworkError as exc:
            raise UsageError(f"{where[spec.network.name]}: {exc}") from None


def _check_solver(name: str) -> str:
    if name == "auto":
        return name
    from pnsmpc.qp.backend import check_solver_name

    try:
        return check_solver_name(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _check_out(out: Path) -> None:
    """Fail unless ``out`` is (or can be created as) a writable folder; writes nothing lasting."""
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"--out {out}: {probe} is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(dir=probe, prefix=".sweep-write-test.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write in {probe} ({exc.strerror or exc})") from None


def resolve(args: argparse.Namespace) -> tuple[list[ExperimentSpec], Path, list[str]]:
    """Validate the parsed arguments and list the experiments, in a fixed order.

    Returns
    -------
    specs : list of ExperimentSpec
    out : Path
    skipped : list of str
        The combinations asked for that a controller does not support, and why (not run).

    Raises
    ------
    UsageError
        On any unknown name, bad network file, bad solver, bad ``--jobs``, unwritable ``--out``,
        nothing left to run, or an experiment that cannot run (:func:`_preflight`).
    """
    discs = _pick(args.discretization or DISCRETIZATION_NAMES, DISCRETIZATION_NAMES, "discretization",
                  {d.lower(): d for d in DISCRETIZATION_NAMES})
    mpcs = _pick(args.mpc or MPC_NAMES, MPC_NAMES, "MPC",
                 {m: m for m in MPC_NAMES} | {f"mpc{m}": m for m in MPC_NAMES})
    controllers, skipped = _controllers(args.controller or ["centralized"], discs, mpcs)
    nets, builtin = _networks(args)
    solver = _check_solver(args.solver)
    if args.jobs < 1:
        raise UsageError(f"--jobs: expected an integer >= 1, found {args.jobs}")
    out = Path(args.out)
    _check_out(out)
    specs = [ExperimentSpec(net, d, m, solver, builtin, controller=c, progress=not args.quiet)
             for net, _ in nets for c, combos in controllers for d, m in combos]
    _preflight(specs, {net.name: where for net, where in nets})
    return specs, out, skipped


def _controllers(names: Sequence[str], discs: list[str],
                 mpcs: list[str]) -> tuple[list[tuple[str, list[tuple[str, str]]]], list[str]]:
    """Each controller (validated, in the given order) with the (discretization, MPC) it runs,
    and one line per combination asked for that it does not support (skipped, the same whether
    the list was given or is the default).

    Raises
    ------
    UsageError
        For an unknown controller, or when no controller has anything to run.
    """
    out: list[tuple[str, list[tuple[str, str]]]] = []
    skipped: list[str] = []
    for name in dict.fromkeys(names):
        try:
            supported = supported_mpc(name)
        except PnsmpcError as exc:
            raise UsageError(f"--controller {name}: {exc}") from None
        ok_discs = [d for d in discs if name not in DISTRIBUTED_KINDS or d in LOCAL_DISCRETIZATIONS]
        ok_mpcs = [m for m in mpcs if m in supported]
        if len(ok_discs) < len(discs):
            skipped.append(f"--controller {name}: skipped {', '.join(d for d in discs if d not in ok_discs)} "
                           f"(a distributed controller runs on the {', '.join(LOCAL_DISCRETIZATIONS)} partition)")
        if len(ok_mpcs) < len(mpcs):
            skipped.append(f"--controller {name}: skipped {', '.join(f'MPC{m}' for m in mpcs if m not in ok_mpcs)} "
                           f"(it supports {', '.join(f'MPC{m}' for m in MPC_NAMES if m in supported)})")
        out.append((name, [(d, m) for d in ok_discs for m in ok_mpcs]))
    if not any(combos for _, combos in out):
        raise UsageError("nothing to run: " + "; ".join(skipped))
    return out, skipped


def note_lines(specs: Sequence[ExperimentSpec]) -> list[str]:
    """What runs but may not be what was meant (:func:`pnsmpc.control.preflight.network_notes`:
    overloads, load steps of absent areas, implausible bounds), once per network, before the run."""
    lines, seen = [], set()
    for spec in specs:
        if spec.network.name not in seen:
            seen.add(spec.network.name)
            lines += [f"{spec.network.name}: {note}" for note in network_notes(spec.network)]
    return lines


def _progress(done: int, total: int, outcome: ExperimentOutcome) -> None:
    rec = outcome.record
    key = experiment_key(rec["scenario"], rec["discretization"], rec["mpc"], rec["controller"])
    vals = "" if rec["eta"] is None else f"eta={rec['eta']:.6f} phi={rec['phi']:.6f}"
    extra = f"  ({rec['reason']})" if rec["status"] != "ok" else ""
    wall = rec["timings"].get("wall_time", 0.0)
    print(f"[{done:>2}/{total}] {key:<24} {rec['status']:<8} {vals}  {wall:.2f} s{extra}", file=sys.stderr, flush=True)


def _save(outcome: ExperimentOutcome, spec: ExperimentSpec, out: Path) -> Path | None:
    """Write the experiment's ``dataSim.mat``; the path written, or None (failed experiment)."""
    target = out / spec.key / "dataSim.mat"
    if outcome.result is None:
        target.unlink(missing_ok=True)  # no stale result from an earlier run
        return None
    target.parent.mkdir(parents=True, exist_ok=True)
    save_mat(outcome.result, target)
    return target


class _Plots:
    """Draws one PNG per (network, discretization) as soon as all its experiments are done."""

    def __init__(self, specs: Sequence[ExperimentSpec], out: Path, enabled: bool, pool: Executor | None) -> None:
        self.out, self.enabled, self.pool = out, enabled, pool
        self.pending: dict[tuple[str, str], int] = {}
        for spec in specs:
            key = (spec.network.name, spec.discretization)
            self.pending[key] = self.pending.get(key, 0) + 1
        self.done: dict[tuple[str, str], list[tuple[int, ExperimentSpec, ExperimentOutcome]]] = {}
        self.futures: list[Future] = []
        self.written: list[Path] = []

    def add(self, k: int, spec: ExperimentSpec, outcome: ExperimentOutcome) -> None:
        key = (spec.network.name, spec.discretization)
        self.done.setdefault(key, []).append((k, spec, outcome))
        self.pending[key] -= 1
        if not self.enabled or self.pending[key]:
            return
        done = [o for _, _, o in sorted(self.done[key], key=lambda t: t[0])]
        results = [o.result for o in done if o.result is not None]
        missing = [f"{o.record['controller']} MPC{o.record['mpc']}: {o.record['reason']}" for o in done
                   if o.result is None]
        from experiments.plots import plot_scenario  # matplotlib only when plotting

        args = (spec.network, results, self.out / key[0] / f"{key[1]}.png", missing, key[1])
        self.written.append(args[2])
        if self.pool is None:
            plot_scenario(*args)
        else:
            self.futures.append(self.pool.submit(plot_scenario, *args))

    def wait(self) -> None:
        for fut in self.futures:
            fut.result()  # a plot that cannot be written raises here (OSError)


def run_all(specs: Sequence[ExperimentSpec], out: Path, jobs: int, quiet: bool,
            plots: bool = False, written: list[Path] | None = None) -> list[ExperimentOutcome]:
    """Run the experiments (in ``jobs`` processes), saving each ``dataSim.mat`` as it finishes.

    Parameters
    ----------
    specs : sequence of ExperimentSpec
    out : Path
        Existing output folder.
    jobs : int
        1 runs everything in this process; more uses a spawn-based process pool.
    quiet : bool
        No progress line per finished experiment (on stderr).
    plots : bool
        Also draw ``<network>/<discretization>.png`` (in the pool when ``jobs > 1``).
    written : list of Path, optional
        Every file written is appended to it (for the manifest).

    Returns
    -------
    list of ExperimentOutcome
        In the order of ``specs``, whatever the order of completion.
    """
    outcomes: list[ExperimentOutcome | None] = [None] * len(specs)

    def finish(k: int, outcome: ExperimentOutcome, done: int, drawer: _Plots) -> None:
        outcomes[k] = outcome
        saved = _save(outcome, specs[k], out)
        if saved is not None and written is not None:
            written.append(saved)
        if not quiet:
            _progress(done, len(specs), outcome)
        drawer.add(k, specs[k], outcome)

    if jobs == 1:
        drawer = _Plots(specs, out, plots, None)
        for k, spec in enumerate(specs):
            finish(k, run_experiment(spec), k + 1, drawer)
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(jobs, len(specs)), mp_context=ctx) as pool:
            drawer = _Plots(specs, out, plots, pool)
            # longest first (LMI designs, bigger networks) for a better balance; order of results is fixed
            order = sorted(range(len(specs)), key=lambda k: (_COST[specs[k].mpc], -specs[k].network.n_states, k))
            futures = {pool.submit(run_experiment, specs[k]): k for k in order}
            try:
                for done, fut in enumerate(as_completed(futures), 1):
                    k = futures[fut]
                    try:
                        outcome = fut.result()
                    except Exception as exc:  # e.g. a worker killed by a crash in native code
                        outcome = failed_outcome(specs[k], f"worker process failed ({type(exc).__name__}: {exc})")
                    finish(k, outcome, done, drawer)
                drawer.wait()
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    if written is not None:
        written.extend(drawer.written)
    return [o for o in outcomes if o is not None]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (see the module docstring)."""
    args = build_parser().parse_args(argv)
    try:
        specs, out, skipped = resolve(args)
    except UsageError as exc:
        print(f"python -m experiments.sweep: error: {exc}", file=sys.stderr)
        return 2
    for line in skipped + note_lines(specs):
        print(f"python -m experiments.sweep: note: {line}", file=sys.stderr)
    start = time.perf_counter()
    previous, note = read_manifest(out)
    if note:
        print(f"python -m experiments.sweep: note: {note}", file=sys.stderr)
    try:
        out.mkdir(parents=True, exist_ok=True)
        written: list[Path] = []
        outcomes = run_all(specs, out, args.jobs, args.quiet, plots=not args.no_plots, written=written)
        records = [o.record for o in outcomes]
        written += write_reports(records, out, {"wall_time": time.perf_counter() - start, "jobs": args.jobs,
                                                "plots": not args.no_plots}, skipped)
        current = write_manifest(out, written)
        remove_stale(out, previous, [p.relative_to(out).as_posix() for p in written + [current]])
    except KeyboardInterrupt:
        print("python -m experiments.sweep: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # OutputWriteError names the file
        print(f"python -m experiments.sweep: error: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(console_text(records), end="")
        bad = sum(r["status"] != "ok" for r in records)
        print(f"{len(records)} experiments, {bad} not ok, {time.perf_counter() - start:.1f} s wall; "
              f"results in {out}/", file=sys.stderr)
    return 1 if any(r["status"] != "ok" for r in records) else 0


if __name__ == "__main__":
    sys.exit(main())
