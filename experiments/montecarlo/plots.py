"""Plots of a study: distributions of eta and Phi per controller, eta against the mismatch size.

``eta_vs_mismatch.png``: with several mismatch levels F, for each controller the median over
runs of ``eta(run, F) / eta(run, F_min)`` against F, with the band between the 25th and 75th
percentiles (the runs at each level share their loads and variates, so the ratio isolates
the mismatch from the loads, which dominate eta itself); with one level, each run's eta
against its actual deviation (rms of plant/nominal - 1).

Figures are drawn on matplotlib's Agg canvas (``matplotlib.figure.Figure`` with
``FigureCanvasAgg``, chosen inside :func:`plot_study`, nothing set at import, no global
backend switch) and written atomically.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from experiments.montecarlo.summary import scenario_title
from pnsmpc.io.atomic import atomic_path

__all__ = ["plot_study"]


def _save(fig: Any, path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path


def _labels(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    seen: dict[tuple[str, str], None] = {}
    for r in rows:
        seen.setdefault((r["controller"], r["mpc"]), None)
    return list(seen)


def _values(rows: list[dict[str, Any]], s: int, label: tuple[str, str], key: str,
            F: float | None = None) -> list[float]:
    return [r[key] for r in rows if r["scenario"] == s and (r["controller"], r["mpc"]) == label
            and (F is None or r["F"] == F) and math.isfinite(r[key])]


def _distributions(rows: list[dict[str, Any]], scenarios: list[int], labels: list[tuple[str, str]],
                   levels: list[float], path: Path) -> Path:
    from matplotlib.figure import Figure

    boxes = [(lab, F) for F in levels for lab in labels]
    fig = Figure(figsize=(max(4.0, 0.9 * len(boxes)) * len(scenarios), 6.5), layout="constrained")
    axes = fig.subplots(2, len(scenarios), squeeze=False)
    names = [f"{c}\nMPC{m}" + (f"\nF={F:g}" if len(levels) > 1 else "") for (c, m), F in boxes]
    for col, s in enumerate(scenarios):
        for row, (key, title) in enumerate((("eta", "eta"), ("phi", "Phi"))):
            ax = axes[row][col]
            data = [_values(rows, s, lab, key, F) for lab, F in boxes]
            shown = [k for k, d in enumerate(data) if d]
            if shown:
                ax.boxplot([data[k] for k in shown], positions=[k + 1 for k in shown], showfliers=True)
            ax.set_xticks(range(1, len(boxes) + 1), names, fontsize=7)
            ax.set_title(f"{scenario_title(s)}: {title}", fontsize=10)
            ax.set_yscale("log" if all(v > 0 for d in data for v in d) and any(data) else "linear")
    return _save(fig, path)


def _ratios(rows: list[dict[str, Any]], s: int, label: tuple[str, str], F: float, base: float) -> list[float]:
    """``eta(run, F) / eta(run, base)`` of every run of this scenario and controller with both finite."""
    eta = {(r["run"], r["F"]): r["eta"] for r in rows if r["scenario"] == s and (r["controller"], r["mpc"]) == label}
    out = []
    for (run, level), value in eta.items():
        ref = eta.get((run, base), math.nan)
        if level == F and math.isfinite(value) and math.isfinite(ref) and ref > 0:
            out.append(value / ref)
    return out


def _mismatch(rows: list[dict[str, Any]], scenarios: list[int], labels: list[tuple[str, str]],
              levels: list[float], path: Path) -> Path:
    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.5 * len(scenarios), 3.8), layout="constrained")
    axes = fig.subplots(1, len(scenarios), squeeze=False)[0]
    for ax, s in zip(axes, scenarios):
        for lab in labels:
            name = f"{lab[0]} MPC{lab[1]}"
            if len(levels) > 1:
                data = [(F, _ratios(rows, s, lab, F, levels[0])) for F in levels]
                data = [(F, np.percentile(v, [25, 50, 75])) for F, v in data if v]
                if data:
                    xs, q = np.array([d[0] for d in data]), np.array([d[1] for d in data])
                    ax.plot(xs, q[:, 1], marker="o", label=name)
                    ax.fill_between(xs, q[:, 0], q[:, 2], alpha=0.2)
                continue
            pts = [(r["mismatch"], r["eta"]) for r in rows if r["scenario"] == s
                   and (r["controller"], r["mpc"]) == lab and math.isfinite(r["eta"])]
            if pts:
                xs, ys = zip(*pts)
                ax.scatter(xs, ys, s=8, alpha=0.6, label=name)
        ax.set_xlabel("mismatch level F" if len(levels) > 1 else "mismatch (rms of plant/nominal - 1)")
        ax.set_ylabel(f"eta / eta at F = {levels[0]:g} (same run)" if len(levels) > 1 else "eta")
        ax.set_title(scenario_title(s), fontsize=10)
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_study(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Draw ``distributions.png`` (box plots of eta and Phi) and ``eta_vs_mismatch.png`` into ``out``.

    Parameters
    ----------
    rows : list of dict
        The rows of ``runs.csv``.
    out : Path
        Folder to write into.

    Returns
    -------
    list of Path
        The files written.
    """
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    levels = sorted({r["F"] for r in rows})
    labels = _labels(rows)
    if not scenarios:
        return []
    return [_distributions(rows, scenarios, labels, levels, out / "distributions.png"),
            _mismatch(rows, scenarios, labels, levels, out / "eta_vs_mismatch.png")]
