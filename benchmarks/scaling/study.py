"""The study: sizes x topologies x schemes x cases, one child each; records and growth exponents."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from benchmarks.scaling.child import CHILD_MEMORY_BYTES, run_in_child

__all__ = ["BARE_BUDGET", "CASE_KINDS", "CHILD_MEMORY_BYTES", "DEFAULT_BUDGET", "DEFAULT_CASES", "DEFAULT_SIZES",
           "DEFAULT_TOPOLOGIES", "LOOP_BUDGET", "SCALING_TSIM", "best_at", "case_failed", "case_metric",
           "check_settings", "expand_record", "fit_exponent", "run_scaling"]

DEFAULT_SIZES = (5, 10, 20, 50, 100, 200, 500, 1000)
DEFAULT_TOPOLOGIES = ("ring_chords", "grid")
#: kinds of scaling case (``<kind>:<what>``) and what each accepts after the colon
CASE_KINDS = ("model", "condensed", "sparse", "lmi")
DEFAULT_CASES = ("model:dss", "condensed:daqp", "sparse:schur+osqp", "lmi:block")
DEFAULT_BUDGET = 300.0
#: the closed loop of one case stops after this many seconds (recorded as fewer steps)
LOOP_BUDGET = 45.0
#: the bare QP of one plugin stops after this many seconds of solves (fewer steps recorded)
BARE_BUDGET = 30.0
SCALING_TSIM = 40
#: the synthetic networks' seed (recorded in the study)
SEED = 0


def check_settings(sizes: Sequence[int], cases: Sequence[str], budget: float) -> str | None:
    """One-line message naming the bad option, or None when the settings can run."""
    from benchmarks.solvers import PLUGIN_OPTIONS, SPARSE_PLUGIN_OPTIONS

    if any(int(M) < 2 for M in sizes):
        return "--sizes: expected integers >= 2"
    if not budget > 0:
        return f"--budget: expected seconds > 0, found {budget}"
    for case in cases:
        kind, _, what = case.partition(":")
        if kind not in CASE_KINDS:
            return f"--cases: unknown case {case!r}: expected <kind>:<what> with kind one of {', '.join(CASE_KINDS)}"
        allowed = {"model": ("dss",), "lmi": ("block",)}.get(kind)
        if allowed is not None and what not in allowed:
            return f"--cases: {case!r}: expected {kind}:<one of {', '.join(allowed)}>"
        names = what.split("+")
        if kind == "condensed" and not (names and set(names) <= set(PLUGIN_OPTIONS)):
            return f"--cases: {case!r}: expected condensed:<plugins of {', '.join(PLUGIN_OPTIONS)}, joined by +>"
        if kind == "sparse" and not (names[0] == "schur" and set(names[1:]) <= set(SPARSE_PLUGIN_OPTIONS)):
            return (f"--cases: {case!r}: expected sparse:schur[+<plugins of {', '.join(SPARSE_PLUGIN_OPTIONS)}, "
                    "joined by +>]")
    return None


def case_failed(rec: dict) -> bool:
    """Killed, skipped, errored or a failed design."""
    return "skipped" in rec or "error" in rec or str(rec.get("status", "")).startswith("failed")


def expand_record(rec: dict) -> list[dict]:
    """Give each timed formulation its own record (``label``).

    A ``condensed:...`` child measures the controller and the bare QP of each plugin on
    the same loop; they become ``condensed/controller`` and ``condensed/qp:<plugin>``; a
    ``sparse:schur+...`` child the sparse controller (``sparse/qp:schur``) and each bare
    plugin (``sparse/qp:<plugin>``); build time = the controller's + that plugin's setup,
    peak RSS of the shared child.
    """
    kind, _, what = rec["case"].partition(":")
    base = dict(rec)
    bare = base.pop("bare_qp", None)
    names = what.split("+")
    if kind not in ("condensed", "sparse"):
        base["label"] = {"model": "model/dss"}.get(kind, f"lmi/{what}")
        return [base]
    base["label"] = "condensed/controller" if kind == "condensed" else "sparse/qp:schur"
    out = [base]
    for name in (bare.keys() if bare else names[1:] if kind == "sparse" else names):
        r = {k: v for k, v in rec.items() if k in ("M", "n_states", "topology", "scheme", "case", "skipped",
                                                  "error", "peak_rss_mb", "nz", "n_rows", "Tsim", "steps")}
        r["label"] = f"{kind}/qp:{name}"
        if bare and name in bare:
            b = bare[name]
            r.update(build_time=rec["build_time"] + b["setup_time"], step=b["step"], step_cpu=b["step_cpu"],
                     bare_failures=b["failures"], max_input_difference=b["max_input_difference"], steps=b["step"]["n"])
            notes = []
            if b["step"]["n"] < rec.get("steps", 0):
                notes.append(f"{b['step']['n']} of {rec['steps']} loop steps solved (bare budget {BARE_BUDGET:g} s)")
            if b["failures"]:
                notes.append(f"{b['failures']} failed solves")
            if notes:
                r["note"] = "; ".join(notes)
        out.append(r)
    return out


def fit_exponent(Ms: Sequence[float], values: Sequence[float | None]) -> float | None:
    """Slope of log(value) against log(M) (least squares), None with fewer than 2 points."""
    pts = [(m, v) for m, v in zip(Ms, values) if v is not None and v > 0]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def case_metric(rec: dict) -> float | None:
    """The per-M figure plotted for a record: median step time (MPC), pipeline time (model), wall time (LMI)."""
    if "step" in rec:
        return rec["step"]["median"]
    if case_failed(rec):
        return None
    return rec.get("pipeline_s", rec.get("wall_time"))


def _exponents(records: list[dict], topologies, schemes) -> dict:
    out = {}
    for topology in topologies:
        for scheme in schemes:
            for label in dict.fromkeys(r["label"] for r in records):
                sel = [r for r in records if r["topology"] == topology and r["scheme"] == scheme
                       and r["label"] == label]
                if sel:
                    out[f"{topology}/{scheme}/{label}"] = fit_exponent([r["M"] for r in sel],
                                                                       [case_metric(r) for r in sel])
    return out


def run_scaling(sizes: Sequence[int] = DEFAULT_SIZES, topologies: Sequence[str] = DEFAULT_TOPOLOGIES,
                schemes: Sequence[str] = ("Dss",), cases: Sequence[str] = DEFAULT_CASES,
                budget: float = DEFAULT_BUDGET, Tsim: int = SCALING_TSIM,
                progress: Callable[[dict], None] | None = None) -> dict:
    """Run the study (one child process per case) and return its JSON-ready dict."""
    records: list[dict] = []
    stopped: dict[tuple, str] = {}
    for topology in topologies:
        for scheme in schemes:
            for M in sorted(sizes):
                for case in cases:
                    if case.startswith(("lmi", "model")) and scheme != schemes[0]:
                        continue  # neither depends on the MPC model's scheme: once
                    key = (topology, scheme, case)
                    rec = {"M": M, "n_states": 4 * M, "topology": topology, "scheme": scheme, "case": case}
                    if key in stopped:
                        rec["skipped"] = stopped[key]
                    else:
                        spec = {"M": M, "topology": topology, "scheme": scheme, "case": case, "seed": SEED,
                                "Tsim": Tsim, "budget": budget}
                        rec.update(run_in_child(spec, timeout=budget))
                        if "killed" in rec or case_failed(rec):
                            why = "too slow" if "killed" in rec or "skipped" in rec else "failed"
                            stopped[key] = f"skipped: {why} at M={M}"
                    for r in expand_record(rec):
                        records.append(r)
                        if progress:
                            progress(r)
    return {"sizes": list(sizes), "topologies": list(topologies), "schemes": list(schemes), "cases": list(cases),
            "budget_s": budget, "Tsim": Tsim, "seed": SEED, "records": records,
            "exponents": _exponents(records, topologies, schemes)}


def best_at(study: dict, M: int, kind: str | tuple[str, ...] = "") -> dict | None:
    """Fastest MPC record (by median step time) at size M whose label starts with ``kind``
    (e.g. ``"sparse"``, or ``("sparse/", "condensed/qp:")`` for a QP at every step)."""
    sel = [r for r in study["records"] if r["M"] == M and "step" in r and r["step"]["median"] is not None
           and r["label"].startswith(kind) and r["label"].split("/")[0] in ("condensed", "sparse")]
    return min(sel, key=lambda r: r["step"]["median"]) if sel else None
