"""A study's summary: statistics per scenario and controller, paired differences, worst runs.

For each scenario, mismatch level F and controller (kind and terminal design): the number of runs
and of runs that ended in an error (status ``"error"``: no closed loop, or one the harness
stopped), then over the other runs the mean, median, 95th percentile and worst (largest) of
eta and Phi, the share with any non-optimal step and the share with a constraint violation on
the plant (``max_constraint_violation > VIOLATION_TOL``), and the paired differences
``eta - eta_centralized`` (same scenario, run, F and terminal design) with the same four
statistics. A group whose every run is an error has no statistics ("-"). Written as
``summary.json`` and ``summary.md``.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from experiments.montecarlo.task import StudyConfig
from pnsmpc.io.atomic import write_text_atomic
from pnsmpc.settings import CONSTRAINT_VIOLATION_TOL

__all__ = ["VIOLATION_TOL", "group_stats", "replay_command", "scenario_title", "summarize", "worst_runs",
           "write_summary"]

VIOLATION_TOL = CONSTRAINT_VIOLATION_TOL
"""A plant state beyond its bound by more than this counts as a constraint violation."""

REFERENCE = "centralized"


def _stats(values: list[float]) -> dict[str, float | None]:
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "median": None, "p95": None, "worst": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "worst": float(v.max())}


def _groups(rows: list[dict[str, Any]]) -> dict[tuple[int, str, str, float], list[dict[str, Any]]]:
    out: dict[tuple[int, str, str, float], list[dict[str, Any]]] = {}
    for row in rows:
        out.setdefault((row["scenario"], row["controller"], row["mpc"], row["F"]), []).append(row)
    return out


def _paired(group: list[dict[str, Any]], ref: list[dict[str, Any]] | None, key: str) -> dict[str, Any] | None:
    if ref is None:
        return None
    base = {r["run"]: r[key] for r in ref}
    diffs = [r[key] - base[r["run"]] for r in group if r["run"] in base]
    return dict(_stats(diffs), pairs=sum(math.isfinite(d) for d in diffs))


def group_stats(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Statistics per (scenario, controller, mpc, F), in row order (see the module docstring)."""
    groups = _groups(rows)
    out = []
    for (s, kind, mpc, F), group in groups.items():
        ref = groups.get((s, REFERENCE, mpc, F)) if kind != REFERENCE else None
        ran = [r for r in group if r["status"] != "error"]

        def share(test) -> float | None:
            return sum(map(test, ran)) / len(ran) if ran else None

        out.append({
            "scenario": s, "F": F, "controller": kind, "mpc": mpc, "runs": len(group),
            "errors": len(group) - len(ran),
            "eta": _stats([r["eta"] for r in ran]), "phi": _stats([r["phi"] for r in ran]),
            "share_non_optimal": share(lambda r: r["status"] != "optimal"),
            "share_violation": share(lambda r: r["max_constraint_violation"] > VIOLATION_TOL),
            "share_non_optimal_or_violation": share(lambda r: r["status"] != "optimal"
                                                    or r["max_constraint_violation"] > VIOLATION_TOL),
            "eta_vs_centralized": _paired(ran, ref, "eta"), "phi_vs_centralized": _paired(ran, ref, "phi"),
        })
    return out


def worst_runs(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The row of the largest eta (an error row first, if any) of each (scenario, controller, mpc, F)."""
    def badness(r: dict[str, Any]) -> tuple[int, float, int]:
        return (r["status"] == "error", r["eta"] if math.isfinite(r["eta"]) else math.inf, -r["run"])

    return [max(group, key=badness) for group in _groups(rows).values()]


def safe_name(text: str) -> str:
    """A folder-name version of a controller name (``pkg.mod:factory`` -> ``pkg.mod_factory``)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def scenario_title(scenario: int | str) -> str:
    """``"scenario2"`` for a benchmark scenario number, the name otherwise (``"pnp"``)."""
    return f"scenario{scenario}" if isinstance(scenario, int) else str(scenario)


def worst_path(out: Path, row: dict[str, Any]) -> Path:
    """Where the worst run of a group is saved: ``worst/<scenario>_<controller>_MPC<mpc>_F<F>/dataSim.mat``."""
    name = f"{safe_name(scenario_title(row['scenario']))}_{safe_name(row['controller'])}_MPC{row['mpc']}_F{row['F']:g}"
    return out / "worst" / name / "dataSim.mat"


def replay_command(out: Path, row: dict[str, Any]) -> str:
    """The one-line command that re-runs this row's run and controller alone."""
    return (f"python -m experiments.montecarlo replay --out {out} --scenario {row['scenario']} "
            f"--run {row['run']} --controller {row['controller']} --mpc {row['mpc']} --mismatch {row['F']!r}")


def summarize(config: StudyConfig, rows: list[dict[str, Any]], out: Path,
              replayed: list[bool | None] | None = None) -> dict[str, Any]:
    """The summary as JSON-ready data: configuration, statistics, worst runs with replay commands.

    ``replayed``, in the order of :func:`worst_runs`: whether re-running each worst run gave
    the table's numbers bit for bit (recorded as ``replay_matches``).
    """
    worst = [{"scenario": r["scenario"], "F": r["F"], "controller": r["controller"], "mpc": r["mpc"], "run": r["run"],
              "eta": _finite(r["eta"]), "phi": _finite(r["phi"]), "status": r["status"], "mat": str(worst_path(out, r)),
              "replay": replay_command(out, r)} for r in worst_runs(rows)]
    for w, match in zip(worst, replayed or []):
        w["replay_matches"] = match
    return {"config": config.to_json(), "rows": len(rows), "groups": group_stats(rows), "worst": worst}


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _num(value: float | None, scale: float = 1.0) -> str:
    return "-" if value is None else f"{value * scale:.4g}"


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value:.1%}"


def _pair(d: dict[str, Any] | None) -> str:
    return "-" if d is None else f"{_num(d['mean'])} / {_num(d['worst'])}"


def markdown(summary: dict[str, Any]) -> str:
    """``summary.md``: one table per scenario, then the worst runs."""
    c = summary["config"]
    lines = [f"# Monte Carlo study: {c['runs']} runs per scenario, mismatch F = {', '.join(map(str, c['mismatch']))}, "
             f"noise {c['noise']}, seed {c['seed']}, model {c['discretization']}", ""]
    head = ("| controller | F | runs | errors | eta mean | eta median | eta p95 | eta worst | Phi mean | Phi median | "
            "Phi p95 | Phi worst | non-optimal | violation | d eta vs centr. (mean / worst) | "
            "d Phi vs centr. (mean / worst) |")
    lines += ["Statistics and shares over the runs without error (errors: runs with no closed loop, or one "
              "the harness stopped: see `runs.csv`, column reason).", ""]
    for s in dict.fromkeys(g["scenario"] for g in summary["groups"]):
        lines += [f"## {scenario_title(s)}", "", head, "|" + "---|" * 16]
        for g in (g for g in summary["groups"] if g["scenario"] == s):
            e, p, de, dp = g["eta"], g["phi"], g["eta_vs_centralized"], g["phi_vs_centralized"]
            lines.append(f"| {g['controller']} MPC{g['mpc']} | {g['F']:g} | {g['runs']} | {g['errors']} | "
                         f"{_num(e['mean'])} | {_num(e['median'])} | "
                         f"{_num(e['p95'])} | {_num(e['worst'])} | {_num(p['mean'])} | {_num(p['median'])} | "
                         f"{_num(p['p95'])} | {_num(p['worst'])} | {_share(g['share_non_optimal'])} | "
                         f"{_share(g['share_violation'])} | {_pair(de)} | {_pair(dp)} |")
        lines.append("")
    lines += ["## Worst runs (largest eta), saved for replay", ""]
    for w in summary["worst"]:
        lines.append(f"- {scenario_title(w['scenario'])}, {w['controller']} MPC{w['mpc']}, F = {w['F']:g}: run {w['run']}, "
                     f"eta {_num(w['eta'])}, status {w['status']}, `{w['mat']}`: `{w['replay']}`"
                     + ("" if w.get("replay_matches", True) else " (the saved replay DIFFERS from the table)"))
    return "\n".join(lines) + "\n"


def write_summary(summary: dict[str, Any], out: Path) -> None:
    """Write ``summary.json`` and ``summary.md`` into ``out`` (atomically)."""
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    write_text_atomic(out / "summary.md", markdown(summary))
