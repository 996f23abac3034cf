"""Tests of ``python -m experiments.sweep``: usage errors, outputs, determinism, --jobs, --network.

The built-in scenarios are exercised with MPCzero only (fast); the full/diag designs run
on a small generated two-area network. The 18 benchmark experiments are run once, by
``tests/test_tables.py``.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import two_area_toml

from experiments import runner, sweep
from pnsmpc import load_mat

ROOT = Path(__file__).resolve().parents[1]



def values(doc: dict) -> list[dict]:
    """The records of a results.json without their timings (what must be identical on re-run)."""
    return [{k: v for k, v in rec.items() if k != "timings"} for rec in doc["experiments"]]


def run_main(args: list[str], capsys) -> tuple[int, str, str]:
    """Run the CLI in-process; argparse's own errors (SystemExit) give their exit code."""
    try:
        rc = sweep.main(args)
    except SystemExit as exc:
        rc = exc.code
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


@pytest.fixture
def small_net(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(two_area_toml(name="twoarea"))
    return path


@pytest.mark.parametrize("args, fragment", [
    (["--scenario", "4"], "unknown scenario '4'"),
    (["--scenario", "scenario9"], "unknown scenario"),
    (["--mpc", "fancy"], "unknown MPC 'fancy'"),
    (["--discretization", "Dxx"], "unknown discretization 'Dxx'"),
    (["--network", "no/such/file.toml"], "no/such/file.toml"),
    (["--jobs", "0"], "--jobs"),
    (["--jobs", "two"], "invalid int value"),
    (["--solver", "highs"], "highs"),
    (["--solver", "nosuchsolver"], "nosuchsolver"),
    (["--bogus"], "unrecognized arguments"),
    (["--scenario", "1", "--network", "x.toml"], "not allowed with"),
])
def test_bad_usage_is_one_line_exit_2_nothing_written(args, fragment, tmp_path, capsys):
    out = tmp_path / "out"
    rc, _, err = run_main(args + ["--out", str(out)], capsys)
    assert rc == 2
    assert fragment in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_malformed_network_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(two_area_toml(name="x").replace("H = 12.0", 'H = "big"'))
    out = tmp_path / "out"
    rc, _, err = run_main(["--network", str(bad), "--out", str(out)], capsys)
    assert rc == 2 and f"{bad}: area[1].H: expected" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_duplicate_and_unsafe_network_names(tmp_path, capsys):
    a, b, c = tmp_path / "a.toml", tmp_path / "b.toml", tmp_path / "c.toml"
    a.write_text(two_area_toml(name="same"))
    b.write_text(two_area_toml(name="same"))
    c.write_text(two_area_toml(name="../escape"))
    rc, _, err = run_main(["--network", str(a), str(b), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "'same'" in err
    rc, _, err = run_main(["--network", str(c), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "name" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("kind", ["under_a_file", "proc"])
def test_unwritable_out(kind, tmp_path, capsys):
    if kind == "under_a_file":
        blocker = tmp_path / "file"
        blocker.write_text("x")
        out = blocker / "sub"
    else:
        out = Path("/proc/pnsmpc-sweep-test")
    rc, _, err = run_main(["--scenario", "1", "--mpc", "zero", "--out", str(out)], capsys)
    assert rc == 2 and "--out" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_subprocess_error_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "experiments.sweep", "--mpc", "best", "--out", str(tmp_path / "o")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr and "unknown MPC 'best'" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_outputs_well_formed(tmp_path, capsys):
    out = tmp_path / "res"
    rc, stdout, err = run_main(["--scenario", "1", "--mpc", "zero", "--out", str(out)], capsys)
    assert rc == 0
    assert "[ 1/2] scenario1/D_MPCzero" in err and "[ 2/2] scenario1/Dss_MPCzero" in err
    assert "eta (paper Table" in stdout and "0.0249" in stdout
    doc = json.loads((out / "results.json").read_text())
    recs = doc["experiments"]
    assert [(r["scenario"], r["discretization"], r["mpc"]) for r in recs] == [
        ("scenario1", "D", "zero"), ("scenario1", "Dss", "zero")]
    for rec in recs:
        assert rec["status"] == "ok" and rec["reason"] is None
        assert rec["steps"] == rec["steps_optimal"] == 100
        assert sum(rec["path_counts"].values()) == 100
        assert rec["paper"]["eta"] == 0.0249 and abs(rec["paper"]["eta_diff"]) < 5e-5
        assert {"wall_time", "step_time_mean", "step_time_median", "step_time_max"} <= set(rec["timings"])
        mat = load_mat(out / "scenario1" / f"{rec['discretization']}_MPCzero" / "dataSim.mat")
        assert mat.eta == rec["eta"] and mat.phi == rec["phi"] and mat.u.shape == (100, 4)
        png = out / "scenario1" / f"{rec['discretization']}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 2 and float(rows[0]["eta"]) == recs[0]["eta"]
    md = (out / "tables.md").read_text()
    assert "## eta" in md and "## Phi" in md and "| scenario1 | D |" in md
    assert not list(out.rglob("*.tmp"))


def test_small_network_rerun_and_jobs_identical(small_net, tmp_path, capsys):
    runs = []
    for k, jobs in enumerate((1, 1, 2)):
        out = tmp_path / f"run{k}"
        plots = [] if k == 2 else ["--no-plots"]  # the pool also draws the plots
        rc, _, _ = run_main(["--network", str(small_net), "--jobs", str(jobs), "--out", str(out),
                             "--quiet"] + plots, capsys)
        assert rc == 0
        runs.append(json.loads((out / "results.json").read_text()))
    recs = runs[0]["experiments"]
    assert [(r["scenario"], r["discretization"], r["mpc"]) for r in recs] == [
        ("twoarea", d, m) for d in ("D", "Dss") for m in ("full", "diag", "zero")]
    assert all(r["status"] == "ok" and r["paper"] is None for r in recs)
    assert all(r["design"]["certified"] for r in recs if r["mpc"] != "zero")
    assert values(runs[0]) == values(runs[1]) == values(runs[2])
    assert (tmp_path / "run0" / "twoarea" / "Dss_MPCdiag" / "dataSim.mat").exists()
    assert not (tmp_path / "run0" / "twoarea" / "D.png").exists()
    for disc in ("D", "Dss"):
        assert (tmp_path / "run2" / "twoarea" / f"{disc}.png").read_bytes()[:4] == b"\x89PNG"
    assert "paper" not in (tmp_path / "run0" / "tables.md").read_text().split("## eta")[1]


def test_failed_experiment_recorded_others_run(small_net, tmp_path, capsys, monkeypatch):
    from lmi.errors import LmiInfeasibleError
    from pnsmpc import factory

    real = factory.terminal_design

    def failing(network, model, mpc):
        if mpc == "diag":
            raise LmiInfeasibleError("no block-diagonal design (test)")
        return real(network, model, mpc)

    monkeypatch.setattr(factory, "terminal_design", failing)
    out = tmp_path / "out"
    stale = out / "twoarea" / "D_MPCdiag" / "dataSim.mat"
    stale.parent.mkdir(parents=True)
    stale.write_text("old")
    rc, stdout, err = run_main(["--network", str(small_net), "--mpc", "diag", "zero", "--out", str(out),
                                "--no-plots"], capsys)
    assert rc == 1
    recs = json.loads((out / "results.json").read_text())["experiments"]
    status = {(r["discretization"], r["mpc"]): r for r in recs}
    assert status[("D", "diag")]["status"] == "failed"
    assert "LmiInfeasibleError: no block-diagonal design (test)" in status[("D", "diag")]["reason"]
    assert status[("D", "diag")]["eta"] is None
    assert status[("D", "zero")]["status"] == status[("Dss", "zero")]["status"] == "ok"
    assert not stale.exists()
    assert "Experiments not ok" in stdout and "failed" in (out / "tables.md").read_text()


def test_worker_failure_is_recorded(tmp_path):
    """A task that cannot reach its worker (here: unpicklable) is recorded as failed, not raised."""
    net = sweep.load_scenario("scenario1")
    bad = runner.ExperimentSpec(net, "D", "zero", solver=lambda: "qpoases")  # lambdas do not pickle
    outcomes = sweep.run_all([bad], tmp_path, jobs=2, quiet=True)
    assert len(outcomes) == 1 and outcomes[0].result is None
    rec = outcomes[0].record
    assert rec["status"] == "failed" and rec["reason"].startswith("worker process failed")
