"""``python -m experiments.andes``: reduce an ANDES case, measure its fidelity, time the ANDES plant.

Commands::

    python -m experiments.andes reduce CASE [--addfile DYR] --out NET.toml
    python -m experiments.andes fidelity CASE [--addfile DYR] [--area A] [--step PU] [--tf S] [--dt S] [--h S]
    python -m experiments.andes speed CASE [--addfile DYR] [--Ts S] [--samples N] [--h S]

CASE is a case file or the name of a case bundled with ANDES (``kundur/kundur_full.xlsx``).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from experiments.sweep import OneLineErrorParser
from pnsmpc.errors import PnsmpcError

__all__ = ["build_parser", "main"]

PROG = "python -m experiments.andes"
EPILOG = "exit codes: 0 done; 2 bad usage or input, refused (one line on stderr, nothing written)"


class UsageError(Exception):
    """Bad command-line input: reported as one line on stderr, exit code 2."""


def build_parser() -> OneLineErrorParser:
    """The argument parser of ``python -m experiments.andes``."""
    p = OneLineErrorParser(prog=PROG, description=__doc__.split("\n\n")[0], epilog=EPILOG)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineErrorParser)
    reduce_ = sub.add_parser("reduce", help="write the reduced benchmark network (TOML)", epilog=EPILOG)
    fidelity = sub.add_parser("fidelity", help="reduced model against ANDES after a load step", epilog=EPILOG)
    speed = sub.add_parser("speed", help="samples per second of the ANDES plant", epilog=EPILOG)
    for cmd in (reduce_, fidelity, speed):
        cmd.add_argument("case", metavar="CASE", help="case file or bundled case name (andes.get_case)")
        cmd.add_argument("--addfile", metavar="DYR", help="dynamic data of a PSS/E .raw case")
    reduce_.add_argument("--out", required=True, type=Path, metavar="NET.toml", help="network file to write")
    reduce_.add_argument("--Ts", type=float, default=1.0, help="sampling time of the network [s] (default 1)")
    fidelity.add_argument("--area", type=int, metavar="A", help="area whose load steps (default: each in turn)")
    fidelity.add_argument("--step", type=float, metavar="PU",
                          help="load step [p.u., system base] (default: 1%% of the area's load)")
    fidelity.add_argument("--tf", type=float, default=30.0, metavar="S", help="length [s] (default 30)")
    fidelity.add_argument("--dt", type=float, default=0.125, metavar="S", help="sample spacing [s] (default 0.125)")
    speed.add_argument("--Ts", type=float, default=1.0, help="sample time [s] (default 1)")
    speed.add_argument("--samples", type=int, default=30, metavar="N", help="samples timed (default 30)")
    for cmd in (fidelity, speed):
        cmd.add_argument("--h", type=float, metavar="S", help="ANDES's fixed integration step [s] (default 1/32)")
    return p


def _check_out(path: Path) -> None:
    """Refuse an ``--out`` that cannot be written, before any work."""
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UsageError(f"--out {path}: expected a file to write, found a directory")
    if not parent.is_dir():
        raise UsageError(f"--out {path}: expected an existing folder {parent}, found none")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise UsageError(f"--out {path}: expected a writable file, found no permission")


def _step(args, keyword: str) -> dict:
    """``{keyword: --h}`` when ``--h`` is given (else the plant's default step applies)."""
    return {} if args.h is None else {keyword: args.h}


def _reduce(args) -> int:
    from experiments.andes.reduce import reduce_case
    from pnsmpc.network.netfile import write_network

    _check_out(args.out)
    red = reduce_case(args.case, args.addfile, Ts=args.Ts)
    write_network(red.network, args.out)
    print(f"{red.case}: {red.network.n_areas} areas, {len(red.network.ties)} ties, system base {red.base_mva:g} MVA, "
          f"f_n {red.frequency:g} Hz; dropped coupling share {red.dropped_coupling_share:.4f}")
    for area, members in zip(red.network.areas, red.areas):
        print(f"  area {area.id}: {len(members.machines)} machines, {len(members.governors)} governors, "
              f"{len(members.loads)} loads ({members.load:.4g} p.u.); H {area.H:.4g} s, R {area.R:.4g}, "
              f"D {area.D:.4g}, Tg {area.Tg:.3g} s, Tt {area.Tt:.3g} s (fit residual "
              f"{members.cascade.residual:.3f}), u_max {area.u_max:.4g}, theta_max {area.theta_max:.4g} s")
    for tie in red.network.ties:
        print(f"  tie {tie.between[0]}-{tie.between[1]}: P {tie.P:.6g} p.u./(p.u. s)")
    print(f"wrote {args.out}")
    return 0


def _check_multiple(value: float, name: str, unit: float, unit_name: str) -> None:
    n = value / unit if unit > 0 else 0.0
    if n < 1 or abs(n - round(n)) > 1e-9:
        raise UsageError(f"{name} {value:g}: expected a positive multiple of {unit_name} {unit:g}")


def _fidelity(args) -> int:
    from experiments.andes.fidelity import fidelity
    from experiments.andes.plant import DEFAULT_STEP
    from experiments.andes.reduce import reduce_case

    _check_multiple(args.tf, "--tf", args.dt, "--dt")
    _check_multiple(args.dt, "--dt", DEFAULT_STEP if args.h is None else args.h, "the ANDES step --h")
    if args.step is not None and not math.isfinite(args.step):
        raise UsageError(f"--step {args.step}: expected a finite load step [p.u.]")
    red = reduce_case(args.case, args.addfile)
    if args.area is not None and args.area not in red.network.area_ids:
        raise UsageError(f"--area {args.area}: expected one of {list(red.network.area_ids)}")
    areas = red.network.area_ids if args.area is None else (args.area,)
    print(f"{red.case}: frequency deviation, reduced model against ANDES (COI), u = 0, {args.tf:g} s every "
          f"{args.dt:g} s; fidelity_rms = RMS error / peak deviation")
    for area in areas:
        result = fidelity(red, area, args.step, tf=args.tf, dt=args.dt, **_step(args, "plant_step"))
        per_area = ", ".join(f"area {a} {r:.4f} (peak {p:.4g} Hz)" for a, r, p in
                             zip(red.network.area_ids, result.rms, np.max(np.abs(result.andes), axis=0)))
        print(f"  step {result.step:.4g} p.u. in area {area}: {per_area}; worst {result.worst:.4f}; "
              f"system centre of inertia {result.system_rms:.4f}")
    return 0


def _speed(args) -> int:
    from experiments.andes.fidelity import load_step
    from experiments.andes.plant import DEFAULT_STEP, AndesPlant
    from experiments.andes.reduce import reduce_case

    if args.samples < 1:
        raise UsageError(f"--samples {args.samples}: expected an integer >= 1")
    _check_multiple(args.Ts, "--Ts", DEFAULT_STEP if args.h is None else args.h, "the ANDES step --h")
    red = reduce_case(args.case, args.addfile, Ts=args.Ts)
    start = time.perf_counter()
    plant = AndesPlant(red, Ts=args.Ts, tf_max=args.samples * args.Ts, **_step(args, "step"))
    built = time.perf_counter() - start
    M = red.network.n_areas
    load = np.zeros(M)
    load[0] = load_step(red, red.network.area_ids[0])
    start = time.perf_counter()
    for _ in range(args.samples):
        plant.measure()
        plant.advance(np.zeros(M), load)
    elapsed = time.perf_counter() - start
    print(f"{red.case}: Ts {args.Ts:g} s, step {plant.step:g} s, {args.samples} samples in {elapsed:.3f} s: "
          f"{args.samples / elapsed:.2f} samples/s ({args.samples * args.Ts / elapsed:.1f} x real time); "
          f"plant built in {built:.3f} s")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        from experiments.andes.errors import AndesMissingError
        try:
            import experiments.andes.case  # noqa: F401 (imports ANDES)
        except ModuleNotFoundError as exc:
            if exc.name != "andes":
                raise
            raise AndesMissingError() from exc
        return {"reduce": _reduce, "fidelity": _fidelity, "speed": _speed}[args.command](args)
    except (UsageError, PnsmpcError) as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return 2
