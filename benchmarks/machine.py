"""The machine a benchmark ran on (recorded with every figure)."""

from __future__ import annotations

import importlib
import os
import platform
import subprocess
from pathlib import Path

import numpy as np

from benchmarks import ROOT

__all__ = ["machine_info"]



def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _version(module: str) -> str | None:
    try:
        return str(importlib.import_module(module).__version__)
    except (ImportError, AttributeError):
        return None


def machine_info() -> dict:
    """CPU, core count, platform, versions of the numerical stack, load average, git commit
(``git_dirty``: the work tree had uncommitted changes to tracked files)."""
    info = {"platform": platform.platform(), "cpu_model": _cpu_model(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "loadavg_start": list(os.getloadavg())}
    for module in ("casadi", "numpy", "scipy", "cvxpy", "clarabel", "qdldl"):
        info[module] = _version(module)
    info["numpy"] = np.__version__
    try:
        info["git_commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                            text=True, timeout=10).stdout.strip() or None
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True, timeout=10)
        info["git_dirty"] = bool(status.stdout.strip()) if status.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        info["git_commit"] = info["git_dirty"] = None
    return info
