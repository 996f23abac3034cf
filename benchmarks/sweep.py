"""The default sweep in a subprocess: wall time, exit code and peak resident memory."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import ROOT

__all__ = ["SWEEP_TIMEOUT", "run_sweep"]

#: the sweep is recorded as skipped after this many seconds
SWEEP_TIMEOUT = 3600.0

_SWEEP_WRAPPER = """
import runpy, sys
from benchmarks.measure import peak_rss_mb
sys.argv = ["experiments.sweep"] + sys.argv[1:]
code = 0
try:
    runpy.run_module("experiments.sweep", run_name="__main__", alter_sys=True)
except SystemExit as exc:
    code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
finally:
    sys.stderr.write(f"PNSMPC_PEAK_RSS_MB {peak_rss_mb()}\\n")
sys.exit(code)
"""


def _count_ok(results: Path) -> tuple[int | None, int | None]:
    try:
        recs = json.loads(results.read_text())
    except (OSError, ValueError):
        return None, None
    recs = recs if isinstance(recs, list) else recs.get("records", recs.get("experiments", []))
    return sum(1 for r in recs if str(r.get("status", "")).startswith("ok")), len(recs)


def run_sweep(timeout: float = SWEEP_TIMEOUT) -> dict:
    """``python -m experiments.sweep --no-plots --quiet`` in a subprocess, timed.

    Peak RSS is the sweep process's ``VmHWM`` (Linux; read at its exit by a small
    ``runpy`` wrapper): ``getrusage(RUSAGE_CHILDREN)`` would report at least this
    process's own size, which a child inherits across exec. With ``--jobs 1`` (the
    default) the sweep is that one process.
    """
    command = "python -m experiments.sweep --no-plots --quiet --out TMP"
    with tempfile.TemporaryDirectory(prefix="pnsmpc_sweep_") as tmp:
        cmd = [sys.executable, "-c", _SWEEP_WRAPPER, "--no-plots", "--quiet", "--out", tmp]
        t = time.perf_counter()
        try:
            proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"command": command, "skipped": f"skipped: too slow (>{timeout:g} s)"}
        wall = time.perf_counter() - t
        n_ok, n_all = _count_ok(Path(tmp) / "results.json")
    peak = [ln.split()[1] for ln in proc.stderr.splitlines() if ln.startswith("PNSMPC_PEAK_RSS_MB")]
    out = {"command": command, "wall_time_s": wall, "exit_code": proc.returncode, "experiments": n_all,
           "experiments_ok": n_ok, "peak_rss_mb": float(peak[-1]) if peak else None,
           "peak_rss_note": "VmHWM of the sweep process (jobs=1)"}
    if proc.returncode not in (0, 1):
        out["stderr_tail"] = proc.stderr.strip().splitlines()[-3:]
    return out
