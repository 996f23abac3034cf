"""Reports of a sweep: ``results.json``, ``results.csv``, ``tables.md`` and console tables.

Every file is written atomically (temporary file in the same folder, then rename).
``results.json`` is ``{"experiments": [record, ...]}`` with the records of
:mod:`experiments.runner`; everything outside each record's ``"timings"`` is identical
from one run to the next.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.paper import PRINT_ROUNDING, REFERENCE, REFERENCE_REST_OFFSET
from experiments.ranking import ranking_markdown
from experiments.runner import experiment_key
from pnsmpc.io.atomic import write_text_atomic

MPC_ORDER = ("full", "diag", "zero")
CSV_FIELDS = ("scenario", "discretization", "mpc", "controller", "status", "eta", "phi", "paper_eta", "paper_phi",
              "eta_diff", "phi_diff", "steps", "steps_optimal", "design_time", "controller_build_time",
              "simulation_time", "step_time_mean", "step_time_median", "step_time_max", "wall_time", "reason")
"""Columns of ``results.csv``; the paper's values (``paper_*``, ``*_diff``) only on the rows of
the centralized controller of a built-in scenario, the paper's own experiments."""


def _reference_gaps(records: Sequence[dict[str, Any]], mpcs: tuple[str, ...]) -> dict[str, Any] | None:
    """This run against the benchmark's reference runs: Phi and eta gaps, steps, solvers."""
    rows = [(r, REFERENCE[(r["scenario"], r["discretization"], r["mpc"])]) for r in records
            if r.get("paper") and r["mpc"] in mpcs and r.get("eta") is not None and r.get("phi") is not None
            and (r["scenario"], r["discretization"], r["mpc"]) in REFERENCE]  # the paper's own experiments
    if not rows:
        return None
    phi = [ref[1] - r["phi"] for r, ref in rows]
    return {"n": len(rows), "below": sum(g > 0 for g in phi), "phi_lo": min(phi), "phi_hi": max(phi),
            "phi_abs": max(abs(g) for g in phi), "eta_abs": max(abs(r["eta"] - ref[0]) for r, ref in rows),
            "steps": sum(r["steps"] for r, _ in rows), "optimal": sum(r["steps_optimal"] for r, _ in rows),
            "solvers": sorted({str(r.get("solver")) for r, _ in rows}),
            "rest": max(REFERENCE_REST_OFFSET.get((r["scenario"], r["discretization"], r["mpc"]), 0.0)
                        for r, _ in rows)}


def reference_note(records: Sequence[dict[str, Any]]) -> str | None:
    """The note on the benchmark's reference runs, with every figure computed from ``records``.

    Returns None when no record of a built-in experiment has values (nothing to compare).
    """
    exact, zero = _reference_gaps(records, ("full", "diag")), _reference_gaps(records, ("zero",))
    parts = []
    if exact is not None:
        parts.append(
            f"In this run (solver {', '.join(exact['solvers'])}; {exact['optimal']} of {exact['steps']} "
            f"MPCfull/MPCdiag steps KKT-verified optima) our Phi is below the benchmark's reference runs' Phi "
            f"in {exact['below']} of {exact['n']} MPCfull/MPCdiag experiments (reference minus ours from "
            f"{exact['phi_lo']:.2g} to {exact['phi_hi']:.2g}), and our eta differs from theirs by at most "
            f"{exact['eta_abs']:.2g}. The reference MPCfull/MPCdiag runs are not exact solves of their MPC "
            f"problem: at rest their input stays up to {exact['rest']:.2g} off the load (the exact answer is "
            "u = dP_L), which moves their Phi in the fourth significant digit; hence Phi for full/diag is "
            "compared with the paper to 2e-4 only.")
    if zero is not None:
        parts.append(
            f"MPCzero ({zero['optimal']} of {zero['steps']} steps verified optima), an exact optimum in the "
            f"reference too: |eta - reference| <= {zero['eta_abs']:.2g} and |Phi - reference| <= "
            f"{zero['phi_abs']:.2g} in this run.")
    return " ".join(parts) if parts else None


def _fmt(value: float | None, spec: str = ".6f") -> str:
    return "n/a" if value is None else format(value, spec)


def _diff(value: float | None, ref: float | None) -> str:
    return "n/a" if value is None or ref is None else f"{value - ref:+.1e}"


def json_text(records: Sequence[dict[str, Any]], timings: dict[str, Any] | None = None,
              skipped: Sequence[str] = ()) -> str:
    """The text of ``results.json``: ``{"experiments": [...], "skipped": [...], "timings": {...}}``,
    floats exact.

    ``skipped``: the combinations asked for that a controller does not support (omitted when
    none); ``timings`` (the whole sweep's wall time, worker count) is omitted when None.
    """
    doc: dict[str, Any] = {"experiments": list(records)}
    if skipped:
        doc["skipped"] = list(skipped)
    if timings is not None:
        doc["timings"] = timings
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def csv_text(records: Sequence[dict[str, Any]]) -> str:
    """The text of ``results.csv``: one row per experiment, columns :data:`CSV_FIELDS`."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for rec in records:
        paper, timings = rec.get("paper") or {}, rec.get("timings") or {}
        row = {k: rec.get(k) for k in ("scenario", "discretization", "mpc", "controller", "status", "eta", "phi",
                                       "steps", "steps_optimal", "reason")}
        row.update(paper_eta=paper.get("eta"), paper_phi=paper.get("phi"),
                   eta_diff=paper.get("eta_diff"), phi_diff=paper.get("phi_diff"))
        row.update({k: timings.get(k) for k in CSV_FIELDS if k.endswith("_time") or k.startswith("step_time")})
        writer.writerow({k: "" if v is None else (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def _columns(records: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    cols: list[tuple[str, str]] = []
    for rec in records:
        key = (rec["scenario"], rec["discretization"])
        if key not in cols:
            cols.append(key)
    return cols


def index_table(records: Sequence[dict[str, Any]], index: str, *, markdown: bool) -> str:
    """One index table (``index`` = ``"eta"`` or ``"phi"``), transposed from the paper's layout.

    Rows are (scenario, discretization); for each MPC the columns give our value, the
    paper's printed value and the difference (ours - paper), when the paper has one.

    Parameters
    ----------
    records : sequence of dict
        Experiment records.
    index : {"eta", "phi"}
    markdown : bool
        Markdown table if True, aligned plain text otherwise.

    Returns
    -------
    str
    """
    records = [r for r in records if r.get("controller", "centralized") == "centralized"]  # others: ranking
    by_key = {(r["scenario"], r["discretization"], r["mpc"]): r for r in records}
    mpcs = [m for m in MPC_ORDER if any(r["mpc"] == m for r in records)]
    with_paper = any(r.get("paper") for r in records)
    header = ["scenario", "disc."]
    for m in mpcs:
        header += [f"MPC{m}", "paper", "diff"] if with_paper else [f"MPC{m}"]
    rows = []
    for scen, disc in _columns(records):
        row = [scen, disc]
        for m in mpcs:
            rec = by_key.get((scen, disc, m))
            ours = None if rec is None else rec.get(index)
            cell = _fmt(ours) if rec is None or rec["status"] == "ok" else f"{_fmt(ours)} ({rec['status']})"
            paper = (rec.get("paper") or {}).get(index) if rec else None
            row += [cell, _fmt(paper, ".4f"), _diff(ours, paper)] if with_paper else [cell]
        rows.append(row)
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(x) for x in col) for col in zip(header, *rows)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in rows])


def _failures(records: Sequence[dict[str, Any]]) -> list[str]:
    return [f"- {experiment_key(r['scenario'], r['discretization'], r['mpc'], r.get('controller', 'centralized'))}"
            f": {r['status']}: {r.get('reason')}" for r in records if r["status"] != "ok"]


def console_text(records: Sequence[dict[str, Any]]) -> str:
    """The two tables of the centralized controller (and any non-ok experiment) as plain text
    for the terminal; the ranking of other controllers is in ``tables.md``."""
    paper = any(r.get("paper") for r in records)
    eta_title = "eta (paper Table 'simulationsEta'; diff = ours - paper)" if paper else "eta"
    phi_title = "Phi (paper Table 'simulationsPhi'; diff = ours - paper)" if paper else "Phi"
    parts = []
    if any(r.get("controller", "centralized") == "centralized" for r in records):
        parts += [eta_title, index_table(records, "eta", markdown=False),
                  "", phi_title, index_table(records, "phi", markdown=False)]
    if any(r.get("controller", "centralized") != "centralized" for r in records):
        parts += ["" if parts else None, "The ranking of the other controllers is in tables.md."]
    bad = _failures(records)
    if bad:
        parts += ["", "Experiments not ok:"] + bad
    return "\n".join(p for p in parts if p is not None) + "\n"


def _paper_gaps(records: Sequence[dict[str, Any]]) -> str | None:
    """This run's largest differences from the paper's printed values, or None without any."""
    rows = [r for r in records if (r.get("paper") or {}).get("eta_diff") is not None]
    if not rows:
        return None
    parts = []
    for group, mpcs in (("MPCfull/MPCdiag", ("full", "diag")), ("MPCzero", ("zero",))):
        sel = [r for r in rows if r["mpc"] in mpcs]
        if sel:
            parts.append(f"{group}: |eta - paper| <= {max(abs(r['paper']['eta_diff']) for r in sel):.2g}, "
                         f"|Phi - paper| <= {max(abs(r['paper']['phi_diff']) for r in sel):.2g}")
    count = f"{len(rows)} experiment{'s' if len(rows) > 1 else ''} of the paper"
    return f"In this run ({count}): " + "; ".join(parts) + "."


def _title(records: Sequence[dict[str, Any]]) -> str:
    names = ", ".join(dict.fromkeys(r["scenario"] for r in records))
    if any(r.get("paper") for r in records):
        return "# HYCON2 PNS benchmark: performance indexes"
    return f"# Performance indexes: {names}" if names else "# Performance indexes"


def markdown_text(records: Sequence[dict[str, Any]], skipped: Sequence[str] = ()) -> str:
    """The text of ``tables.md``: the index tables of the centralized controller (beside the
    paper's values for its experiments), this run's differences from the paper and the note on
    the reference runs (computed from the records), the ranking, what was skipped and what
    was not ok."""
    with_paper = any(r.get("paper") for r in records)
    central = any(r.get("controller", "centralized") == "centralized" for r in records)
    parts = [_title(records), ""]
    if central:
        if with_paper:
            parts += [f"Paper values are printed with four decimals (rounding up to {PRINT_ROUNDING:g}); "
                      "diff = ours - paper.", ""]
        eta_title, phi_title = ("## eta (paper Table `simulationsEta`)", "## Phi (paper Table `simulationsPhi`)") \
            if with_paper else ("## eta", "## Phi")
        parts += [eta_title, "", index_table(records, "eta", markdown=True), "",
                  phi_title, "", index_table(records, "phi", markdown=True), ""]
    gaps = _paper_gaps(records)
    if gaps is not None:
        parts += [gaps, ""]
    note = reference_note(records)
    if note is not None:
        parts += ["**Note on the benchmark's reference runs.** " + note, ""]
    ranking = ranking_markdown(records)
    if ranking:
        parts += [ranking]
    if skipped:
        parts += ["## Not run", ""] + [f"- {line}" for line in skipped] + [""]
    bad = _failures(records)
    if bad:
        parts += ["## Experiments not ok", ""] + bad + [""]
    return "\n".join(parts)


def write_reports(records: Sequence[dict[str, Any]], out: Path, timings: dict[str, Any] | None = None,
                  skipped: Sequence[str] = ()) -> list[Path]:
    """Write ``results.json``, ``results.csv`` and ``tables.md`` into ``out``, atomically.

    Parameters
    ----------
    records : sequence of dict
    out : Path
        Existing output folder.
    timings : dict, optional
        Sweep-level timings stored under ``results.json``'s top-level ``"timings"``.
    skipped : sequence of str
        The combinations not run, and why (``results.json``'s ``"skipped"``, ``tables.md``).

    Returns
    -------
    list of Path
        The files written.
    """
    files = [(out / "results.json", json_text(records, timings, skipped)), (out / "results.csv", csv_text(records)),
             (out / "tables.md", markdown_text(records, skipped))]
    for path, text in files:
        write_text_atomic(path, text)
    return [p for p, _ in files]
