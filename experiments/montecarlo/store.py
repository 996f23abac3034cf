"""The study's folder: ``study.json`` (what defines the numbers) and ``runs.csv`` (one row per run
and controller), appended as results stream in, read back for a resume.

Rows of one chunk of runs are appended by one ``write`` and flushed to disk (``fsync``), so a
study killed at any moment keeps every row written before. On resume, a torn last line, the
rows of runs that lack some controller and the rows of runs that ended in an error (status
``"error"``, e.g. a worker that could not import the user's module) are dropped: those runs
are done again. The table is then rewritten atomically. A resume may ask for more runs than
the study has (``--runs 10`` after 8): the study is extended (the draws of a run depend on
its number only). When the study ends the table is rewritten sorted by scenario, run and
controller, so its order does not depend on the order of completion.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any

from experiments.cli import UsageError
from experiments.montecarlo.task import COLUMNS, StudyConfig
from pnsmpc.io.atomic import write_text_atomic

__all__ = ["StudyFolderError", "append_rows", "check_study", "parse_scenario", "read_rows", "rows_to_csv",
           "sort_rows", "start_table", "variant_of", "write_sorted"]

INT_COLUMNS = ("run", "seed", "steps", "steps_optimal")
STR_COLUMNS = ("controller", "mpc", "status", "reason")
STUDY_FILE, RUNS_FILE = "study.json", "runs.csv"


class StudyFolderError(UsageError, ValueError):
    """The output folder holds another study, or files that cannot be read as one."""


def rows_to_csv(rows: list[dict[str, Any]], header: bool = False) -> str:
    """Rows as CSV text (floats in their shortest exact form, so they read back bit for bit)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    if header:
        writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _parse(record: dict[str, str], path: Path, line: int) -> dict[str, Any]:
    if set(record) != set(COLUMNS) or None in record.values():
        raise StudyFolderError(f"{path}: line {line}: expected the columns {', '.join(COLUMNS)}")
    try:
        row = {k: (int(v) if k in INT_COLUMNS else v if k in STR_COLUMNS else float(v)) for k, v in record.items()
               if k != "scenario"}
    except ValueError as exc:
        raise StudyFolderError(f"{path}: line {line}: {exc}") from exc
    return {"scenario": parse_scenario(record["scenario"]), **row}


def parse_scenario(text: str) -> int | str:
    """A scenario as stored: its number (``"2"`` -> 2) or its name (``"pnp"``)."""
    return int(text) if text.isdigit() else text


def read_rows(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The complete rows of a ``runs.csv`` (a torn last line is left out)."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # killed mid-write: the last line is incomplete
    lines = text.splitlines()
    if not lines or lines[0].split(",") != list(COLUMNS):
        raise StudyFolderError(f"{path}: expected the header {','.join(COLUMNS)}")
    reader = csv.DictReader(io.StringIO(text))
    return [_parse(rec, path, k) for k, rec in enumerate(reader, start=2)]


def check_study(out: Path, config: StudyConfig) -> bool:
    """Whether ``out`` already holds this study (True: resume); refuse another study.

    A study with fewer runs but the same other arguments is this one, to be extended.

    Raises
    ------
    StudyFolderError
        If ``out`` holds a study with other arguments or more runs, or a ``runs.csv``
        without ``study.json``.
    """
    study, runs = out / STUDY_FILE, out / RUNS_FILE
    if not study.exists():
        if runs.exists():
            raise StudyFolderError(f"{runs}: found a table without {STUDY_FILE}; use another --out")
        return False
    try:
        stored = json.loads(study.read_text(encoding="utf-8"))["config"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StudyFolderError(f"{study}: cannot read the stored study arguments ({exc})") from exc
    wanted = config.to_json()
    defaults = StudyConfig(scenarios=(), controllers=()).to_json()  # of keys an older study did not store
    differ = sorted(k for k in set(wanted) | set(stored)
                    if k != "runs" and stored.get(k, defaults.get(k)) != wanted.get(k))
    if differ:
        detail = "; ".join(f"{k}: stored {stored.get(k)!r}, given {wanted.get(k)!r}" for k in differ)
        raise StudyFolderError(f"{out}: holds a study with other arguments ({detail}); use another --out")
    if not isinstance(stored.get("runs"), int) or stored["runs"] > config.runs:
        raise StudyFolderError(f"--runs: expected at least the {stored.get('runs')} runs of the study in {out} "
                               f"(more extend it), found {config.runs}")
    return True


def start_table(out: Path, config: StudyConfig, resume: bool) -> set[tuple[int, int]]:
    """Create (or clean up, on resume) the folder's files; return the (scenario, run) already done."""
    runs = out / RUNS_FILE
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / STUDY_FILE, json.dumps({"config": config.to_json()}, indent=2) + "\n")  # --runs may grow
    if not resume or not runs.exists():
        write_text_atomic(runs, rows_to_csv([], header=True))
        return set()
    rows = read_rows(runs)
    variants = set(config.variants)
    seen: dict[tuple[int | str, int], set[tuple[str, str, float]]] = {}
    failed = set()
    for row in rows:
        seen.setdefault((row["scenario"], row["run"]), set()).add(variant_of(row))
        if row["status"] == "error":
            failed.add((row["scenario"], row["run"]))
    done = {key for key, got in seen.items() if got == variants and key not in failed}
    kept = [row for row in rows if (row["scenario"], row["run"]) in done]
    write_text_atomic(runs, rows_to_csv(kept, header=True))
    return done


def append_rows(out: Path, rows: list[dict[str, Any]]) -> None:
    """Append rows to ``runs.csv`` in one write, flushed to disk."""
    with open(out / RUNS_FILE, "a", encoding="utf-8") as f:
        f.write(rows_to_csv(rows))
        f.flush()
        os.fsync(f.fileno())


def variant_of(row: dict[str, Any]) -> tuple[str, str, float]:
    """(controller, mpc, F) of a row."""
    return row["controller"], row["mpc"], row["F"]


def sort_rows(rows: list[dict[str, Any]], config: StudyConfig) -> list[dict[str, Any]]:
    """Rows by the study's order of scenarios, run and the study's order of (F, controller, mpc)."""
    order = {v: k for k, v in enumerate(config.variants)}
    scenario = {s: k for k, s in enumerate(config.scenarios)}
    return sorted(rows, key=lambda r: (scenario.get(r["scenario"], math.inf), r["run"],
                                       order.get(variant_of(r), math.inf)))


def write_sorted(out: Path, config: StudyConfig) -> list[dict[str, Any]]:
    """Rewrite ``runs.csv`` sorted (atomically) and return its rows."""
    rows = sort_rows(read_rows(out / RUNS_FILE), config)
    write_text_atomic(out / RUNS_FILE, rows_to_csv(rows, header=True))
    return rows
