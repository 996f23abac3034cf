"""``python -m benchmarks``: the command line of the harness (see :mod:`benchmarks`)."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from benchmarks import ROOT, scaling

DOCS_FOLDER = ROOT / "docs" / "performance"
"""Where ``--docs`` writes the generated page and its figures by default."""

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m benchmarks",
                                 description="Benchmark harness: speed figures and the scaling study in one run.",
                                 epilog="exit codes: 0 done; 2 bad usage (one line on stderr, nothing written)")
    ap.add_argument("--quick", action="store_true", help="small fast run to check the harness")
    ap.add_argument("--out", type=Path, default=Path("results/bench"))
    ap.add_argument("--scenarios", nargs="+", action="extend", default=None)
    ap.add_argument("--sizes", type=int, nargs="+", action="extend", default=None)
    ap.add_argument("--topologies", nargs="+", action="extend", default=None, choices=scaling.DEFAULT_TOPOLOGIES)
    ap.add_argument("--cases", nargs="+", action="extend", default=None)
    ap.add_argument("--budget", type=float, default=scaling.DEFAULT_BUDGET,
                    help="seconds per scaling case (the case is killed and recorded as skipped after)")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--docs", nargs="?", type=Path, const=DOCS_FOLDER, default=None, metavar="DIR",
                    help="also write the tables and figures as the documentation's generated page "
                         "(DIR/harness.md, stamped with the command, commit, date and machine; "
                         f"default DIR: {DOCS_FOLDER.relative_to(ROOT)} of this checkout)")
    return ap


def _scenarios(ap: argparse.ArgumentParser, names: Sequence[str]) -> tuple[str, ...]:
    from pnsmpc import SCENARIO_NAMES

    scen = tuple(f"scenario{s}" if str(s).isdigit() else str(s) for s in names)
    for name in scen:
        if name not in SCENARIO_NAMES:
            ap.error(f"--scenarios: unknown scenario {name!r}: expected one of {', '.join(SCENARIO_NAMES)} or 1 2 3")
    return scen


def main(argv: Sequence[str] | None = None) -> int:
    from benchmarks.report import markdown
    from benchmarks.run import run_bench

    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    scen = _scenarios(ap, args.scenarios or ["1", "2", "3"])
    sizes = args.sizes or list(scaling.DEFAULT_SIZES)
    cases = args.cases or list(scaling.DEFAULT_CASES)
    message = scaling.check_settings(sizes, cases, args.budget)
    if message:
        ap.error(message)
    report = run_bench(args.out, quick=args.quick, scenarios=scen, sizes=sizes,
                       topologies=args.topologies or list(scaling.DEFAULT_TOPOLOGIES), cases=cases,
                       budget=args.budget, sweep=not args.no_sweep, with_scaling=not args.no_scaling,
                       log=lambda s: print(s, flush=True), command=shlex.join(["python", "-m", "benchmarks", *argv]))
    print()
    print(markdown(report))
    print(f"\nwrote {args.out}/bench.json, bench.md, mpc_times.png" + (", scaling.png" if report["scaling"] else ""))
    if args.docs is not None:
        from benchmarks.report import write_docs

        written = write_docs(report, args.out, args.docs, report["command"])
        print(f"wrote {', '.join(str(p) for p in written)}")
    return 0
