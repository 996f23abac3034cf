"""The benchmark exercise's ranking: record fields and the ``tables.md`` ranking table.

The paper ("Benchmark exercise") ranks decentralized and distributed controllers against
centralized MPC by eta first, Phi second, then by how decentralized the design is.
:func:`ranking_fields` adds to an experiment's record what the ranking needs
(communication, iterations, per-area times, constraint violation, guarantee, the
controller's stated accuracy); :func:`ranking_markdown` writes one table per scenario with
every controller beside the centralized MPC of the same discretization and terminal design.

Ties: two values of eta (or Phi) that differ by at most the group's stated accuracy (the
largest :func:`stated_accuracy` of its controllers, e.g. ADMM's residual tolerance) are
equal for the ranking, which then goes on to the next criterion: Phi, then the design's
scope (:data:`DESIGN_SCOPES`, most decentralized first).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pnsmpc import Network, SimulationResult
from pnsmpc.settings import CONSTRAINT_VIOLATION_TOL, VERIFY_TOL

__all__ = ["DESIGN_SCOPES", "RANKING_KEYS", "constraint_violation", "rank_rows", "ranking_fields",
           "ranking_markdown", "ranking_step_times", "stated_accuracy", "violation_detail"]

RANKING_KEYS = ("iterations_mean", "iterations_max", "floats_per_step", "rounds_mean", "max_constraint_violation",
                "violation", "guarantee", "design_info", "accuracy")
"""Fields of the record itself (identical from one run to the next)."""

DESIGN_SCOPES = ("own model", "neighbours", "whole network")
"""What an area's design uses (:attr:`pnsmpc.ControllerSpec.design_scope`), most decentralized
first: the ranking's third criterion (a scope not stated ranks last)."""


def constraint_violation(result: SimulationResult, network: Network) -> float:
    """Largest violation of ``|dtheta_i| <= theta_max_i`` and ``|u_i| <= u_max_i`` in the run (0 if none)."""
    theta = np.abs(result.x[:, network.theta_indices()]) - network.theta_max
    u = np.abs(result.u) - network.u_max
    return float(max(0.0, np.nanmax(theta, initial=0.0), np.nanmax(u, initial=0.0)))


def violation_detail(result: SimulationResult, network: Network, tol: float = CONSTRAINT_VIOLATION_TOL) -> str | None:
    """The worst bound violation beyond ``tol`` in words (None when there is none), e.g.
    ``"|dtheta| of area 3 exceeds theta_max = 0.1 by 4.1e-06 at step 42"``."""
    worst = None
    for name, values, bound in (("dtheta", result.x[:, network.theta_indices()], network.theta_max),
                                ("u", result.u, network.u_max)):
        over = np.where(np.isnan(values), -np.inf, np.abs(values) - bound)
        k, i = np.unravel_index(int(np.argmax(over)), over.shape)
        if over[k, i] > tol and (worst is None or over[k, i] > worst[0]):
            worst = (float(over[k, i]), name, network.area_ids[i], "theta_max" if name == "dtheta" else "u_max",
                     float(bound[i]), int(k))
    if worst is None:
        return None
    amount, name, area, bound_name, bound, k = worst
    return f"|{name}| of area {area} exceeds {bound_name} = {bound:g} by {amount:.2g} at step {k}"


def stated_accuracy(controller: Any) -> float | None:
    """The tolerance to which ``controller`` states that its steps solve its problem.

    An iterative distributed solver's residual tolerances (``options.eps_primal``,
    ``options.eps_dual``: ADMM's, in rad) when it has them; for pnsmpc's other controllers
    (with ``.spec``: every step's answer KKT-verified)
    :data:`pnsmpc.settings.VERIFY_TOL`; None for a user's object, which states none.
    """
    options = getattr(controller, "options", None)
    eps = [float(v) for v in (getattr(options, "eps_primal", None), getattr(options, "eps_dual", None))
           if isinstance(v, (int, float))]
    if eps:
        return max(eps)
    return VERIFY_TOL if getattr(controller, "spec", None) is not None else None


def ranking_fields(result: SimulationResult | None, controller: Any, network: Network | None) -> dict[str, Any]:
    """The ranking's fields of one record (all None when the experiment did not run).

    ``floats_per_step``: mean floats sent per area and step (None for a controller without
    per-area records: centralized, a user's). ``violation``: :func:`violation_detail`. The
    step times are in :func:`ranking_step_times` (they go to the record's ``"timings"``).
    """
    out: dict[str, Any] = dict.fromkeys(RANKING_KEYS)
    if result is None:
        return out
    spec = getattr(controller, "spec", None)
    out["guarantee"] = getattr(spec, "guarantee", "not stated")
    out["design_info"] = getattr(spec, "design_scope", "not stated")
    out["accuracy"] = stated_accuracy(controller)
    out["max_constraint_violation"] = constraint_violation(result, network)
    out["violation"] = violation_detail(result, network)
    c = result.communication
    if c is not None and len(c.iterations):
        out.update(iterations_mean=float(c.iterations.mean()), iterations_max=int(c.iterations.max()),
                   floats_per_step=float(c.floats.mean()), rounds_mean=float(c.rounds.mean()))
    return out


def ranking_step_times(result: SimulationResult) -> dict[str, float | None]:
    """``step_time_parallel_median`` (median over the steps of the slowest area's compute time,
    what a parallel deployment waits for) and ``step_time_total_median`` (median of the sum of
    the areas' compute times); a controller without per-area records gets its step time for both.
    Over the steps that ran (a run that stopped early has fewer); None without any step."""
    c = result.communication
    if c is None or not len(c.iterations):
        ran = np.asarray(result.solve_time, dtype=float)[:len(result.status)]
        median = float(np.median(ran)) if ran.size else None
        return {"step_time_parallel_median": median, "step_time_total_median": median}
    return {"step_time_parallel_median": float(np.median(c.area_times.max(axis=1))),
            "step_time_total_median": float(np.median(c.area_times.sum(axis=1)))}


def _classes(values: list[float | None], tol: float) -> list[int]:
    """Tie classes of sorted values: a class holds the values within ``tol`` of its first (None: its own)."""
    out, cls, first = [], -1, None
    for v in values:
        if v is None or first is None or v - first > tol:
            cls, first = cls + 1, v
        out.append(cls)
    return out


def rank_rows(rows: Sequence[dict[str, Any]], tol: float) -> list[tuple[int, dict[str, Any]]]:
    """The records in ranking order with their rank (tied records share one).

    eta first, then Phi, each with differences up to ``tol`` as ties, then the design's scope
    (:data:`DESIGN_SCOPES`); records without eta come last.
    """
    by_eta = sorted(rows, key=lambda r: (r.get("eta") is None, r.get("eta") or 0.0))
    eta_class = dict(zip(map(id, by_eta), _classes([r.get("eta") for r in by_eta], tol)))
    keyed = []
    for cls in sorted(set(eta_class.values())):
        members = sorted((r for r in by_eta if eta_class[id(r)] == cls),
                         key=lambda r: (r.get("phi") is None, r.get("phi") or 0.0))
        for r, phi_cls in zip(members, _classes([r.get("phi") for r in members], tol)):
            scope = r.get("design_info")
            keyed.append(((cls, phi_cls, DESIGN_SCOPES.index(scope) if scope in DESIGN_SCOPES else len(DESIGN_SCOPES)),
                          r))
    keyed.sort(key=lambda t: (t[0], t[1].get("eta") or 0.0))
    out, rank, last = [], 0, None
    for position, (key, r) in enumerate(keyed, start=1):
        if key != last:
            rank, last = position, key
        out.append((rank, r))
    return out


def _pct(value: float | None, ref: float | None) -> str:
    if value is None or ref is None or ref == 0:
        return "-"
    return f"{100.0 * (value / ref - 1.0):+.4f}"


def _num(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _ms(seconds: float | None) -> str:
    return _num(None if seconds is None else 1e3 * seconds, ".3f")


def _redesigns(rec: dict[str, Any]) -> str:
    """Areas that redesigned at each event, e.g. ``"3 (t=50), 2 (t=100)"``; a controller whose design
    is local but that the harness rebuilt whole (no ``handle_event``) says so:
    ``"all 5, rebuilt whole (t=50)"``; ``"-"`` without events."""
    events = rec.get("events") or []
    if not events:
        return "-"
    local = rec.get("design_info") != "whole network"
    cells = []
    for e in events:
        count = len(e.get("redesigned") or [])
        what = f"all {count}, rebuilt whole" if e.get("rebuilt") and local else str(count)
        cells.append(f"{what} (t={e['time']}{'' if e.get('accepted') else ', refused'})")
    return ", ".join(cells)


def _design_time(rec: dict[str, Any]) -> str:
    """The initial design time, plus the events' design times when there are events [s]."""
    first = rec.get("timings", {}).get("design_time")
    events = [e.get("design_time") for e in rec.get("events") or [] if e.get("design_time") is not None]
    text = _num(first, ".2f")
    return f"{text} + {sum(events):.2f}" if events else text


def _status(rec: dict[str, Any]) -> str:
    """The status, with the violated bound when there is one (a guarantee the run did not keep)."""
    status = rec.get("status", "-")
    return f"{status}: {rec['violation']}" if rec.get("violation") else status


def _row(rank: int, rec: dict[str, Any], ref: dict[str, Any] | None) -> str:
    central = rec["controller"] == "centralized"
    floats = rec.get("floats_per_step")
    comm = "all states to one node" if central else "not reported" if floats is None else \
        "none" if floats == 0 else f"{floats:.1f} floats/area/step"
    its = "-" if rec.get("iterations_mean") is None else \
        f"{rec['iterations_mean']:.2f} / {rec['iterations_max']}"
    timings = rec.get("timings", {})
    cells = [rec["discretization"], f"MPC{rec['mpc']}", rec["controller"], _num(rec.get("eta"), ".6f"),
             "0 (reference)" if central else _pct(rec.get("eta"), ref and ref.get("eta")),
             _num(rec.get("phi"), ".6f"),
             "0 (reference)" if central else _pct(rec.get("phi"), ref and ref.get("phi")),
             str(rec.get("design_info") or "-"), _redesigns(rec), _design_time(rec), comm, its,
             _ms(timings.get("step_time_parallel_median")), _ms(timings.get("step_time_total_median")),
             _num(rec.get("max_constraint_violation"), ".2g"), str(rec.get("guarantee") or "-"), _status(rec),
             str(rank)]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"  # a "|" in a cell is escaped


HEADER = ("| disc. | MPC | controller | eta | eta vs centralized [%] | Phi | Phi vs centralized [%] "
          "| design uses | areas redesigned per event | design time [s] (initial + events) | online communication "
          "| iterations mean / max | parallel [ms/step] | total [ms/step] | max violation | guarantee | status "
          "| rank |")


def _tolerance(rows: Sequence[dict[str, Any]]) -> tuple[float, str]:
    """The group's stated accuracy (the largest of its records') and whose it is."""
    stated = [(r["accuracy"], r["controller"]) for r in rows if r.get("accuracy") is not None]
    return max(stated, default=(0.0, "none stated"))


def ranking_markdown(records: Sequence[dict[str, Any]]) -> str:
    """One ranking table per scenario ("" when every record is centralized).

    Rows: every controller of a (discretization, MPC) that has a non-centralized record, in
    the order of :func:`rank_rows` with the group's stated accuracy; percentages relative to
    the centralized record of the same scenario, discretization and MPC.
    """
    if all(r.get("controller", "centralized") == "centralized" for r in records):
        return ""
    parts = ["## Ranking of the benchmark exercise", "",
             "Ranked by eta, then Phi, then how decentralized the design is (own model, neighbours, whole "
             "network; the paper's section \"Benchmark exercise\"). Differences in eta or Phi within a group's "
             "stated accuracy (the largest solver tolerance of its controllers, below each table) are ties, "
             "ranked by the next criterion. Times are medians over the steps of one run on this machine. "
             "\"design uses\": what each area's design needs; on a network with events, the areas that "
             "redesigned at each event (a controller without its own event handling is rebuilt whole).", ""]
    for scen in dict.fromkeys(r["scenario"] for r in records):
        recs = [r for r in records if r["scenario"] == scen]
        groups = list(dict.fromkeys((r["discretization"], r["mpc"]) for r in recs
                                    if r.get("controller", "centralized") != "centralized"))
        if not groups:
            continue
        parts += [f"### {scen}", "", HEADER, "|" + "---|" * HEADER.count(" | ") + "---|"]
        notes = []
        for disc, mpc in groups:
            rows = [r for r in recs if (r["discretization"], r["mpc"]) == (disc, mpc)]
            ref = next((r for r in rows if r["controller"] == "centralized"), None)
            tol, whose = _tolerance(rows)
            parts += [_row(rank, r, ref) for rank, r in rank_rows(rows, tol)]
            notes.append(f"{disc} MPC{mpc}: ties within {tol:.2g} ({whose})")
        parts += ["", "Stated accuracy: " + "; ".join(notes) + ".", ""]
    return "\n".join(parts)
