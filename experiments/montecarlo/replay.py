"""Re-running one run of a study alone, and saving the worst run of each controller.

A run is re-drawn from ``(seed, scenario, run)`` and the study's stored arguments, so the
replay is the same closed loop as in the table; :func:`replay` says whether its eta and
Phi equal the table's row bit for bit.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.montecarlo.store import RUNS_FILE, STUDY_FILE, StudyFolderError, read_rows, variant_of
from experiments.montecarlo.summary import worst_path, worst_runs
from experiments.montecarlo.task import StudyConfig, run_controller
from pnsmpc import save_mat

__all__ = ["Replay", "load_config", "replay", "save_worst"]


@dataclass
class Replay:
    """One replayed run: the fresh row, the table's row (None if absent), and the file saved."""

    row: dict[str, Any]
    table_row: dict[str, Any] | None
    mat: Path | None

    @property
    def matches(self) -> bool | None:
        """Whether eta, Phi and status equal the table's (None when the table has no such row)."""
        if self.table_row is None:
            return None
        same = all(_same(self.row[k], self.table_row[k]) for k in ("eta", "phi"))
        return same and self.row["status"] == self.table_row["status"]


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def load_config(out: Path) -> StudyConfig:
    """The study's arguments stored in ``out/study.json``.

    Raises
    ------
    StudyFolderError
        If the file is missing or is not a study's.
    """
    path = out / STUDY_FILE
    try:
        return StudyConfig.from_json(json.loads(path.read_text(encoding="utf-8"))["config"])
    except FileNotFoundError as exc:
        raise StudyFolderError(f"{path}: not found (is --out the folder of a study?)") from exc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StudyFolderError(f"{path}: cannot read the study's arguments ({exc})") from exc


def replay(config: StudyConfig, out: Path, scenario: int | str, run: int, variant: tuple[str, str, float],
           save: Path | None) -> Replay:
    """Run ``variant = (controller, mpc, F)`` on run ``run`` of ``scenario`` again; save it to ``save``."""
    row, result = run_controller(config, scenario, run, *variant)
    table = out / RUNS_FILE
    found = None
    if table.exists():
        found = next((r for r in read_rows(table) if (r["scenario"], r["run"]) == (scenario, run)
                      and variant_of(r) == variant), None)
    if save is not None and result is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        save_mat(result, save)
    return Replay(row=row, table_row=found, mat=save if result is not None else None)


def save_worst(config: StudyConfig, rows: list[dict[str, Any]], out: Path) -> list[Replay]:
    """Re-run the worst run of every (scenario, controller, mpc, F) and save it as ``dataSim.mat``."""
    done = []
    for w in worst_runs(rows):
        path = worst_path(out, w)
        row, result = run_controller(config, w["scenario"], w["run"], *variant_of(w))
        if result is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            save_mat(result, path)
        done.append(Replay(row=row, table_row=w, mat=path if result is not None else None))
    return done
