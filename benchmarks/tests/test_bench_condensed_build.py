"""benchmarks.condensed_build: one small case end to end (fresh children, figures parsed)."""

from __future__ import annotations

from benchmarks import condensed_build


def test_condensed_build_bench_reports_a_small_case(capsys):
    assert condensed_build.main(["--M", "3", "--topologies", "ring_chords"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| 3 ")]
    assert len(rows) == 1 and "error" not in rows[0]
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cells[0] == "3 ring_chords" and cells[1] == "45 x 54"  # N = 15: 45 inputs; 14 x 3 angle rows + 12 terminal
    # printed with two decimals: an M = 3 build can print as 0.00 s / 0.00 MB, never negative
    assert float(cells[2]) >= 0 and float(cells[8].strip("*")) >= 0
    assert cells[12] == "optimal/active_set_map" and cells[16] == "True"


def test_measure_in_process_gives_consistent_memory_figures():
    r = condensed_build.measure(3, "grid")
    assert r["nz"] == 45 and r["first_status"] == "optimal" and r["plugin_success"]
    assert r["build_s"] > 0 and r["build_cpu_s"] > 0 and r["rss_after_mb"] >= r["rss_imports_mb"] > 0
    assert r["peak_build_mb"] >= r["rss_after_mb"] - 1e-9 or not r["peak_reset"]
    assert r["peak_plugin_increase_mb"] >= r["peak_step_increase_mb"] >= r["peak_increase_mb"]
