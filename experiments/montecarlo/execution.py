"""Running a study: serially in this process, on an embedded Dask ``LocalCluster``, or on an
existing Dask cluster; rows stream into ``runs.csv`` as chunks complete.

* ``workers=0``: in this process, chunk after chunk (no Dask; the reference for tests).
* ``workers=N`` (default 2): an embedded ``distributed.LocalCluster`` of N worker
  processes with one thread each, started and closed here.
* ``scheduler="tcp://host:8786"`` or a scheduler file (``dask scheduler
  --scheduler-file FILE``): an existing cluster, e.g. ``dask worker`` processes or one from
  ``dask-jobqueue`` (``SLURMCluster(...).scheduler_address``). Its workers must import the
  same ``pnsmpc`` and ``experiments`` (same checkout or installed version).

Chunks of runs are submitted with ``Client.submit(..., retries=)`` (by default about 8 chunks
per worker, at most :data:`MAX_AUTO_CHUNK` runs each: a task costs about 20 ms of CPU on top of
its runs, see docs/performance.md; results never depend on the chunking); a chunk whose worker
dies is run again elsewhere (Dask reschedules the tasks of a lost worker, and ``retries``
re-runs a task that raised). Nothing is written by workers: the client appends a chunk's
rows when its future completes (``as_completed``), so a dead worker or a killed study
loses no row already written, and a restarted study skips the runs in the table.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.cli import UsageError
from experiments.montecarlo.store import append_rows, check_study, start_table, write_sorted
from experiments.montecarlo.task import StudyConfig, run_chunk

__all__ = ["QUIET_CLUSTER", "ClusterConnectError", "StudyOutcome", "auto_chunk", "chunks", "dask_client",
           "probe_scheduler", "run_study"]

SCHEME_PREFIXES = ("tcp://", "tls://", "ws://", "wss://", "inproc://", "ucx://")
CONNECT_TIMEOUT = "20s"
PROBE_TIMEOUT = 3.0
"""Seconds to open a TCP connection to the scheduler before anything runs (an unreachable
address is refused then, not after Dask's own retries for :data:`CONNECT_TIMEOUT`)."""
MAX_AUTO_CHUNK = 100
CHUNKS_PER_WORKER = 8
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""Dask settings of the embedded cluster: no statistical profiler, slower event-loop and
memory monitors. An idle 1-worker LocalCluster then uses about 11 CPU-ms per second instead
of 51 (measured on this machine, see docs/performance.md). For an external cluster, set the
same on its processes, e.g. ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``."""


class ClusterConnectError(UsageError, ConnectionError):
    """The Dask scheduler given could not be reached (before anything was written)."""


@dataclass
class StudyOutcome:
    """What :func:`run_study` did.

    Attributes
    ----------
    rows : list of dict
        The whole table (sorted), this session's runs and the ones resumed.
    runs_total, runs_skipped, runs_done : int
        Runs of the study; already in the table when it started; done now.
    compute_time : float
        Wall time from the first submission to the last row written [s].
    startup_time : float
        Wall time to start (or connect to) the cluster [s].
    """

    rows: list[dict[str, Any]]
    runs_total: int
    runs_skipped: int
    runs_done: int
    compute_time: float
    startup_time: float


def auto_chunk(runs: int, workers: int) -> int:
    """Runs per task when none is given: about :data:`CHUNKS_PER_WORKER` tasks per worker, 1 to
    :data:`MAX_AUTO_CHUNK` runs each (fewer, larger tasks cost less; more keep all workers busy
    to the end and the progress and resume finer)."""
    return max(1, min(MAX_AUTO_CHUNK, runs // (CHUNKS_PER_WORKER * max(workers, 1))))


def chunks(config: StudyConfig, done: set[tuple[int, int]], size: int) -> list[tuple[int, tuple[int, ...]]]:
    """The runs still to do, as ``(scenario, runs)`` chunks of at most ``size`` runs."""
    out = []
    for s in config.scenarios:
        todo = [r for r in range(config.runs) if (s, r) not in done]
        out.extend((s, tuple(todo[k:k + size])) for k in range(0, len(todo), size))
    return out


def _address(scheduler: str) -> str:
    """The address of ``scheduler``: itself, or the ``address`` of a scheduler file."""
    if scheduler.startswith(SCHEME_PREFIXES):
        return scheduler
    try:
        address = json.loads(Path(scheduler).read_text(encoding="utf-8"))["address"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ClusterConnectError(f"--scheduler {scheduler}: expected a Dask scheduler file with an address "
                                  f"({type(exc).__name__}: {exc})") from exc
    if not isinstance(address, str) or not address.startswith(SCHEME_PREFIXES):
        raise ClusterConnectError(f"--scheduler {scheduler}: expected an address like tcp://host:8786 in the "
                                  f"file, found {address!r}")
    return address


def probe_scheduler(scheduler: str, timeout: float = PROBE_TIMEOUT) -> None:
    """Refuse, within ``timeout`` seconds, a scheduler whose TCP address cannot be reached.

    Raises
    ------
    ClusterConnectError
        If a ``tcp://`` (or ``tls://``) address, given or read from the scheduler file, does not
        accept a connection (other schemes are left to Dask).
    """
    address = _address(scheduler)
    if not address.startswith(("tcp://", "tls://")):
        return
    host, _, port = address.split("://", 1)[1].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except (OSError, ValueError) as exc:
        raise ClusterConnectError(f"--scheduler {scheduler}: cannot connect to {address} "
                                  f"({type(exc).__name__}: {exc})") from exc


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None) -> Iterator[Any]:
    """A ``distributed.Client``: of an embedded LocalCluster, or connected to ``scheduler``.

    Parameters
    ----------
    workers : int
        Worker processes of the embedded cluster (ignored with ``scheduler``).
    scheduler : str or None
        ``"tcp://host:port"`` (any Dask address) or the path of a scheduler file.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is None:
        with dask.config.set(QUIET_CLUSTER), LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            yield client
        return
    address = {"address": scheduler} if scheduler.startswith(SCHEME_PREFIXES) else {"scheduler_file": scheduler}
    try:
        client = Client(**address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterConnectError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: {exc})") from exc
    with client:
        yield client


def _progress(total: int, initial: int, quiet: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", file=sys.stderr, disable=quiet,
                desc="Monte Carlo", dynamic_ncols=True)


def run_study(config: StudyConfig, out: str | Path, *, workers: int = 2, scheduler: str | None = None,
              chunk: int | None = None, retries: int = 2, quiet: bool = False) -> StudyOutcome:
    """Run (or resume) a study into the folder ``out``.

    Parameters
    ----------
    config : StudyConfig
    out : path
        Folder of ``study.json`` and ``runs.csv``; a folder holding the same study is
        resumed, one holding another study is refused.
    workers : int
        0: in this process; N: an embedded LocalCluster of N processes.
    scheduler : str, optional
        Address or scheduler file of an existing Dask cluster.
    chunk : int, optional
        Runs per task (default: :func:`auto_chunk` of the runs to do and the workers).
    retries : int
        Dask ``retries`` of each task.
    quiet : bool
        No progress bar.

    Returns
    -------
    StudyOutcome

    Raises
    ------
    StudyFolderError
        If ``out`` holds another study.
    ClusterConnectError
        If ``scheduler`` cannot be reached (nothing is written then).
    """
    out = Path(out)
    resume = check_study(out, config)
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        client = None if workers == 0 and scheduler is None else stack.enter_context(dask_client(workers, scheduler))
        startup = time.perf_counter() - start
        done = start_table(out, config, resume)
        total = config.runs * len(config.scenarios)
        if chunk is None:
            chunk = auto_chunk(total - len(done), 1 if client is None else max(1, len(client.nthreads())))
        todo = chunks(config, done, chunk)
        bar = stack.enter_context(_progress(total, len(done), quiet))
        start = time.perf_counter()
        if client is None:
            for s, runs in todo:
                append_rows(out, run_chunk(config, s, runs))
                bar.update(len(runs))
        else:
            _run_on_dask(client, config, todo, out, retries, bar)
        compute = time.perf_counter() - start
    rows = write_sorted(out, config)
    return StudyOutcome(rows=rows, runs_total=total, runs_skipped=len(done), runs_done=total - len(done),
                        compute_time=compute, startup_time=startup)


def _run_on_dask(client: Any, config: StudyConfig, todo: list[tuple[int, tuple[int, ...]]], out: Path,
                 retries: int, bar: Any) -> None:
    from distributed import as_completed

    futures = [client.submit(run_chunk, config, s, runs, retries=retries, pure=False) for s, runs in todo]
    sizes = {f.key: len(runs) for f, (_, runs) in zip(futures, todo)}
    try:
        for future, rows in as_completed(futures, with_results=True):
            append_rows(out, rows)
            bar.update(sizes[future.key])
    finally:
        client.cancel(futures)
