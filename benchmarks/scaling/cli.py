"""``python -m benchmarks.scaling``: the scaling study alone (see :mod:`benchmarks.scaling`)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from benchmarks.scaling.report import markdown_scaling, plot_scaling, progress_line
from benchmarks.scaling.study import (
    DEFAULT_BUDGET,
    DEFAULT_CASES,
    DEFAULT_SIZES,
    DEFAULT_TOPOLOGIES,
    SCALING_TSIM,
    check_settings,
    run_scaling,
)
from pnsmpc.io.atomic import write_text_atomic

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.scaling",
                                 description="Scaling study on synthetic networks (one child process per case).",
                                 epilog="exit codes: 0 done; 2 bad usage (one line on stderr, nothing written)")
    ap.add_argument("--sizes", type=int, nargs="+", action="extend", default=None)
    ap.add_argument("--topologies", nargs="+", action="extend", default=None, choices=DEFAULT_TOPOLOGIES)
    ap.add_argument("--schemes", nargs="+", action="extend", default=None, choices=("D", "Dss"))
    ap.add_argument("--cases", nargs="+", action="extend", default=None)
    ap.add_argument("--budget", type=float, default=DEFAULT_BUDGET, help="seconds per case (child killed after)")
    ap.add_argument("--Tsim", type=int, default=SCALING_TSIM)
    ap.add_argument("--out", type=Path, default=Path("results/bench"))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.child:
        from benchmarks.scaling.child import child_main

        return child_main(args.child)
    sizes, cases = args.sizes or list(DEFAULT_SIZES), args.cases or list(DEFAULT_CASES)
    topologies = args.topologies or list(DEFAULT_TOPOLOGIES)
    message = check_settings(sizes, cases, args.budget)
    if message:
        ap.error(message)
    from pnsmpc import PnsmpcError
    from pnsmpc.network.synthetic import synthetic_network

    try:  # the children build these networks: refuse bad settings here, in one line
        for topology in topologies:
            synthetic_network(min(sizes), topology, Tsim=args.Tsim)
    except PnsmpcError as exc:
        ap.error(str(exc))
    args.out.mkdir(parents=True, exist_ok=True)
    study = run_scaling(sizes, topologies, args.schemes or ["Dss"], cases, args.budget, args.Tsim,
                        progress=lambda r: print(progress_line(r), flush=True))
    write_text_atomic(args.out / "scaling.json", json.dumps(study, indent=1))
    plot_scaling(study, args.out / "scaling.png")
    print(markdown_scaling(study))
    return 0
