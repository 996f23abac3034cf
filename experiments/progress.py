"""Progress of long work on stderr (tqdm), shown only when it takes more than 2 s: the elapsed
time of a step (:func:`elapsed`, e.g. a controller's build) and the samples of a closed loop
(:func:`samples`)."""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator

from tqdm import tqdm

__all__ = ["elapsed", "samples"]

DELAY = 2.0
"""Seconds before anything is shown: quick steps stay silent."""


@contextlib.contextmanager
def elapsed(label: str, *, enabled: bool = True, interval: float = 1.0) -> Iterator[None]:
    """Show ``label`` and the elapsed time on stderr while the block runs (after :data:`DELAY` s).

    Parameters
    ----------
    label : str
        What is running, e.g. ``"scenario1/D_MPCdiag: building (terminal design)"``.
    enabled : bool
        False: nothing is shown (``--quiet``).
    interval : float
        Refresh period [s] of the elapsed time.
    """
    if not enabled:
        yield
        return
    bar = tqdm(total=None, desc=label, bar_format="{desc}: {elapsed}", delay=DELAY, file=sys.stderr,
               leave=False, dynamic_ncols=True)
    stop, shown = threading.Event(), threading.Event()
    start = time.monotonic()

    def tick() -> None:
        if stop.wait(DELAY):
            return  # done before anything is shown
        shown.set()
        bar.refresh()
        while not stop.wait(interval):
            bar.refresh()

    thread = threading.Thread(target=tick, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        bar.close()
        if shown.is_set():
            print(f"\r{label}: done in {time.monotonic() - start:.1f} s", file=sys.stderr, flush=True)


@contextlib.contextmanager
def samples(label: str, total: int, *, enabled: bool = True) -> Iterator[Callable[[int], None] | None]:
    """A closed loop's progress: yields the ``on_step(k)`` callback of
    :func:`pnsmpc.simulate_closed_loop` (None when not ``enabled``); the bar (samples done,
    rate, ETA) appears on stderr once the loop has run :data:`DELAY` seconds.

    Parameters
    ----------
    label : str
        What runs, e.g. ``"ring200/Dss_admm_MPCzero: simulating"``.
    total : int
        Samples of the run (``Tsim``).
    enabled : bool
        False: nothing is shown (``--quiet``).
    """
    if not enabled:
        yield None
        return
    bar = tqdm(total=total, desc=label, unit="sample", delay=DELAY, file=sys.stderr, leave=False,
               dynamic_ncols=True, mininterval=0.1)
    try:
        yield lambda k: bar.update(k + 1 - bar.n)
    finally:
        bar.close()
