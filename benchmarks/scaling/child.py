"""One scaling case in a fresh interpreter, with an address-space cap and a time budget.

The parent runs ``python -m benchmarks.scaling --child SPEC`` and reads the lines
``PNSMPC_RESULT {json}`` the child writes to stderr (partial figures while it runs, the
final record last); the child's fd 1 goes to /dev/null (solver banners).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time

from benchmarks import ROOT
from pnsmpc.io.native import native_stdout_silenced

__all__ = ["CHILD_MEMORY_BYTES", "RESULT_PREFIX", "child_main", "run_in_child"]

#: Address-space cap of a scaling child: a block LMI at 50 areas asked for more than 20 GB
#: of this 24 GB machine; beyond the cap the child fails (recorded) instead of the machine.
CHILD_MEMORY_BYTES = 12 * 2**30
RESULT_PREFIX = "PNSMPC_RESULT "


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_MEMORY_BYTES, CHILD_MEMORY_BYTES))


def _results(text: str | bytes | None) -> list[dict]:
    text = text.decode(errors="replace") if isinstance(text, bytes) else (text or "")
    return [json.loads(ln[len(RESULT_PREFIX):]) for ln in text.splitlines() if ln.startswith(RESULT_PREFIX)]


def run_in_child(spec: dict, timeout: float) -> dict:
    """Run :func:`benchmarks.scaling.cases.run_case` in a fresh interpreter; kill it after ``timeout`` s."""
    cmd = [sys.executable, "-m", "benchmarks.scaling", "--child", json.dumps(spec)]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    t = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT,
                              preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired as exc:
        wall = time.perf_counter() - t
        partial = _results(exc.stderr)
        if partial:  # the child reported figures before it was killed
            res = partial[-1]
            res["killed"] = f"killed at the case budget ({timeout:g} s); figures up to then"
            res["note"] = f"{res.get('steps', '?')} of {res.get('Tsim', '?')} steps before the {timeout:g} s budget"
            res["child_wall_time"] = wall
            return res
        return {"skipped": f"skipped: too slow (>{timeout:g} s)", "wall_time": wall}
    wall = time.perf_counter() - t
    final = _results(proc.stderr)
    if proc.returncode != 0 or not final or final[-1].get("partial"):
        tail = [ln for ln in (proc.stderr or "").strip().splitlines() if not ln.startswith(RESULT_PREFIX)][-3:]
        return {"error": f"exit {proc.returncode}: " + " | ".join(tail)[:500], "wall_time": wall}
    res = final[-1]
    res["child_wall_time"] = wall
    return res


def child_main(spec_json: str) -> int:
    """The child's side: run the case with fd 1 silenced, report on stderr."""
    from benchmarks.scaling.cases import run_case

    def emit(res: dict) -> None:
        sys.stderr.write(RESULT_PREFIX + json.dumps(res) + "\n")
        sys.stderr.flush()

    with native_stdout_silenced():
        emit(run_case(json.loads(spec_json), emit))
    return 0
