"""The benchmark harness keeps working: ``python -m benchmarks --quick``.

Checks that the outputs exist and are well formed; timings are never asserted.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--out", str(out), "--docs", str(out / "docs")],
                          cwd=tmp_path_factory.getbasetemp(),
                          env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out, proc.stdout


def _num(v) -> bool:
    return isinstance(v, (int, float)) and v == v and v >= 0


def test_outputs_exist(quick_run):
    out, stdout = quick_run
    for name in ("bench.json", "bench.md", "mpc_times.png", "scaling.png"):
        assert (out / name).is_file(), name
    for name in ("mpc_times.png", "scaling.png"):
        assert (out / name).read_bytes()[:8] == PNG
    assert "| scenario | disc | MPC |" in stdout
    assert "| scenario | disc | MPC |" in (out / "bench.md").read_text()


def test_docs_page(quick_run):
    """--docs writes the generated page with its stamp and the figures it shows, headings from ##."""
    out, _ = quick_run
    docs = out / "docs"
    page = (docs / "harness.md").read_text()
    for stamp in ("- Command: `python -m benchmarks --quick --out ", "--docs ", "- Commit: `", "- Date: 20",
                  "- Machine: ", "- Load average: "):
        assert stamp in page, stamp
    assert "```{note}" in page  # the quick mode says so
    headings = [line for line in page.splitlines() if line.startswith("#")]
    assert headings[0] == "## The harness run" and all(h.startswith(("## ", "### ")) for h in headings)
    for name in ("mpc_times.png", "scaling.png"):
        assert f"]({name})" in page and (docs / name).read_bytes()[:8] == PNG
    assert json.loads((docs / "bench.json").read_text())["quick"] is True


def test_json_well_formed(quick_run):
    out, _ = quick_run
    rep = json.loads((out / "bench.json").read_text())
    for key in ("command", "quick", "machine", "mpc", "lmi", "sweep", "scaling", "targets", "wall_time_s"):
        assert key in rep, key
    assert rep["quick"] is True
    for key in ("platform", "cpu_model", "python", "casadi", "numpy"):
        assert rep["machine"][key], key
    assert rep["mpc"], "no MPC records"
    for rec in rep["mpc"]:
        assert {"scenario", "discretization", "mpc"} <= set(rec)
        assert "error" not in rec, rec.get("error")
        for name in ("controller", "cvxpy_clarabel", "opti_qpoases"):
            assert all(_num(rec[name][k]) for k in ("median_us", "p95_us", "max_us")), name
        assert _num(rec["ratios"]["cvxpy_clarabel/controller"])
        assert _num(rec["ratios"]["opti_qpoases/controller"])
    assert rep["lmi"]
    for rec in rep["lmi"]:
        assert {"scenario", "structure", "status", "wall_time"} <= set(rec)
        if not rec["status"].startswith("failed"):
            assert _num(rec["compile_time"]) and _num(rec["solve_time"])
    assert "skipped" in rep["sweep"] or "wall_time_s" in rep["sweep"]


def test_scaling_section(quick_run):
    out, _ = quick_run
    study = json.loads((out / "bench.json").read_text())["scaling"]
    assert study["records"]
    for rec in study["records"]:
        assert {"M", "n_states", "topology", "case", "label"} <= set(rec)
        assert "error" not in rec and "skipped" not in rec, rec
        if rec["label"].startswith("model"):
            assert _num(rec["pipeline_s"]) and rec["pipeline_s"] >= rec["dss_s"] and _num(rec["peak_rss_mb"])
        elif rec["label"].startswith("lmi"):
            assert _num(rec["wall_time"])
        else:
            assert rec["steps"] == study["Tsim"] and _num(rec["step"]["median"]) and _num(rec["peak_rss_mb"])
    labels = {r["label"] for r in study["records"]}
    assert {"model/dss", "condensed/controller", "condensed/qp:daqp", "sparse/qp:schur", "lmi/block"} <= labels
    sparse = [r for r in study["records"] if r["label"] == "sparse/qp:schur"]
    assert all(r["statuses"] == {"optimal": study["Tsim"]} for r in sparse)  # verified at every step
    assert isinstance(study["exponents"], dict)


def _cli(module: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("module, args, field", [
    ("benchmarks", ["--sizes", "1"], "--sizes"), ("benchmarks.scaling", ["--cases", "sparse:hpipm"], "--cases"),
])
def test_cli_refuses_bad_settings_before_work(module, args, field, tmp_path):
    proc = _cli(module, *args, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert field in last and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_bench_solvers_cold_column_is_a_fresh_instance(monkeypatch):
    """Each cold solve runs on a newly built casadi.conic instance; the warm one is built once
    and its answers equal the controller's verified inputs."""
    import benchmarks.solvers as solvers

    built = []

    class Counting(solvers.BareConic):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            built.append(self)

    monkeypatch.setattr(solvers, "BareConic", Counting)
    (row,) = solvers.bench_solvers(repeats=2, plugins=("daqp",))
    assert row["qp_steps"] >= 5 and row["failures"] == 0 and row["max_input_difference"] <= 1e-8
    assert len(built) == 1 + 2 * row["qp_steps"]  # one warm instance, then one per cold solve
    assert len(set(map(id, built))) == len(built)
