"""The benchmark exercise's ranking: record fields and the ``tables.md`` ranking table.

The paper ("Benchmark exercise") ranks decentralized and distributed controllers against
centralized MPC by eta first, Phi second, then by how decentralized the design is.
:func:`ranking_fields` adds to an experiment's record what the ranking needs
(communication, iterations, per-area times, constraint violation, guarantee);
:func:`ranking_markdown` writes one table per scenario with every controller beside the
centralized MPC of the same discretization and terminal design.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pnsmpc import Network, SimulationResult

__all__ = ["RANKING_KEYS", "ranking_fields", "ranking_step_times", "ranking_markdown", "constraint_violation"]

RANKING_KEYS = ("iterations_mean", "iterations_max", "floats_per_step", "rounds_mean", "max_constraint_violation",
                "guarantee", "design_info")
"""Fields of the record itself (identical from one run to the next)."""


def constraint_violation(result: SimulationResult, network: Network) -> float:
    """Largest violation of ``|dtheta_i| <= theta_max_i`` and ``|u_i| <= u_max_i`` in the run (0 if none)."""
    theta = np.abs(result.x[:, network.theta_indices()]) - network.theta_max
    u = np.abs(result.u) - network.u_max
    return float(max(0.0, np.nanmax(theta, initial=0.0), np.nanmax(u, initial=0.0)))


def ranking_fields(result: SimulationResult | None, controller: Any, network: Network | None) -> dict[str, Any]:
    """The ranking's fields of one record (all None when the experiment did not run).

    ``floats_per_step``: mean floats sent per area and step (None for a controller without
    per-area records: centralized, a user's). The step times are in
    :func:`ranking_step_times` (they go to the record's ``"timings"``).
    """
    out: dict[str, Any] = dict.fromkeys(RANKING_KEYS)
    if result is None:
        return out
    spec = getattr(controller, "spec", None)
    out["guarantee"] = getattr(spec, "guarantee", "not stated")
    out["design_info"] = getattr(spec, "design_scope", "not stated")
    out["max_constraint_violation"] = constraint_violation(result, network)
    c = result.communication
    if c is not None:
        out.update(iterations_mean=float(c.iterations.mean()), iterations_max=int(c.iterations.max()),
                   floats_per_step=float(c.floats.mean()), rounds_mean=float(c.rounds.mean()))
    return out


def ranking_step_times(result: SimulationResult) -> dict[str, float]:
    """``step_time_parallel_median`` (median over the steps of the slowest area's compute time,
    what a parallel deployment waits for) and ``step_time_total_median`` (median of the sum of
    the areas' compute times); a controller without per-area records gets its step time for both."""
    c = result.communication
    if c is None:
        median = float(np.median(result.solve_time))
        return {"step_time_parallel_median": median, "step_time_total_median": median}
    return {"step_time_parallel_median": float(np.median(c.area_times.max(axis=1))),
            "step_time_total_median": float(np.median(c.area_times.sum(axis=1)))}


def _pct(value: float | None, ref: float | None) -> str:
    if value is None or ref is None or ref == 0:
        return "-"
    return f"{100.0 * (value / ref - 1.0):+.4f}"


def _num(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _ms(seconds: float | None) -> str:
    return _num(None if seconds is None else 1e3 * seconds, ".3f")


def _redesigns(rec: dict[str, Any]) -> str:
    """Areas that redesigned at each event, e.g. ``"3 (t=50), 2 (t=100)"``; ``"-"`` without events."""
    events = rec.get("events") or []
    if not events:
        return "-"
    return ", ".join(f"{len(e.get('redesigned') or [])} (t={e['time']}{'' if e.get('accepted') else ', refused'})"
                     for e in events)


def _design_time(rec: dict[str, Any]) -> str:
    """The initial design time, plus the events' design times when there are events [s]."""
    first = rec.get("timings", {}).get("design_time")
    events = [e.get("design_time") for e in rec.get("events") or [] if e.get("design_time") is not None]
    text = _num(first, ".2f")
    return f"{text} + {sum(events):.2f}" if events else text


def _row(rec: dict[str, Any], ref: dict[str, Any] | None) -> str:
    central = rec["controller"] == "centralized"
    comm = "all states to one node" if central else (
        "none" if rec.get("floats_per_step") == 0 else f"{_num(rec.get('floats_per_step'), '.1f')} floats/area/step")
    its = "-" if rec.get("iterations_mean") is None else \
        f"{rec['iterations_mean']:.2f} / {rec['iterations_max']}"
    cells = [rec["discretization"], f"MPC{rec['mpc']}", rec["controller"], _num(rec.get("eta"), ".6f"),
             "0 (reference)" if central else _pct(rec.get("eta"), ref and ref.get("eta")),
             _num(rec.get("phi"), ".6f"),
             "0 (reference)" if central else _pct(rec.get("phi"), ref and ref.get("phi")),
             str(rec.get("design_info") or "-"), _redesigns(rec), _design_time(rec), comm, its, _ms(rec.get("timings", {}).get("step_time_parallel_median")),
             _ms(rec.get("timings", {}).get("step_time_total_median")), _num(rec.get("max_constraint_violation"), ".2g"),
             str(rec.get("guarantee") or "-"), rec.get("status", "-")]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"  # a "|" in a cell is escaped


HEADER = ("| disc. | MPC | controller | eta | eta vs centralized [%] | Phi | Phi vs centralized [%] | design uses "
          "| areas redesigned per event | design time [s] (initial + events) | online communication | iterations mean / max | parallel [ms/step] | total [ms/step] "
          "| max violation | guarantee | status |")


def ranking_markdown(records: Sequence[dict[str, Any]]) -> str:
    """One ranking table per scenario ("" when every record is centralized).

    Rows: every controller of a (discretization, MPC) that has a non-centralized record,
    sorted by eta within it; percentages relative to the centralized record of the same
    scenario, discretization and MPC.
    """
    if all(r.get("controller", "centralized") == "centralized" for r in records):
        return ""
    parts = ["## Ranking of the benchmark exercise", "",
             "Ranked by eta, then Phi, then how decentralized the design is (the paper's section "
             "\"Benchmark exercise\"). Times are medians over the steps of one run on this machine. "
             "\"design uses\": what each area's design needs (own model / neighbours' / whole network); "
             "on a network with events, the areas that redesigned at each event.", ""]
    scenarios = list(dict.fromkeys(r["scenario"] for r in records))
    for scen in scenarios:
        recs = [r for r in records if r["scenario"] == scen]
        groups = list(dict.fromkeys((r["discretization"], r["mpc"]) for r in recs
                                    if r.get("controller", "centralized") != "centralized"))
        if not groups:
            continue
        parts += [f"### {scen}", "", HEADER, "|" + "---|" * HEADER.count(" | ") + "---|"]
        for disc, mpc in groups:
            rows = [r for r in recs if (r["discretization"], r["mpc"]) == (disc, mpc)]
            ref = next((r for r in rows if r["controller"] == "centralized"), None)
            rows.sort(key=lambda r: (r.get("eta") is None, r.get("eta") or 0.0, r.get("phi") or 0.0))
            parts += [_row(r, ref) for r in rows]
        parts.append("")
    return "\n".join(parts)
