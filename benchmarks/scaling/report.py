"""Tables, progress lines and the log-log plot of a scaling study."""

from __future__ import annotations

from pathlib import Path

from benchmarks.scaling.study import case_failed, case_metric
from pnsmpc.io.atomic import atomic_path

__all__ = ["markdown_scaling", "plot_scaling", "progress_line"]

_PANELS = (("mpc", "median per-step MPC time [s]", "centralized MPCzero, N = 15"),
           ("model", "read + validate + continuous + Dss [s]", "model pipeline"),
           ("lmi", "LMI design wall time [s]", "block-diagonal LMI design"))


def _panel(label: str) -> str:
    head = label.split("/")[0]
    return head if head in ("model", "lmi") else "mpc"


def plot_scaling(study: dict, path: Path) -> Path:
    """Log-log plot of median step time (MPC), pipeline time (model) and design time (LMI) against M."""
    from matplotlib.figure import Figure

    panels = [p for p in _PANELS if any(_panel(r["label"]) == p[0] for r in study["records"])] or [_PANELS[0]]
    fig = Figure(figsize=(5.5 * len(panels), 4.8), dpi=110)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    labels = list(dict.fromkeys(k.split("/", 2)[2] for k in study["exponents"]))
    colour = {lab: f"C{i % 10}" for i, lab in enumerate(labels)}
    for ax, (panel, ylabel, title) in zip(axes, panels):
        for key, exp in study["exponents"].items():
            topology, scheme, label = key.split("/", 2)
            if _panel(label) != panel:
                continue
            pts = [(r["M"], case_metric(r)) for r in study["records"] if r["topology"] == topology
                   and r["scheme"] == scheme and r["label"] == label and case_metric(r)]
            if not pts:
                continue
            xs, ys = zip(*pts)
            tag = f"{label} {topology}" + (f" {scheme}" if len(study["schemes"]) > 1 else "")
            tag += f" (slope {exp:.2f})" if exp is not None else ""
            ax.loglog(xs, ys, "-" if topology == "ring_chords" else "--", marker="o", color=colour[label], label=tag)
        if panel == "mpc":
            ax.axhline(0.05, color="k", lw=0.8, ls=":")  # the 50 ms target of a full QP at M = 100
        ax.set_xlabel("areas M (states 4M)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=6)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def _ms(v) -> str:
    return f"{1e3 * v:.3f}" if v is not None else "-"


def _mpc_row(r: dict, note: str) -> tuple[list[str], str]:
    s = r["step"]
    cpu = r.get("step_cpu", {}).get("median")
    bad = {k: v for k, v in r.get("statuses", {}).items() if k != "optimal"}
    if bad:
        note = (note + f" non-optimal: {bad}").strip()
    return [f"{r['build_time']:.2f}", _ms(s["median"]), _ms(s["p95"]), _ms(s["max"]), str(r["steps"]), _ms(cpu)], note


def markdown_scaling(study: dict) -> str:
    """Markdown tables of the study: MPC and LMI cases, then the model pipeline."""
    lines = ["| topology | M | states | formulation | build [s] | median [ms] | p95 [ms] | max [ms] | steps | "
             "CPU median [ms] | peak RSS [MB] | note |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    model = []
    for r in study["records"]:
        if r["label"].startswith("model"):
            model.append(r)
            continue
        note = r.get("skipped") or r.get("error") or r.get("note") or ""
        if "step" in r:
            cells, note = _mpc_row(r, note)
        elif not case_failed(r) and "wall_time" in r:
            cells = [f"{r.get('compile_time', float('nan')):.2f} compile",
                     f"{r.get('solve_time', float('nan')):.2f} s solve", "-", f"{r['wall_time']:.2f} s total", "-", "-"]
            note = (note + " " + str(r.get("status", ""))).strip()
        else:
            cells = ["-"] * 6
        rss = f"{r['peak_rss_mb']:.0f}" if "peak_rss_mb" in r else "-"
        scheme = f"({r['scheme']}) " if len(study["schemes"]) > 1 else ""
        lines.append(f"| {r['topology']} | {r['M']} | {r['n_states']} | {r['label']} {scheme}| "
                     + " | ".join(cells) + f" | {rss} | {note} |")
    if model:
        lines += ["", "Model pipeline (write the file, then read + validate, continuous model, Dss):", "",
                  "| topology | M | states | read + validate [s] | continuous [s] | Dss [s] | total [s] | "
                  "peak RSS [MB] | note |", "|---|---|---|---|---|---|---|---|---|"]
        for r in model:
            if case_failed(r):
                lines.append(f"| {r['topology']} | {r['M']} | {r['n_states']} | - | - | - | - | - | "
                             f"{r.get('skipped') or r.get('error')} |")
                continue
            lines.append(f"| {r['topology']} | {r['M']} | {r['n_states']} | {r['read_validate_s']:.3f} | "
                         f"{r['continuous_s']:.3f} | {r['dss_s']:.3f} | {r['pipeline_s']:.3f} | "
                         f"{r['peak_rss_mb']:.0f} | |")
    lines += ["", "Fitted growth exponents (slope of log time vs log M): " + ", ".join(
        f"{k}: {v:.2f}" for k, v in study["exponents"].items() if v is not None)]
    return "\n".join(lines)


def progress_line(r: dict) -> str:
    """One line per finished record (printed while the study runs)."""
    head = f"{r['topology']:11s} {r['scheme']:3s} M={r['M']:<4d} {r['label']:22s}"
    if "step" in r and r["step"]["median"] is not None:
        return head + (f" build {r['build_time']:.2f}s median {1e3 * r['step']['median']:.3f} ms "
                       f"max {1e3 * r['step']['max']:.3f} ms rss {r['peak_rss_mb']:.0f} MB {r.get('statuses', '')}")
    if "pipeline_s" in r:
        return head + f" pipeline {r['pipeline_s']:.3f}s (Dss {r['dss_s']:.3f}s) rss {r['peak_rss_mb']:.0f} MB"
    if not case_failed(r) and "wall_time" in r:
        return head + f" {r.get('status')} {r['wall_time']:.2f}s rss {r.get('peak_rss_mb', 0):.0f} MB"
    return head + " " + (r.get("skipped") or r.get("error") or "?")
