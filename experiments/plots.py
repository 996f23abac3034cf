"""Plots of a sweep: per scenario and discretization, every controller's run overlaid.

One PNG per (scenario, discretization), at most :data:`MAX_WIDTH_PX` pixels wide
whatever the network size:

* up to :data:`SMALL_MULTIPLES_MAX` areas, small multiples: for each area the angle
  deviation ``d theta_i`` with its bounds ``+-theta_max``, the frequency deviation
  ``d omega_i``, the tie-line power exported ``sum_j P_ij (d theta_i - d theta_j)`` and
  the input ``dP_ref,i`` with its bounds ``+-u_max`` and the load (dashed); at most
  :data:`COLUMNS_MAX` areas side by side, more areas wrap onto further rows of panels;
* beyond that, summary panels (the largest ``|d theta_i| / theta_max_i`` and
  ``|dP_ref,i| / u_max_i`` over the areas against time, bound 1 drawn) and, per
  controller, heat maps of ``d theta / theta_max`` and ``dP_ref / u_max`` over areas and time.

Each controller gets its own colour (up to 20 distinct ones), line style and staggered
markers (and earlier ones are drawn wider underneath), and is labelled by its kind and
terminal design (``"centralized MPCdiag"``, ``"admm MPCzero"``); with several controllers a
last row of panels shows each one's input minus the first one's, where curves that coincide
above differ. The legend sits outside the panels, on the right. A run that stopped early is
drawn up to its last sample and labelled with the step and kind of its failure; an
experiment without a result is named under the panels. Load steps are vertical red lines
(in the summary panels too; in the heat maps, red dots at (time, area)). Figures are made with
:class:`matplotlib.figure.Figure` (no pyplot, no backend switch) and written atomically.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from pnsmpc import Network, SimulationResult
from pnsmpc.io.atomic import atomic_path
from pnsmpc.network.layout import STATES_PER_AREA

__all__ = ["MAX_WIDTH_PX", "build_figure", "label", "plot_scenario", "tie_powers"]

THETA, OMEGA = 0, 1  # positions in an area's states (dtheta, domega, dPm, dPv)
DPI = 100
MAX_WIDTH_PX = 4000
COLUMNS_MAX = 8
SMALL_MULTIPLES_MAX = 16
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan",
          "black", "tab:gray", "gold", "navy", "lime", "teal", "coral", "indigo", "maroon", "darkkhaki", "orchid",
          "sienna")
LINESTYLES = ("-", "--", ":", "-.")
MARKERS = ("o", "s", "^", "D", "v", "x", "P", "*", "<", ">", "h", "+")
LEGEND_CHAR = 0.06
"""Inches per character of a legend entry (font size 7): the legend's width on the right."""
BOUND = {"color": "0.25", "linestyle": (0, (1, 1)), "linewidth": 0.9}


def tie_powers(network: Network, x: np.ndarray) -> np.ndarray:
    """Tie-line power exported by each area, shape ``(len(x), n_areas)``.

    Parameters
    ----------
    network : Network
    x : ndarray, shape (T, n)
        States.
    """
    theta = x[:, network.theta_indices()]
    out = np.zeros((x.shape[0], network.n_areas))
    for i, j, P in network.tie_indices():
        flow = P * (theta[:, i] - theta[:, j])
        flow = np.where(np.isnan(flow), 0.0, flow)  # a tie to an area out of the network (events) carries nothing
        out[:, i] += flow
        out[:, j] -= flow
    return np.where(np.isnan(theta), np.nan, out)


def _style(k: int, n_samples: int) -> dict:
    """Line style of the k-th controller: colour, dash, staggered markers, width."""
    every = max(1, n_samples // 8)
    return {"color": COLORS[k % len(COLORS)], "linestyle": LINESTYLES[k % len(LINESTYLES)],
            "marker": MARKERS[k % len(MARKERS)], "markersize": 3.5, "markevery": (k * every // 3 % every, every),
            "linewidth": max(0.9, 2.2 - 0.45 * k), "zorder": 3 + k}


def label(result: SimulationResult) -> str:
    """The legend entry of a run: controller kind and terminal design (``"centralized MPCzero"``,
    whose result is labelled ``"MPCzero"``), and the failure of a run that stopped early."""
    name = result.controller or "controller"
    if name.startswith("MPC") and " " not in name:
        name = f"centralized {name}"
    if result.failure is not None:
        name += f" (failed at step {result.failure.step}: {result.failure.kind})"
    return name


def _legend_width(results: Sequence[SimulationResult]) -> float:
    """Inches to keep right of the panels for the legend's longest entry."""
    return 0.7 + LEGEND_CHAR * max([len(label(r)) for r in results] + [12])


def _legend(fig: Figure, axes) -> None:
    """One legend for the figure, right of the panels (entries of every axes, each label once)."""
    handles: dict[str, object] = {}
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper right", fontsize=7, frameon=False,
                   bbox_to_anchor=(1.0, 1.0 - 0.55 / fig.get_figheight()))


def _missing(fig: Figure, missing: Sequence[str]) -> None:
    """Name the experiments that have no result to draw, under the panels."""
    if missing:
        fig.text(0.01, 0.005, "not shown (no result): " + "; ".join(missing), fontsize=7, color="tab:red",
                 va="bottom", wrap=True)


def _mark_loads(network: Network, axes_of_area) -> None:
    for step in network.load_steps:
        for ax in axes_of_area(network.area_index(step.area)):
            ax.axvline(step.time * network.Ts, color="tab:red", linewidth=0.6, alpha=0.6, zorder=1)


def _mark_events(network: Network, axes) -> None:
    """Black dashed lines at the network's plug-in / unplug events (the first panel row names them)."""
    for e in network.events:
        for ax in axes:
            ax.axvline(e.time * network.Ts, color="k", linestyle="--", linewidth=0.9, alpha=0.8, zorder=2)


def _small_multiples(network: Network, results: Sequence[SimulationResult]) -> Figure:
    M = network.n_areas
    cols = min(M, COLUMNS_MAX)
    blocks = math.ceil(M / cols)
    rows = 5 if len(results) > 1 else 4  # the last row: each input minus the first controller's
    legend = _legend_width(results)
    fig = Figure(figsize=(2.9 * cols + 0.9 + legend, 1.7 * rows * blocks + 1.1))
    axes = fig.subplots(rows * blocks, cols, sharex=True, squeeze=False)

    def panel(a: int, row: int):
        return axes[rows * (a // cols) + row, a % cols]

    for k, res in enumerate(results):
        kx, ku = np.arange(res.x.shape[0]) * res.Ts, np.arange(res.u.shape[0]) * res.Ts
        ties = tie_powers(network, res.x)
        kw = _style(k, res.u.shape[0]) | {"label": label(res)}
        for a in range(M):
            panel(a, 0).plot(kx, res.x[:, STATES_PER_AREA * a + THETA], **kw)
            panel(a, 1).plot(kx, res.x[:, STATES_PER_AREA * a + OMEGA], **kw)
            panel(a, 2).plot(kx, ties[:, a], **kw)
            panel(a, 3).step(ku, res.u[:, a], where="post", **kw)
            if rows == 5:
                panel(a, 4).step(ku, res.u[:, a] - results[0].u[:, a], where="post", **kw)
    if results:
        ku = np.arange(results[0].u.shape[0]) * results[0].Ts
        for a in range(M):
            panel(a, 3).step(ku, results[0].load[:, a], where="post", color="0.4", linestyle="--",
                             linewidth=0.8, label="load", zorder=2)
    for a, area in enumerate(network.areas):
        for row, bound in ((0, area.theta_max), (3, area.u_max)):
            for sign in (1.0, -1.0):
                panel(a, row).axhline(sign * bound, **BOUND, label="bound" if sign > 0 else None)
        panel(a, 0).set_title(f"area {area.id}", fontsize=9)
        if a % cols == 0:
            names = ("dθ [rad]", "dω [p.u.]", "dP_tie [p.u.]", "dP_ref [p.u.]", "dP_ref - first's [p.u.]")
            for row, name in enumerate(names[:rows]):
                panel(a, row).set_ylabel(name, fontsize=8)
    for b in range(blocks * cols - M):  # unused panels of the last row of blocks
        for row in range(rows):
            panel(M + b, row).set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=8)
    _mark_loads(network, lambda a: [panel(a, r) for r in range(rows)])
    _mark_events(network, axes.ravel())
    for e in network.events:
        panel(0, 0).annotate(f"{e.action} {e.area}", (e.time * network.Ts, 1.0), xycoords=("data", "axes fraction"),
                             fontsize=6, rotation=90, va="top", ha="right")
    for ax in axes.ravel():
        ax.grid(True, linewidth=0.3)
        ax.tick_params(labelsize=7)
    _legend(fig, axes)
    fig.subplots_adjust(left=0.6 / fig.get_figwidth() + 0.02, right=1.0 - legend / fig.get_figwidth(),
                        bottom=0.75 / fig.get_figheight(), top=1.0 - 0.55 / fig.get_figheight(), wspace=0.38,
                        hspace=0.18)
    return fig


def _heat_maps(network: Network, results: Sequence[SimulationResult]) -> Figure:
    theta_max, u_max = network.theta_max, network.u_max
    legend = _legend_width(results)
    fig = Figure(figsize=(21.0 + legend, 3.4 + 2.6 * max(len(results), 1)))
    axes = fig.subplots(1 + len(results), 3, squeeze=False)
    omega = network.theta_indices() + OMEGA
    for k, res in enumerate(results):
        t = np.arange(res.x.shape[0]) * res.Ts
        th = res.x[:, network.theta_indices()] / theta_max
        uu = res.u / u_max
        kw = _style(k, res.u.shape[0]) | {"label": label(res)}
        axes[0, 0].plot(t, np.abs(th).max(axis=1), **kw)
        axes[0, 1].plot(t, np.abs(res.x[:, omega]).max(axis=1), **kw)
        axes[0, 2].step(t[:-1], np.abs(uu).max(axis=1), where="post", **kw)
        for col, (data, name) in zip((0, 2), ((th, "dθ / θ_max"), (uu, "dP_ref / u_max"))):
            ax = axes[1 + k, col]
            image = ax.imshow(data.T, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-1.0, vmax=1.0,
                              extent=(0.0, data.shape[0] * res.Ts, 0.5, network.n_areas + 0.5),
                              interpolation="nearest")
            ax.set_title(f"{label(res)}: {name} (colour limits = the bounds)", fontsize=9)
            ax.set_ylabel("area (state order)", fontsize=8)
            fig.colorbar(image, ax=ax, fraction=0.03)
            _load_dots(network, ax)
        ax = axes[1 + k, 1]
        w = res.x[:, omega]
        lim = max(float(np.nanmax(np.abs(w), initial=0.0)), 1e-12)
        image = ax.imshow(w.T, aspect="auto", origin="lower", cmap="PuOr_r", vmin=-lim, vmax=lim,
                          extent=(0.0, w.shape[0] * res.Ts, 0.5, network.n_areas + 0.5), interpolation="nearest")
        ax.set_title(f"{label(res)}: dω [p.u.]", fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.03)
        _load_dots(network, ax)
    titles = ("max over areas of |dθ_i| / θ_max,i", "max over areas of |dω_i| [p.u.]",
              "max over areas of |dP_ref,i| / u_max,i")
    for col, name in enumerate(titles):
        if col != 1:
            axes[0, col].axhline(1.0, **BOUND, label="bound")
        axes[0, col].set_title(name, fontsize=9)
        axes[0, col].grid(True, linewidth=0.3)
    for time in sorted({s.time for s in network.load_steps}):
        for ax in axes[0]:
            ax.axvline(time * network.Ts, color="tab:red", linewidth=0.6, alpha=0.6, zorder=1)
    _legend(fig, axes[0])
    _mark_events(network, axes.ravel())
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=8)
    fig.subplots_adjust(left=0.04, right=1.0 - legend / fig.get_figwidth(), bottom=0.8 / fig.get_figheight(),
                        top=1.0 - 0.6 / fig.get_figheight(), wspace=0.2, hspace=0.45)
    return fig


def _load_dots(network: Network, ax) -> None:
    """A load step as a red dot at its (time, area) on a heat map (rows: areas in state order)."""
    if network.load_steps:
        ax.scatter([s.time * network.Ts for s in network.load_steps],
                   [network.area_index(s.area) + 1 for s in network.load_steps], s=6, c="tab:red", zorder=4)


def build_figure(network: Network, results: Sequence[SimulationResult], missing: Sequence[str] = (),
                 scheme: str = "") -> Figure:
    """The figure of one scenario and discretization (see the module docstring).

    Parameters
    ----------
    network : Network
        The network the results belong to (areas, bounds, ties, load steps).
    results : sequence of SimulationResult
        The runs to overlay, one per controller (labels by :func:`label`).
    missing : sequence of str
        Experiments without a result (each ``"<controller>: <reason>"``), named on the figure.
    scheme : str
        The discretization, for the title (default: the first result's).

    Returns
    -------
    matplotlib.figure.Figure
        At most :data:`MAX_WIDTH_PX` pixels wide at :data:`DPI`.
    """
    if network.n_areas <= SMALL_MULTIPLES_MAX:
        fig = _small_multiples(network, results)
    else:
        fig = _heat_maps(network, results)
    _missing(fig, missing)
    scheme = scheme or (results[0].scheme if results else "")
    loads = "red lines: load steps" if network.n_areas <= SMALL_MULTIPLES_MAX else \
        "red lines and dots: load steps"
    fig.suptitle(f"{network.name}, discretization {scheme} ({loads}; dotted: bounds"
                 f"{'; black dashed: plug-in/unplug events' if network.events else ''})",
                 fontsize=11)
    return fig


def plot_scenario(network: Network, results: Sequence[SimulationResult], path: Path,
                  missing: Sequence[str] = (), scheme: str = "") -> Path:
    """Draw the results of one scenario and discretization into a PNG file (atomically).

    Parameters
    ----------
    network : Network
    results : sequence of SimulationResult
        The runs to overlay (several controllers of one experiment, or several experiments).
    path : Path
        PNG file to write.
    missing, scheme
        As in :func:`build_figure`.

    Returns
    -------
    Path
        ``path``.
    """
    fig = build_figure(network, results, missing, scheme)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    return path
