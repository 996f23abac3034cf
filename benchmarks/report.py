"""The harness's Markdown tables and its per-step time plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from benchmarks.mpc import CONTROLLERS
from benchmarks.scaling import markdown_scaling
from pnsmpc.io.atomic import atomic_path

__all__ = ["markdown", "plot_mpc"]

_LABELS = {"controller": "pnsmpc CentralizedMpc", "cvxpy_clarabel": "cvxpy + Clarabel",
           "opti_qpoases": "Opti + qpOASES"}


def _machine_line(m: dict) -> str:
    return (f"Machine: {m['cpu_model']} ({m['cpu_count']} cores), {m['platform']}, Python {m['python']}, "
            f"CasADi {m['casadi']}, NumPy {m['numpy']}; load average at start "
            f"{', '.join(f'{v:.2f}' for v in m['loadavg_start'])}.")


def _mpc_rows(report: dict) -> list[str]:
    lines = ["### Per-step MPC time (microseconds; same closed loop, same run)", "",
             "| scenario | disc | MPC | ours median | p95 | max | Clarabel median | p95 | max | Opti+qpOASES median "
             "| p95 | max | Clarabel/ours | Opti/ours | paths |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["mpc"]:
        head = f"| {r['scenario']} | {r['discretization']} | {r['mpc']} | "
        if "controller" not in r:
            lines.append(head + f"error: {r.get('error', '?')} " + "| " * 11 + "|")
            continue
        cells = []
        for name in CONTROLLERS:
            s = r.get(name)
            cells += [f"{s['median_us']:.0f}", f"{s['p95_us']:.0f}", f"{s['max_us']:.0f}"] if s else ["-"] * 3
        ra = r.get("ratios", {})
        cells += [f"{ra.get('cvxpy_clarabel/controller', float('nan')):.0f}x",
                  f"{ra.get('opti_qpoases/controller', float('nan')):.0f}x",
                  ", ".join(f"{k} {v}" for k, v in r.get("path_counts", {}).items())]
        lines.append(head + " | ".join(cells) + " |")
    return lines


def _lmi_rows(report: dict) -> list[str]:
    lines = ["### LMI terminal design (seconds)", "",
             "| scenario | disc | structure | compile | solve | total wall | status |", "|---|---|---|---|---|---|---|"]
    for r in report["lmi"]:
        head = f"| {r['scenario']} | {r['discretization']} | {r['structure']} | "
        times = f"{r['compile_time']:.2f} | {r['solve_time']:.2f}" if "compile_time" in r else "- | -"
        lines.append(head + f"{times} | {r['wall_time']:.2f} | {r['status']} |")
    return lines


def _sweep_line(sw: dict) -> str:
    if "wall_time_s" not in sw:
        return sw.get("skipped", "not run")
    rss = f"{sw['peak_rss_mb']:.0f} MB" if sw.get("peak_rss_mb") else "n/a"
    return (f"`{sw['command']}`: wall time {sw['wall_time_s']:.1f} s, peak RSS {rss} (largest process), "
            f"exit code {sw['exit_code']}, {sw.get('experiments_ok')}/{sw.get('experiments')} experiments ok.")


def markdown(report: dict) -> str:
    """All sections of one run as Markdown (what ``bench.md`` holds)."""
    lines = [_machine_line(report["machine"]), ""] + _mpc_rows(report) + [""] + _lmi_rows(report)
    lines += ["", "### Default sweep", "", _sweep_line(report["sweep"])]
    if report.get("scaling"):
        lines += ["", "### Scaling (synthetic networks, MPCzero, N = 15, Dss model)", "",
                  markdown_scaling(report["scaling"])]
    lines += ["", "### Targets (issues 6 and 10)", "", "```", json.dumps(report["targets"], indent=1), "```"]
    return "\n".join(lines)


def plot_mpc(report: dict, path: Path) -> Path:
    """Bar chart of the median per-step times (bar to p95) of the three controllers per variant."""
    from matplotlib.figure import Figure

    recs = [r for r in report["mpc"] if "controller" in r]
    fig = Figure(figsize=(min(36.0, max(6.0, 0.6 * len(recs) + 2)), 4.5), dpi=110)
    ax = fig.subplots()
    xs = np.arange(len(recs))
    w = 0.27
    for j, name in enumerate(CONTROLLERS):
        med = [r[name]["median_us"] if r.get(name) else np.nan for r in recs]
        hi = [r[name]["p95_us"] - r[name]["median_us"] if r.get(name) else np.nan for r in recs]
        ax.bar(xs + (j - 1) * w, med, w, yerr=[np.zeros(len(hi)), hi], capsize=2, label=_LABELS[name])
    ax.set_yscale("log")
    ax.axhline(300, color="k", ls=":", lw=0.8)
    ax.set_xticks(xs, [f"{r['scenario'].replace('scenario', 'S')} {r['discretization']}\n{r['mpc']}" for r in recs],
                  fontsize=7)
    ax.set_ylabel("per-step time [us] (median, bar to p95)")
    ax.set_title("Per-step centralized MPC time on the same closed loop")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path
