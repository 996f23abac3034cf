"""What every benchmark measures with: per-step statistics and peak resident memory."""

from __future__ import annotations

import resource
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["getrusage_peak_mb", "peak_rss_mb", "step_stats", "step_stats_us"]


def step_stats(times: Sequence[float]) -> dict:
    """Count, median, p95 and max of per-step times, in seconds (None when empty)."""
    t = np.asarray(times, dtype=float)
    if t.size == 0:
        return {"n": 0, "median": None, "p95": None, "max": None}
    return {"n": int(t.size), "median": float(np.median(t)), "p95": float(np.percentile(t, 95)),
            "max": float(t.max())}


def step_stats_us(times: Sequence[float]) -> dict:
    """:func:`step_stats` in microseconds: ``median_us``, ``p95_us``, ``max_us``."""
    s = step_stats(times)
    return {f"{key}_us": 1e6 * s[key] for key in ("median", "p95", "max")}


def getrusage_peak_mb() -> float:
    """``getrusage`` high-water mark of this process in MB (kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def peak_rss_mb() -> float:
    """Peak resident set size of this process in MB.

    Linux ``VmHWM`` of ``/proc/self/status`` when available: ``getrusage`` keeps, across
    ``exec``, the high-water mark of the process that forked us (a child of a 200 MB
    parent reports >= 200 MB), so it overstates small children; elsewhere ``getrusage``.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return getrusage_peak_mb()
