"""Tests of ``python -m experiments.sweep``: usage errors, outputs, determinism, --jobs, --network.

The built-in scenarios are exercised with MPCzero only (fast); the full/diag designs run
on a small generated two-area network. The 18 benchmark experiments are run once, by
``tests/test_tables.py``.
"""

from __future__ import annotations

import csv
import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import two_area_toml

from experiments import runner, sweep
from pnsmpc import load_mat, simulate_closed_loop
from pnsmpc.network.netfile import network_to_text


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
    # in this process, then in two fresh worker processes (which also draw the plots): the same records
    runs = []
    for k, jobs in enumerate((1, 2)):
        out = tmp_path / f"run{k}"
        plots = [] if k == 1 else ["--no-plots"]
        rc, _, _ = run_main(["--network", str(small_net), "--jobs", str(jobs), "--out", str(out),
                             "--discretization", "D", "--quiet"] + plots, capsys)
        assert rc == 0
        runs.append(json.loads((out / "results.json").read_text()))
    recs = runs[0]["experiments"]
    assert [(r["scenario"], r["discretization"], r["mpc"]) for r in recs] == [
        ("twoarea", "D", m) for m in ("full", "diag", "zero")]
    assert all(r["status"] == "ok" and r["paper"] is None for r in recs)
    assert all(r["design"]["certified"] for r in recs if r["mpc"] != "zero")
    assert values(runs[0]) == values(runs[1])
    assert (tmp_path / "run0" / "twoarea" / "D_MPCdiag" / "dataSim.mat").exists()
    assert not (tmp_path / "run0" / "twoarea" / "D.png").exists()
    assert (tmp_path / "run1" / "twoarea" / "D.png").read_bytes()[:4] == b"\x89PNG"
    md = (tmp_path / "run0" / "tables.md").read_text()
    assert md.startswith("# Performance indexes: twoarea\n") and "paper" not in md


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


BAD_CONTROLLERS = """
import numpy as np
from pnsmpc import ControlStep


class Bad:
    def __init__(self, network, make, at):
        self.u_max, self.make, self.at, self.k = network.u_max, make, at, 0

    def step(self, x, load):
        k, self.k = self.k, self.k + 1
        u = np.clip(np.asarray(load, float), -self.u_max, self.u_max)
        return self.make(u) if k == self.at else ControlStep(u, "optimal", 0.0, "hold")


def _raise(u):
    raise ZeroDivisionError("the user's controller divided by zero")


KINDS = {
    "beyond": (0, lambda u: ControlStep(np.r_[2.0, u[1:]], "optimal", 0.0, "x")),
    "inf": (10, lambda u: ControlStep(np.r_[u[:2], np.inf, u[3:]], "optimal", 0.0, "x")),
    "nan": (20, lambda u: ControlStep(np.r_[np.nan, u[1:]], "optimal", 0.0, "x")),
    "shape": (30, lambda u: ControlStep(u[:3], "optimal", 0.0, "x")),
    "array": (40, lambda u: u),
    "none": (45, lambda u: None),
    "status": (60, lambda u: ControlStep(u, "great", 0.0, "x")),
    "exception": (50, _raise),
}
for _name, (_at, _make) in KINDS.items():
    globals()[_name] = (lambda at, make: lambda network, model, options: Bad(network, make, at))(_at, _make)
"""

BAD_EXPECTED = {  # factory: (step, kind, fragment of the detail)
    "beyond": (0, "input_bound", "u[0] = 2 is beyond u_max = 0.5 of area 1"),
    "inf": (10, "non_finite", "u[2] = inf (area 3) is not finite"),
    "nan": (20, "non_finite", "u[0] = nan (area 1) is not finite"),
    "shape": (30, "shape", "u has shape (3,) but should be (4,)"),
    "array": (40, "not_a_control_step", "step() returned a ndarray, expected a pnsmpc.ControlStep"),
    "none": (45, "not_a_control_step", "step() returned a NoneType"),
    "status": (60, "unknown_status", "status 'great', expected one of optimal"),
    "exception": (50, "exception", "ZeroDivisionError: the user's controller divided by zero"),
}


def test_every_bad_step_of_a_user_controller_is_recorded_and_the_sweep_goes_on(tmp_path, capsys, monkeypatch):
    (tmp_path / "bad_steps.py").write_text(BAD_CONTROLLERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    rc, stdout, _ = run_main(["--scenario", "1", "--discretization", "D", "--mpc", "zero", "--out", str(out),
                              "--quiet", "--controller", "centralized"]
                             + [f"bad_steps:{name}" for name in BAD_EXPECTED], capsys)
    assert rc == 1
    recs = {r["controller"]: r for r in json.loads((out / "results.json").read_text())["experiments"]}
    assert recs["centralized"]["status"] == "ok" and recs["centralized"]["steps"] == 100
    rows = {r["controller"]: r for r in csv.DictReader((out / "results.csv").open())}
    md = (out / "tables.md").read_text()
    for name, (step, kind, detail) in BAD_EXPECTED.items():
        rec = recs[f"bad_steps:{name}"]
        assert rec["status"] == "failed" and rec["eta"] is None and rec["steps"] == step
        assert rec["failure"]["step"] == step and rec["failure"]["kind"] == kind and detail in rec["failure"]["detail"]
        assert ("ZeroDivisionError" in rec["failure"]["traceback"]) == (name == "exception")
        assert rec["reason"].startswith(f"the run stopped at step {step}: {kind}: ")
        assert rows[f"bad_steps:{name}"]["status"] == "failed"
        assert f"- scenario1/D_bad_steps.{name}_MPCzero: failed: the run stopped at step {step}" in md
        mat = load_mat(out / "scenario1" / f"D_bad_steps.{name}_MPCzero" / "dataSim.mat")  # the partial run, kept
        assert mat.failure.step == step and mat.failure.kind == kind and len(mat.status) == step
        assert np.all(np.isfinite(mat.u[:step])) and np.all(np.isnan(mat.u[step:]))
    assert (out / "scenario1" / "D.png").read_bytes()[:4] == b"\x89PNG"
    assert "bad_steps" not in stdout.split("Experiments not ok")[0]  # the console tables are centralized MPC's
    sys.modules.pop("bad_steps", None)


def test_a_bound_violated_beyond_the_tolerance_is_flagged_where_the_status_is(tmp_path, capsys, monkeypatch):
    (tmp_path / "hold_load.py").write_text(
        "import numpy as np\nfrom pnsmpc import ControlStep\nclass Hold:\n    def step(self, x, load):\n"
        "        return ControlStep(np.asarray(load, float).copy(), 'optimal', 0.0, 'hold')\n"
        "def factory(network, model, options):\n    return Hold()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    net = sweep.load_scenario("scenario1")
    hold = importlib.import_module("hold_load").Hold()
    peak = np.abs(simulate_closed_loop(net, hold).x[:, 0]).max()  # area 1's largest angle under this controller
    path = tmp_path / "tight.toml"  # the same run, with area 1's theta_max 4e-6 below that peak
    path.write_text(network_to_text(net).replace("theta_max = 0.1", f"theta_max = {float(peak) - 4e-6!r}", 1)
                    .replace('name = "scenario1"', 'name = "tight"'))
    out = tmp_path / "out"
    rc, _, _ = run_main(["--network", str(path), "--discretization", "D", "--mpc", "zero", "--controller",
                         "hold_load:factory", "--out", str(out), "--no-plots", "--quiet"], capsys)
    rec = json.loads((out / "results.json").read_text())["experiments"][0]
    assert rc == 1 and rec["status"] == "degraded" and rec["max_constraint_violation"] == pytest.approx(4e-6, rel=1e-6)
    assert rec["violation"].startswith("|dtheta| of area 1 exceeds theta_max = ") and " by 4e-06 at step " in \
        rec["violation"]
    assert rec["reason"] == f"constraint violated: {rec['violation']} (tolerance 1e-09)"
    row = next(ln for ln in (out / "tables.md").read_text().splitlines() if "hold_load:factory" in ln)
    escaped = rec["violation"].replace("|", "\\|")  # a "|" in a markdown cell
    assert row.endswith(f"| degraded: {escaped} | 1 |")  # status, then rank
    sys.modules.pop("hold_load", None)
