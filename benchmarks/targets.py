"""The speed targets of the harness (per-step time, ratio to cvxpy + Clarabel, M = 100 and 1000 figures), evaluated on one run's figures (never asserted)."""

from __future__ import annotations

import numpy as np

from benchmarks.scaling import best_at, case_failed

__all__ = ["evaluate_targets"]


def _scenario2(mpc: list[dict]) -> dict:
    s2 = [r for r in mpc if r.get("scenario") == "scenario2" and "controller" in r]
    if not s2:
        return {}
    worst = max(s2, key=lambda r: r["controller"]["median_us"])
    return {"scenario2_per_step_le_300us": {
        "target_us": 300, "worst_median_us": worst["controller"]["median_us"],
        "worst_variant": f"{worst['discretization']}_{worst['mpc']}",
        "max_p95_us": max(r["controller"]["p95_us"] for r in s2),
        "met_by_median": all(r["controller"]["median_us"] <= 300 for r in s2)}}


def _clarabel_ratio(mpc: list[dict]) -> dict:
    ratios = [r["ratios"]["cvxpy_clarabel/controller"] for r in mpc
              if "cvxpy_clarabel/controller" in r.get("ratios", {})]
    if not ratios:
        return {}
    return {"clarabel_ratio_ge_30x": {"target": 30, "min_ratio": min(ratios), "median_ratio": float(np.median(ratios)),
                                      "met": min(ratios) >= 30}}


def _best(study: dict, M: int, kind: str | tuple[str, ...], key: str, target_ms: float) -> dict:
    best = best_at(study, M, kind)
    if best is None:
        return {key: {"target_ms": target_ms, "measured": False}}
    return {key: {"target_ms": target_ms, "best_case": f"{best['topology']}/{best['label']}",
                  "median_ms": 1e3 * best["step"]["median"], "p95_ms": 1e3 * best["step"]["p95"],
                  "statuses": best.get("statuses"), "met_by_median": 1e3 * best["step"]["median"] <= target_ms}}


def _scaling(study: dict) -> dict:
    out = {**_best(study, 100, "", "M100_per_step_le_100ms", 100.0),
           **_best(study, 100, ("sparse/", "condensed/qp:"), "M100_full_qp_every_step_le_50ms", 50.0)}
    model = [r for r in study["records"] if r["M"] == 1000 and r["label"].startswith("model")]
    if model:
        out["M1000_read_model_dss_le_2s"] = [
            {"topology": r["topology"], "pipeline_s": r.get("pipeline_s"), "peak_rss_mb": r.get("peak_rss_mb"),
             "met": r.get("pipeline_s") is not None and r["pipeline_s"] <= 2.0} for r in model]
    l50 = [r for r in study["records"] if r["M"] == 50 and r["label"].startswith("lmi")]
    if l50:
        out["M50_block_lmi_designed"] = [
            {"topology": r["topology"], "designed": not case_failed(r), "wall_time_s": r.get("wall_time"),
             "status": r.get("status") or r.get("skipped") or r.get("error")} for r in l50]
    return out


def evaluate_targets(mpc: list[dict], study: dict | None) -> dict:
    """Each target with the measured figure and whether it is met."""
    out = {**_scenario2(mpc), **_clarabel_ratio(mpc)}
    if study is not None:
        out.update(_scaling(study))
    return out
