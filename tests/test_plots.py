"""Sweep plots: width bounded whatever the size, bounds drawn, controllers distinguishable."""

from __future__ import annotations

import struct

import numpy as np
from conftest import two_area_toml

import pnsmpc
from experiments.plots import DPI, MAX_WIDTH_PX, build_figure, plot_scenario
from pnsmpc.network.synthetic import synthetic_network


class Hold:
    """u = clip(gain * dP_L): a cheap controller, so the tests draw real closed loops."""

    def __init__(self, u_max, gain):
        self.u_max, self.gain = u_max, gain

    def step(self, x, load):
        u = np.clip(self.gain * np.asarray(load, float), -self.u_max, self.u_max)
        return pnsmpc.ControlStep(u, "optimal", 0.0, "hold")


def runs(net, gains=(1.0, 1.0, 0.5)):
    return [pnsmpc.simulate_closed_loop(net, Hold(net.u_max, g), label=f"ctrl{k}") for k, g in enumerate(gains)]


def png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_png_at_most_4000_px_wide(tmp_path):
    two = pnsmpc.network.netfile.network_from_text(two_area_toml())
    fig = build_figure(two, runs(two))
    width, height = png_size(plot_scenario(two, runs(two), tmp_path / "p.png"))
    assert (width, height) == tuple(round(v) for v in fig.get_size_inches() * DPI)  # the PNG is the figure's size
    for M in (4, 9, 50):  # one block of panels, two blocks (wrapped 8 per row), the summary and heat maps
        net = pnsmpc.load_scenario("scenario1") if M == 4 else synthetic_network(M, "ring_chords", 3, None, 40, None)
        width, height = build_figure(net, runs(net, gains=(1.0, 0.5) if M < 50 else (1.0,))).get_size_inches() * DPI
        assert 800 <= width <= MAX_WIDTH_PX and height <= MAX_WIDTH_PX  # still a figure a person reads


def _bounds(ax):
    """Values of the horizontal lines drawn on ax (axhline: constant y over the axes)."""
    out = set()
    for line in ax.get_lines():
        x, y = line.get_xdata(), line.get_ydata()
        if len(y) == 2 and y[0] == y[1] and list(x) == [0, 1]:
            out.add(round(float(y[0]), 12))
    return out


def test_theta_and_u_bounds_are_drawn():
    net = pnsmpc.load_scenario("scenario1")
    fig = build_figure(net, runs(net))
    axes = np.array(fig.axes).reshape(5, 4)  # four rows of signals, then each input minus the first's
    for a, area in enumerate(net.areas):
        assert _bounds(axes[0, a]) == {area.theta_max, -area.theta_max}
        assert _bounds(axes[3, a]) == {area.u_max, -area.u_max}
    big = synthetic_network(50, "ring_chords", 3, None, 40, None)
    summary = build_figure(big, runs(big, gains=(1.0,)))
    assert _bounds(summary.axes[0]) == {1.0} and _bounds(summary.axes[2]) == {1.0}


def test_overlapping_controllers_are_distinguishable():
    net = pnsmpc.load_scenario("scenario1")
    fig = build_figure(net, runs(net))  # ctrl0 and ctrl1 are identical runs
    curves = [ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("ctrl")]
    assert [ln.get_label() for ln in curves] == ["ctrl0", "ctrl1", "ctrl2"]
    np.testing.assert_array_equal(curves[0].get_ydata(), curves[1].get_ydata())
    looks = {(ln.get_color(), ln.get_linestyle(), ln.get_marker()) for ln in curves}
    assert len(looks) == 3
    assert curves[0].get_linewidth() > curves[1].get_linewidth()  # the one drawn first shows underneath


class _NoPyplot:
    """A meta-path finder that refuses ``matplotlib.pyplot``."""

    def find_spec(self, name, path=None, target=None):
        if name == "matplotlib.pyplot":
            raise ImportError("experiments.plots imported matplotlib.pyplot")
        return None


def test_no_backend_switch_and_no_pyplot(tmp_path, monkeypatch):
    # plotting leaves matplotlib's global state alone: no pyplot import, no matplotlib.use, the same backend
    import sys

    import matplotlib

    monkeypatch.delitem(sys.modules, "matplotlib.pyplot", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_NoPyplot()] + sys.meta_path)
    switched = []
    monkeypatch.setattr(matplotlib, "use", lambda *a, **k: switched.append(a))
    before = matplotlib.rcParams._get_backend_or_none()
    net = pnsmpc.load_scenario("scenario1")
    plot_scenario(net, [], tmp_path / "empty.png")
    assert switched == [] and "matplotlib.pyplot" not in sys.modules
    assert matplotlib.rcParams._get_backend_or_none() == before
    assert png_size(tmp_path / "empty.png")[0] <= MAX_WIDTH_PX


def _overlap(fig, artist, axes) -> bool:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()
    box = artist.get_window_extent(renderer)
    return any(box.overlaps(ax.get_window_extent(renderer)) for ax in axes if ax.get_visible())


def test_the_legend_covers_no_panel_and_names_kind_design_and_failure():
    net = pnsmpc.load_scenario("scenario1")
    ok = pnsmpc.simulate_closed_loop(net, pnsmpc.make_controller(net, "D", "zero"))
    assert ok.controller == "MPCzero"

    class StopsAt10(Hold):
        def step(self, x, load):
            step = super().step(x, load)
            self.k = getattr(self, "k", -1) + 1
            return step if self.k < 10 else pnsmpc.ControlStep(np.r_[np.inf, step.u[1:]], "optimal", 0.0, "hold")

    failed = pnsmpc.simulate_closed_loop(net, StopsAt10(net.u_max, 1.0), label="mine MPCzero")
    fig = build_figure(net, [ok, failed], missing=["admm MPCzero: ControllerConfigError: no Dss model"])
    (legend,) = fig.legends
    names = [t.get_text() for t in legend.get_texts()]
    assert names[:2] == ["centralized MPCzero", "mine MPCzero (failed at step 10: non_finite)"]
    assert not _overlap(fig, legend, fig.axes)
    assert any(t.get_text() == "not shown (no result): admm MPCzero: ControllerConfigError: no Dss model"
               for t in fig.texts)
    curve = next(ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("mine"))
    y = curve.get_ydata()
    assert np.all(np.isfinite(y[:11])) and np.all(np.isnan(y[11:]))  # drawn up to where it stopped


def test_eight_controllers_get_eight_looks_and_a_difference_row():
    net = pnsmpc.load_scenario("scenario1")
    results = runs(net, gains=(1.0, 1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3))
    fig = build_figure(net, results)
    curves = [ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("ctrl")]
    assert len({(ln.get_color(), ln.get_linestyle(), ln.get_marker()) for ln in curves}) == 9
    assert len({ln.get_color() for ln in curves}) == 9
    diff = np.array(fig.axes).reshape(5, 4)[4, 0]  # area 1: each input minus ctrl0's
    lines = [ln for ln in diff.get_lines() if ln.get_label().startswith("ctrl")]
    np.testing.assert_array_equal(lines[1].get_ydata(), 0.0 * lines[1].get_ydata())  # ctrl1 == ctrl0
    assert np.abs(lines[2].get_ydata()).max() > 0.0


def test_the_large_network_plot_draws_its_load_steps_and_a_frequency_panel():
    big = synthetic_network(50, "ring_chords", 3, None, 40, None)
    fig = build_figure(big, runs(big, gains=(1.0,)))
    assert "load steps" in fig._suptitle.get_text()
    top = fig.axes[:3]
    assert "dω" in top[1].get_title()
    times = {float(ln.get_xdata()[0]) for ln in top[1].get_lines() if ln.get_color() == "tab:red"}
    assert times == {float(s.time) for s in big.load_steps}
    dots = [c for c in fig.axes[3].collections if c.get_offsets().shape[0] == len(big.load_steps)]
    assert len(dots) == 1  # the heat map marks each load step at its (time, area)
