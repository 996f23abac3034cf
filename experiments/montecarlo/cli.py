"""Command line of the Monte Carlo robustness studies.

::

    python -m experiments.montecarlo --runs R [--scenario 1 2 3 pnp ...] [--network FILE.toml ...] \\
        --controller centralized ... [--mpc zero] [--mismatch F ...] [--seed K] [--noise SIGMA] \\
        [--load-max L] [--discretization Dss] [--workers N | --scheduler ADDRESS_OR_FILE] [--chunk C] \\
        [--retries 2] [--no-plots] [--quiet] --out DIR
    python -m experiments.montecarlo replay --out DIR --scenario S --run R --controller K [--mpc M] [--mismatch F]
        [--save FILE]

A study writes ``DIR/study.json`` (its arguments, the network files' contents included),
``DIR/runs.csv`` (streamed as runs complete), ``DIR/summary.md``, ``DIR/summary.json``,
``DIR/distributions.png``, ``DIR/eta_vs_mismatch.png`` and ``DIR/worst/.../dataSim.mat``. The
same command run again resumes (runs already in the table are skipped, runs that ended in an
error are done again; a larger ``--runs`` extends the study); other arguments on the same
folder are refused. ``--workers 0`` runs in this process without Dask.

Exit codes: 0 done, every run without error (runs with non-optimal steps are results,
recorded in the table); 1 some run ended in an error (recorded in the table and the
summary; the same command retries them), or a replay that differs from the table; 2 bad
arguments (one line on stderr, nothing written); 130 interrupted (rerun the command to
resume).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from experiments.cli import OneLineErrorParser, UsageError
from experiments.montecarlo.execution import SCHEME_PREFIXES, probe_scheduler, run_study
from experiments.montecarlo.plots import plot_study
from experiments.montecarlo.replay import load_config, replay, save_worst
from experiments.montecarlo.store import check_study
from experiments.montecarlo.store import parse_scenario as parse_stored_scenario
from experiments.montecarlo.summary import markdown, safe_name, scenario_title, summarize, write_summary
from experiments.montecarlo.task import StudyConfig, controller_for, nominal
from experiments.progress import elapsed
from lmi.errors import LmiError
from pnsmpc.control.preflight import network_notes
from pnsmpc.errors import NetworkFileError, PnsmpcError
from pnsmpc.factory import MPC_NAMES
from pnsmpc.model.discretize import SCHEMES
from pnsmpc.network.netfile import network_to_text, read_network
from pnsmpc.network.scenarios import BUILTIN_NAMES, SCENARIO_NAMES

__all__ = ["build_parser", "main"]

SCENARIOS = tuple(range(1, len(SCENARIO_NAMES) + 1))
DEFAULT_WORKERS = 2


def build_parser() -> argparse.ArgumentParser:
    """The parser of a study (``replay`` has its own, :func:`build_replay_parser`)."""
    p = OneLineErrorParser(prog="python -m experiments.montecarlo", description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, required=True, metavar="R",
                   help="runs per scenario (a larger number on a finished study extends it)")
    p.add_argument("--scenario", nargs="+", action="extend", default=None, metavar="S",
                   help="built-in scenarios: 1 2 3 (or scenario1 ...) and pnp")
    p.add_argument("--network", nargs="+", action="extend", default=None, metavar="FILE.toml",
                   help="network files (their contents are stored with the study)")
    p.add_argument("--controller", nargs="+", default=["centralized"], metavar="K",
                   help="controller kinds of pnsmpc.make_controller (default: centralized)")
    p.add_argument("--mpc", nargs="+", default=["zero"], choices=MPC_NAMES, help="terminal designs (default: zero)")
    p.add_argument("--mismatch", type=float, nargs="+", default=[0.1], metavar="F",
                   help="levels F: plant parameters deviate by a factor in [1-F, 1+F]; several levels reuse "
                        "each run's variates, scaled (default 0.1)")
    p.add_argument("--seed", type=int, default=0, metavar="K", help="study seed (default 0)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="measurement noise on x (default 0)")
    p.add_argument("--load-max", type=float, default=None, metavar="L",
                   help="largest |level| of a drawn load step (default: the scenario's largest)")
    p.add_argument("--discretization", default="Dss", choices=SCHEMES, help="controller model (default Dss)")
    p.add_argument("--solver", default="auto", help="QP plugin of the centralized controller (default auto)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="embedded LocalCluster processes; 0: in this process (default 2)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="tcp://host:port or a scheduler file of an existing Dask cluster")
    p.add_argument("--chunk", type=int, default=None, metavar="C",
                   help="runs per Dask task (default: about 8 tasks per worker, at most 100 runs each)")
    p.add_argument("--retries", type=int, default=2, help="Dask retries of a failed task (default 2)")
    p.add_argument("--out", required=True, metavar="DIR", help="study folder")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary on stdout")
    return p


def build_replay_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m experiments.montecarlo replay``."""
    p = OneLineErrorParser(prog="python -m experiments.montecarlo replay",
                description="Re-run one run of a study alone and save it as dataSim.mat.")
    p.add_argument("--out", required=True, metavar="DIR", help="the study's folder")
    p.add_argument("--scenario", required=True, metavar="S", help="1, 2, 3, pnp or a network file's name")
    p.add_argument("--run", type=int, required=True, metavar="R")
    p.add_argument("--controller", required=True, metavar="K")
    p.add_argument("--mpc", default=None, choices=MPC_NAMES, help="needed when the study has several")
    p.add_argument("--mismatch", type=float, default=None, metavar="F", help="needed when the study has several")
    p.add_argument("--save", default=None, metavar="FILE",
                   help="where to save dataSim.mat (default DIR/replay/scenario<S>_run<R>_<K>_MPC<M>/dataSim.mat)")
    return p


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise UsageError(message)


def parse_scenario(text: str) -> int | str:
    """A built-in scenario as a study names it: 1, 2, 3 (also ``"scenario2"``) or ``"pnp"``.

    Raises
    ------
    UsageError
        For any other name.
    """
    key = text[len("scenario"):] if text.startswith("scenario") else text
    if key.isdigit() and int(key) in SCENARIOS:
        return int(key)
    _require(text in BUILTIN_NAMES and text not in SCENARIO_NAMES,
             f"--scenario: expected some of {' '.join(map(str, SCENARIOS))} (or {', '.join(SCENARIO_NAMES)}) or "
             f"{', '.join(n for n in BUILTIN_NAMES if n not in SCENARIO_NAMES)}, found {text}")
    return text


def _networks(args: argparse.Namespace) -> tuple[tuple[int | str, ...], tuple[tuple[str, str], ...]]:
    """The study's scenarios (built-in, then the files' network names) and the files' networks."""
    builtin = tuple(parse_scenario(str(s)) for s in args.scenario or ())
    own = []
    for path in args.network or ():
        try:
            net = read_network(path)
        except NetworkFileError as exc:
            raise UsageError(str(exc)) from None
        _require(net.name not in BUILTIN_NAMES and not net.name.isdigit(),
                 f"{path}: name: expected a name other than a built-in scenario's, found {net.name!r}")
        own.append((net.name, network_to_text(net)))
    scenarios = builtin + tuple(name for name, _ in own)
    _require(bool(scenarios), "expected --scenario and/or --network")
    _require(len(set(scenarios)) == len(scenarios), f"--scenario/--network: repeated scenario in {list(scenarios)}")
    return scenarios, tuple(own)


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    """Check a study's arguments (UsageError naming the argument) and build its StudyConfig."""
    _require(args.runs >= 1, f"--runs: expected an integer >= 1, found {args.runs}")
    scenarios, networks = _networks(args)
    _require(len(set(args.controller)) == len(args.controller), f"--controller: repeated value in {args.controller}")
    _require(len(set(args.mpc)) == len(args.mpc), f"--mpc: repeated value in {args.mpc}")
    bad = [f for f in args.mismatch if not (math.isfinite(f) and 0 <= f < 1)]
    _require(not bad, f"--mismatch: expected numbers in [0, 1), found {bad[0] if bad else ''}")
    _require(len(set(args.mismatch)) == len(args.mismatch), f"--mismatch: repeated value in {args.mismatch}")
    _require(args.seed >= 0, f"--seed: expected an integer >= 0, found {args.seed}")
    _require(math.isfinite(args.noise) and args.noise >= 0, f"--noise: expected a number >= 0, found {args.noise}")
    _require(args.load_max is None or (math.isfinite(args.load_max) and args.load_max > 0),
             f"--load-max: expected a number > 0, found {args.load_max}")
    _require(args.workers is None or args.workers >= 0, f"--workers: expected an integer >= 0, found {args.workers}")
    _require(args.chunk is None or args.chunk >= 1, f"--chunk: expected an integer >= 1, found {args.chunk}")
    _require(args.retries >= 0, f"--retries: expected an integer >= 0, found {args.retries}")
    if args.scheduler is not None and not args.scheduler.startswith(SCHEME_PREFIXES):
        _require(Path(args.scheduler).is_file(),
                 f"--scheduler: expected an address like tcp://host:8786 or an existing scheduler file, "
                 f"found {args.scheduler!r}")
    out = Path(args.out)
    _require(not out.exists() or out.is_dir(), f"--out: expected a folder, found a file {out}")
    return StudyConfig(scenarios=scenarios, controllers=tuple(args.controller), mpc=tuple(args.mpc),
                       runs=args.runs, mismatch=tuple(map(float, args.mismatch)), seed=args.seed,
                       noise=float(args.noise),
                       load_max=None if args.load_max is None else float(args.load_max),
                       discretization=args.discretization, solver=args.solver, networks=networks)


def _check_controllers(config: StudyConfig, quiet: bool) -> None:
    """Build every controller and terminal design once (first scenario, cached in this process),
    so that a bad name, an unsupported design, a controller that cannot fit in memory or an
    infeasible terminal design fails up front (a build over 2 s shows its progress)."""
    for kind in config.controllers:
        for mpc in config.mpc:
            try:
                with elapsed(f"{kind} MPC{mpc}: building", enabled=not quiet):
                    controller_for(config, config.scenarios[0], kind, mpc)
            except (PnsmpcError, LmiError) as exc:
                raise UsageError(f"--controller {kind} --mpc {mpc}: {exc}") from exc
            except Exception as exc:  # a user's factory may raise anything
                raise UsageError(f"--controller {kind} --mpc {mpc}: the factory raised "
                                 f"{type(exc).__name__}: {exc}") from exc


def _notes(config: StudyConfig) -> None:
    """What runs but may not be what was meant, per scenario, before any work (on stderr)."""
    for s in config.scenarios:
        for note in network_notes(nominal(config, s)):
            print(f"python -m experiments.montecarlo: note: {scenario_title(s)}: {note}", file=sys.stderr)


def _study(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(argv)
    config = config_from_args(args)
    out = Path(args.out)
    check_study(out, config)
    if args.scheduler is not None:
        probe_scheduler(args.scheduler)  # an unreachable cluster is refused now, in seconds
    _notes(config)
    _check_controllers(config, args.quiet)
    workers = DEFAULT_WORKERS if args.workers is None else args.workers
    outcome = run_study(config, out, workers=workers, scheduler=args.scheduler, chunk=args.chunk,
                        retries=args.retries, quiet=args.quiet)
    replays = save_worst(config, outcome.rows, out)
    summary = summarize(config, outcome.rows, out, [r.matches for r in replays])
    write_summary(summary, out)
    if not args.no_plots:
        plot_study(outcome.rows, out)
    errors = sum(r["status"] == "error" for r in outcome.rows)
    if not args.quiet:
        print(markdown(summary), end="")
        print(f"{outcome.runs_done} runs done, {outcome.runs_skipped} resumed from the table, "
              f"{outcome.compute_time:.1f} s; results in {out}")
    if errors:
        print(f"python -m experiments.montecarlo: {errors} of {len(outcome.rows)} runs ended in an error (column "
              f"reason of {out / 'runs.csv'}); run the same command again to retry them", file=sys.stderr)
    return 1 if errors else 0


def _replay(argv: Sequence[str]) -> int:
    args = build_replay_parser().parse_args(argv)
    out = Path(args.out)
    config = load_config(out)
    scenario = parse_stored_scenario(args.scenario)
    _require(scenario in config.scenarios,
             f"--scenario: the study has {list(config.scenarios)}, found {args.scenario}")
    _require(0 <= args.run < config.runs, f"--run: expected 0 .. {config.runs - 1}, found {args.run}")
    _require(args.controller in config.controllers,
             f"--controller: the study has {' '.join(config.controllers)}, found {args.controller}")
    mpc = args.mpc or (config.mpc[0] if len(config.mpc) == 1 else None)
    _require(mpc in config.mpc, f"--mpc: expected one of {' '.join(config.mpc)}, found {args.mpc}")
    F = args.mismatch if args.mismatch is not None else (config.mismatch[0] if len(config.mismatch) == 1 else None)
    _require(F in config.mismatch, f"--mismatch: expected one of {' '.join(map(str, config.mismatch))}, found {F}")
    folder = f"{safe_name(scenario_title(scenario))}_run{args.run}_{safe_name(args.controller)}_MPC{mpc}_F{F:g}"
    save = Path(args.save) if args.save else out / "replay" / folder / "dataSim.mat"
    done = replay(config, out, scenario, args.run, (args.controller, mpc, F), save)
    r = done.row
    print(f"{scenario_title(scenario)} run {args.run} {args.controller} MPC{mpc} F = {F:g}: eta {r['eta']!r}, "
          f"Phi {r['phi']!r}, status {r['status']}" + (f" ({r['reason']})" if r["reason"] else ""))
    if done.mat is not None:
        print(f"saved {done.mat}")
    if done.matches is None:
        print("runs.csv has no row of this run")
        return 0
    print("equal to runs.csv bit for bit" if done.matches else "DIFFERS from runs.csv")
    return 0 if done.matches else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _replay(argv[1:]) if argv[:1] == ["replay"] else _study(argv)
    except UsageError as exc:  # StudyFolderError and ClusterConnectError too
        print(f"python -m experiments.montecarlo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("python -m experiments.montecarlo: interrupted; run the same command again to resume",
              file=sys.stderr)
        return 130
