"""Monte Carlo studies (experiments.montecarlo): draws, the plant/noise keywords of the closed
loop, Dask vs serial bit for bit, resume, failed runs recorded, bad arguments.

Every study here runs with single-threaded BLAS, as Dask's workers and ``python -m
experiments.montecarlo`` do (see experiments/montecarlo/__main__.py): in this process through
``threadpoolctl``, since a multi-threaded BLAS changes the last bits of a result, which is
exactly what the bit-for-bit test must not hide.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from experiments.montecarlo.cli import main as mc_main
from experiments.montecarlo.draws import AREA_PARAMETERS, STEP_TIMES, draw_run, run_networks
from experiments.montecarlo.execution import run_study
from experiments.montecarlo.store import RUNS_FILE, StudyFolderError, read_rows
from experiments.montecarlo.summary import summarize
from experiments.montecarlo.task import TIMING_COLUMNS, StudyConfig, _cached_controller, run_controller
from pnsmpc import load_scenario, make_controller, simulate_closed_loop
from pnsmpc.control.protocol import ControlStep
from pnsmpc.errors import NetworkError

ROOT = Path(__file__).resolve().parents[1]


def _main(capsys, *args: str) -> tuple[int, str, str]:
    """``python -m experiments.montecarlo ARGS`` in this process, with one BLAS thread."""
    with threadpool_limits(limits=1):
        rc = mc_main(list(args))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _exact(rows: list[dict], skip: tuple[str, ...] = ()) -> list[dict]:
    """Rows for an exact comparison (NaN as "nan"), without the columns ``skip``."""
    return [{k: "nan" if isinstance(v, float) and np.isnan(v) else v for k, v in r.items() if k not in skip}
            for r in rows]


def _numbers(rows: list[dict]) -> list[dict]:
    """Rows without the timing columns, the only ones that change between executions."""
    return _exact(rows, TIMING_COLUMNS)


# ------------------------------------------------------------------ draws
def test_draws_depend_only_on_seed_scenario_and_run():
    net = load_scenario(2)
    a = draw_run(net, 7, 2, 3, mismatch=0.2, load_max=0.22, noise=0.01)
    draw_run(net, 7, 2, 4, mismatch=0.2, load_max=0.22, noise=0.01)  # other draws in between change nothing
    b = draw_run(net, 7, 2, 3, mismatch=0.2, load_max=0.22, noise=0.01)
    assert a.load_steps == b.load_steps
    assert np.array_equal(a.area_factors, b.area_factors) and np.array_equal(a.noise, b.noise)
    for other in ((8, 2, 3), (7, 1, 3), (7, 2, 4)):
        c = draw_run(net, *other, mismatch=0.2, load_max=0.22, noise=0.01)
        assert not np.array_equal(a.area_factors, c.area_factors)
    # the same variates whatever F, the load range or the noise: only their scale changes
    d = draw_run(net, 7, 2, 3, mismatch=0.1, load_max=0.11, noise=0.0)
    assert np.allclose(d.area_factors - 1, (a.area_factors - 1) / 2, rtol=0, atol=1e-15)
    assert [(s.time, s.area) for s in d.load_steps] == [(s.time, s.area) for s in a.load_steps]
    assert np.allclose([s.level for s in d.load_steps], [s.level / 2 for s in a.load_steps], rtol=0, atol=1e-15)
    assert d.noise is None
    # ranges
    assert a.area_factors.shape == (5, len(AREA_PARAMETERS)) and a.tie_factors.shape == (5,)
    assert np.all(np.abs(a.area_factors - 1) <= 0.2) and np.all(np.abs(a.tie_factors - 1) <= 0.2)
    assert len(a.load_steps) <= 10 and len({(s.time, s.area) for s in a.load_steps}) == len(a.load_steps)
    assert all(STEP_TIMES[0] <= s.time <= STEP_TIMES[1] and abs(s.level) <= 0.22 and s.area in net.area_ids
               for s in a.load_steps)


def test_draws_at_one_sample_and_area_keep_the_later_level():
    net = load_scenario(1)
    dropped = 0
    for r in range(40):  # each run's network is valid (one step per sample and area), with every draw's profile
        d = draw_run(net, 3, 1, r, mismatch=0.1, load_max=0.28)
        rng = np.random.default_rng(np.random.SeedSequence([3, 1, r]))  # the documented draws, again
        rng.uniform(size=(4, 5)), rng.uniform(size=3)
        count = int(rng.integers(4, 8, endpoint=True))
        times, areas = rng.integers(5, 40, size=count, endpoint=True), rng.integers(0, 4, size=count)
        levels = 0.28 * rng.uniform(-1.0, 1.0, size=count)
        profile = np.zeros((net.Tsim, 4))
        for t, a, v in sorted(zip(times, areas, levels), key=lambda x: x[0]):  # stable: later draws win
            profile[t:, a] = v
        np.testing.assert_array_equal(run_networks(net, d)[0].load_profile(), profile)
        dropped += count - len(d.load_steps)
    assert dropped > 0  # some draws repeated a (time, area)


def test_run_networks_scale_the_plant_only():
    net = load_scenario(1)
    draw = draw_run(net, 1, 1, 0, mismatch=0.3, load_max=0.28)
    run_net, plant = run_networks(net, draw)
    assert run_net.areas == net.areas and run_net.ties == net.ties and run_net.load_steps == draw.load_steps
    assert plant.load_steps == draw.load_steps
    for k, (a, p) in enumerate(zip(net.areas, plant.areas)):
        for j, name in enumerate(AREA_PARAMETERS):
            assert getattr(p, name) == getattr(a, name) * draw.area_factors[k, j]
        assert (p.u_max, p.theta_max, p.id) == (a.u_max, a.theta_max, a.id)
    assert [t.P for t in plant.ties] == [t.P * f for t, f in zip(net.ties, draw.tie_factors)]


# ------------------------------------------------------------------ closed-loop keywords
class _Recorder:
    """Wraps a controller and records the x each step was given."""

    def __init__(self, inner):
        self.inner, self.seen = inner, []

    def step(self, x, load):
        self.seen.append(np.array(x))
        return self.inner.step(x, load)


def test_closed_loop_plant_network_and_measurement_noise():
    net = load_scenario(1)
    draw = draw_run(net, 0, 1, 5, mismatch=0.25, load_max=0.28, noise=1e-3)
    run_net, plant = run_networks(net, draw)
    ctrl = make_controller(run_net, "Dss", "zero")
    nominal = simulate_closed_loop(run_net, ctrl)
    ctrl.reset()
    same = simulate_closed_loop(run_net, ctrl, plant_network=run_net)
    assert np.array_equal(nominal.x, same.x) and nominal.eta == same.eta
    ctrl.reset()
    rec = _Recorder(ctrl)
    res = simulate_closed_loop(run_net, rec, model=ctrl.spec.model, plant_network=plant,
                               measurement_noise=draw.noise)
    assert np.array_equal(np.array(rec.seen), res.x[:-1] + draw.noise)  # the controller saw x + noise
    assert np.abs(res.x - nominal.x).max() > 1e-4                        # another plant was simulated
    expected_phi = sum(np.abs(P * (res.x[:-1, 4 * i] - res.x[:-1, 4 * j])).sum()
                       for i, j, P in plant.tie_indices()) / net.Tsim
    assert res.phi == pytest.approx(expected_phi, rel=1e-12)             # Phi with the plant's P_ij
    assert np.array_equal(res.setup["Ac"], pnsmpc_continuous_A(plant))
    with pytest.raises(NetworkError, match="plant_network"):
        simulate_closed_loop(run_net, ctrl, plant_network=load_scenario(2))
    with pytest.raises(NetworkError, match="measurement_noise"):
        simulate_closed_loop(run_net, ctrl, measurement_noise=np.zeros((3, 16)))


def pnsmpc_continuous_A(network):
    from pnsmpc import continuous_model

    return continuous_model(network).A


def test_reused_controller_gives_the_numbers_of_a_fresh_one():
    config = StudyConfig(scenarios=(2,), controllers=("centralized",), runs=6, mismatch=(0.3,), seed=11)
    reused = [run_controller(config, 2, r, "centralized", "zero", 0.3)[0] for r in range(6)]
    for r in (5, 2):
        _cached_controller.cache_clear()
        fresh = run_controller(config, 2, r, "centralized", "zero", 0.3)[0]
        assert _numbers([fresh]) == _numbers([reused[r]])


# ------------------------------------------------------------------ studies
STUDY = ["--runs", "4", "--scenario", "1", "3", "--controller", "centralized", "--mpc", "zero",
         "--mismatch", "0.3", "--seed", "5", "--noise", "1e-4", "--quiet"]


class _DiesOnce:
    """A test controller (u = uO clipped) whose first step anywhere kills its process (once per marker file)."""

    def __init__(self, network):
        self.u_max = network.u_max

    def step(self, x, load):
        marker = Path(os.environ["PNSMPC_TEST_DIE_MARKER"])
        if not marker.exists():
            marker.write_text(str(os.getpid()))
            os._exit(17)  # the worker process dies mid-run
        return ControlStep(u=np.clip(load, -self.u_max, self.u_max), status="optimal", solve_time=0.0, path="eq")


def dies_once_factory(network, model, options):
    """``test_montecarlo:dies_once_factory`` for make_controller."""
    return _DiesOnce(network)


def test_dask_local_cluster_equals_serial_bit_for_bit_even_when_a_worker_dies(tmp_path, monkeypatch, capsys):
    marker = tmp_path / "died"
    monkeypatch.setenv("PNSMPC_TEST_DIE_MARKER", str(marker))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), str(ROOT / "tests")]))  # for the workers
    marker.write_text("serial run: nobody dies")
    study = STUDY[:7] + ["test_montecarlo:dies_once_factory"] + STUDY[7:]
    assert _main(capsys, *study, "--workers", "0", "--no-plots", "--out", str(tmp_path / "serial"))[0] == 0
    marker.unlink()
    assert _main(capsys, *study, "--workers", "1", "--chunk", "2", "--no-plots", "--out", str(tmp_path / "dask"))[0] == 0
    assert marker.read_text() != str(os.getpid())  # a worker process died (and its chunk was run again)
    serial, dask = read_rows(tmp_path / "serial" / RUNS_FILE), read_rows(tmp_path / "dask" / RUNS_FILE)
    assert len(serial) == 16
    assert [(r["scenario"], r["run"], r["controller"]) for r in serial][:2] == [
        (1, 0, "centralized"), (1, 0, "test_montecarlo:dies_once_factory")]
    assert _numbers(serial) == _numbers(dask)
    assert len({r["eta"] for r in serial if r["controller"] == "centralized"}) == 8  # the runs really differ
    a = json.loads((tmp_path / "serial" / "summary.json").read_text())
    b = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert a["groups"] == b["groups"]
    assert all(w["replay_matches"] for w in b["worst"])
    worst = b["worst"][0]
    rc, out, _ = _main(capsys, "replay", "--out", str(tmp_path / "dask"), "--scenario", str(worst["scenario"]),
                       "--run", str(worst["run"]), "--controller", "centralized")
    assert rc == 0 and "equal to runs.csv bit for bit" in out


def test_resume_after_interrupted_study_gives_the_same_table(tmp_path):
    config = StudyConfig(scenarios=(1,), controllers=("centralized", "test_montecarlo:equilibrium_factory"),
                         runs=6, mismatch=(0.1, 0.2), seed=2, load_max=0.2)  # loads <= 0.2: no run errs
    whole = run_study(config, tmp_path / "whole", workers=0, chunk=3, quiet=True)
    assert not any(r["status"] == "error" for r in whole.rows)
    assert len(whole.rows) == 6 * 2 * 2
    by_level = {(r["run"], r["F"]): r["mismatch"] for r in whole.rows}
    assert all(abs(by_level[(r, 0.2)] - 2 * by_level[(r, 0.1)]) < 1e-15 for r in range(6))  # same variates
    cut = tmp_path / "cut"
    run_study(config, cut, workers=0, chunk=3, quiet=True)
    lines = (cut / RUNS_FILE).read_text().splitlines(keepends=True)
    # killed: the 4 rows of each of runs 0-4 written, run 5 has one of its four rows, then a torn line
    kept = lines[: 1 + 4 * 5 + 1]
    (cut / RUNS_FILE).write_text("".join(kept) + lines[22][: len(lines[22]) // 2])
    before = read_rows(cut / RUNS_FILE)[:20]
    resumed = run_study(config, cut, workers=0, chunk=3, quiet=True)
    assert (resumed.runs_skipped, resumed.runs_done) == (5, 1)
    assert _numbers(resumed.rows) == _numbers(whole.rows)
    assert _exact(resumed.rows[:20]) == _exact(before)  # the rows already written were kept, not recomputed
    other = dataclasses.replace(config, seed=3)
    text = (cut / RUNS_FILE).read_text()
    with pytest.raises(StudyFolderError, match="seed: stored 2, given 3"):
        run_study(other, cut, workers=0, quiet=True)
    assert (cut / RUNS_FILE).read_text() == text


class _Equilibrium:
    """A test controller: u = uO clipped (status optimal); ArithmeticError on loads above 0.25."""

    def __init__(self, network):
        self.u_max = network.u_max

    def step(self, x, load):
        if np.abs(load).max() > 0.25:
            raise ArithmeticError(f"load {np.abs(load).max():.3f} above 0.25")
        return ControlStep(u=np.clip(load, -self.u_max, self.u_max), status="optimal", solve_time=0.0, path="eq")


def equilibrium_factory(network, model, options):
    """``test_montecarlo:equilibrium_factory`` for make_controller."""
    return _Equilibrium(network)


def test_failed_runs_are_recorded_and_the_study_goes_on(tmp_path):
    # loads up to 0.7 > u_max (0.5 in area 1): some steps of P^N are infeasible
    config = StudyConfig(scenarios=(1,), controllers=("centralized", "test_montecarlo:equilibrium_factory"),
                         runs=8, mismatch=(0.2,), seed=4, load_max=0.7)
    rows = run_study(config, tmp_path, workers=0, quiet=True).rows
    assert len(rows) == 16
    central = [r for r in rows if r["controller"] == "centralized"]
    bad = [r for r in central if r["status"] != "optimal"]
    assert bad and len(bad) < len(central)
    assert all(r["steps_optimal"] < r["steps"] == 100 and r["status"] in ("infeasible_load", "infeasible")
               and "infeasible" in r["reason"] and np.isfinite(r["eta"]) for r in bad)
    errors = [r for r in rows if r["status"] == "error"]
    assert errors and all(r["controller"] != "centralized" and r["reason"].startswith("ArithmeticError: load")
                          and np.isnan(r["eta"]) for r in errors)
    assert len(errors) < 8  # runs after a failed one still ran


@pytest.mark.parametrize("args, message", [
    (["--runs", "0"], "--runs: expected an integer >= 1, found 0"),
    (["--mismatch", "0.1", "1.5"], "--mismatch: expected numbers in [0, 1), found 1.5"),
    (["--scenario", "4"], "--scenario: expected some of 1 2 3 (or scenario1, scenario2, scenario3) or pnp, found 4"),
    (["--controller", "nosuch"], "--controller nosuch --mpc zero: controller: expected 'centralized'"),
    (["--scheduler", "/nonexistent/scheduler.json"], "--scheduler: expected an address"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler tcp://127.0.0.1:1: cannot connect to tcp://127.0.0.1:1"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with argument"),
    (["--noise", "nan"], "--noise: expected a number >= 0, found nan"),
    (["--network", "/nonexistent/net.toml"], "/nonexistent/net.toml: cannot read the file"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, message, capsys, monkeypatch):
    import distributed

    monkeypatch.setattr(distributed, "Client", None)  # refused before Dask is asked to connect
    base = {"--runs": "2", "--scenario": "1", "--mismatch": "0.1"}
    for k in range(0, len(args), 2):
        base.pop(args[k], None)
    argv = [x for kv in base.items() for x in kv] + args + ["--out", str(tmp_path / "study")]
    try:
        rc, _, err = _main(capsys, *argv)
    except SystemExit as exc:  # argparse's own errors
        rc, err = exc.code, capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err and message in err
    assert not (tmp_path / "study").exists()


def test_resume_with_other_arguments_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "study"
    assert _main(capsys, "--runs", "2", "--scenario", "1", "--workers", "0", "--no-plots", "--quiet",
                 "--out", str(out))[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    for args, message in ((["--mismatch", "0.3"], "mismatch: stored [0.1], given [0.3]"),
                          (["--runs", "1"], "--runs: expected at least the 2 runs of the study")):
        argv = {"--runs": "2", "--scenario": "1", "--workers": "0", "--out": str(out)} | dict(zip(args[::2], args[1::2]))
        rc, _, err = _main(capsys, *[x for kv in argv.items() for x in kv])
        assert rc == 2 and err.count("\n") == 1 and message in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


# ------------------------------------------------------------------ failures, state, scenarios, extension
class _FailsAfterFirstBuild:
    """Marker-controlled factory: builds once (the up-front check), then raises as a worker that
    cannot import the module would, until the marker file says it can."""

    builds = 0


def flaky_factory(network, model, options):
    """``test_montecarlo:flaky_factory``: fails unless PNSMPC_TEST_IMPORTABLE names an existing file."""
    _FailsAfterFirstBuild.builds += 1
    if _FailsAfterFirstBuild.builds > 1 and not Path(os.environ["PNSMPC_TEST_IMPORTABLE"]).exists():
        raise ModuleNotFoundError("No module named 'my_agc' (test)")
    return _Equilibrium(network)


def test_a_study_whose_runs_err_counts_them_exits_1_and_a_resume_retries_them(tmp_path, monkeypatch, capsys):
    flag = tmp_path / "importable"
    monkeypatch.setenv("PNSMPC_TEST_IMPORTABLE", str(flag))
    monkeypatch.setattr(_FailsAfterFirstBuild, "builds", 0)
    out = tmp_path / "study"
    args = ["--runs", "3", "--scenario", "1", "--controller", "test_montecarlo:flaky_factory", "--load-max", "0.2",
            "--workers", "0", "--no-plots", "--out", str(out)]
    rc, stdout, err = _main(capsys, *args)
    assert rc == 1 and "3 of 3 runs ended in an error" in err
    rows = read_rows(out / RUNS_FILE)
    assert [r["status"] for r in rows] == ["error"] * 3
    assert all(r["reason"] == "ModuleNotFoundError: No module named 'my_agc' (test)" for r in rows)
    group = json.loads((out / "summary.json").read_text())["groups"][0]
    assert (group["runs"], group["errors"], group["share_non_optimal"], group["share_violation"]) == (3, 3, None, None)
    row = next(ln for ln in (out / "summary.md").read_text().splitlines() if ln.startswith("| test_montecarlo"))
    assert row.startswith("| test_montecarlo:flaky_factory MPCzero | 0.1 | 3 | 3 | - |") and "| - | - |" in row
    flag.write_text("the module imports now")
    rc, _, err = _main(capsys, *args)
    rows = read_rows(out / RUNS_FILE)
    assert rc == 0 and "ended in an error" not in err
    assert [r["status"] for r in rows] == ["optimal"] * 3  # the three runs, retried


class _InfAtStep10(_Equilibrium):
    def __init__(self, network):
        super().__init__(network)
        self.k = 0

    def step(self, x, load):
        self.k += 1
        step = super().step(x, load)
        return step if self.k != 11 else ControlStep(np.r_[np.inf, step.u[1:]], "optimal", 0.0, "eq")


def inf_factory(network, model, options):
    """``test_montecarlo:inf_factory``: +inf in area 1 at step 10."""
    return _InfAtStep10(network)


def test_a_non_finite_input_is_an_error_row_and_the_summary_says_so(tmp_path):
    config = StudyConfig(scenarios=(1,), controllers=("centralized", "test_montecarlo:inf_factory"), runs=3,
                         mismatch=(0.1,), seed=1)
    with threadpool_limits(limits=1):
        rows = run_study(config, tmp_path, workers=0, quiet=True).rows
    bad = [r for r in rows if r["controller"] == "test_montecarlo:inf_factory"]
    assert [r["status"] for r in bad] == ["error"] * 3 and all(np.isnan(r["eta"]) for r in bad)
    assert all(r["reason"] == "u[0] = inf (area 1) is not finite (step 10, non_finite)" and r["steps"] == 10
               for r in bad)
    summary = summarize(config, rows, tmp_path)
    group = next(g for g in summary["groups"] if g["controller"] == "test_montecarlo:inf_factory")
    assert group["errors"] == 3 and group["eta"]["mean"] is None and group["eta_vs_centralized"]["pairs"] == 0


class _Stateful(_Equilibrium):
    """A user controller with memory and no reset(): u = clip(load) + 1e-3 (steps it has taken, mod 7)."""

    def __init__(self, network):
        super().__init__(network)
        self.taken = 0

    def step(self, x, load):
        step = super().step(x, load)
        self.taken += 1
        return ControlStep(np.clip(step.u + 1e-3 * (self.taken % 7), -self.u_max, self.u_max), "optimal", 0.0, "eq")


def stateful_factory(network, model, options):
    """``test_montecarlo:stateful_factory``."""
    return _Stateful(network)


def test_a_stateful_user_controller_gives_each_runs_numbers_whatever_ran_before(tmp_path):
    config = StudyConfig(scenarios=(2,), controllers=("test_montecarlo:stateful_factory",), runs=4,
                         mismatch=(0.2,), seed=9)
    with threadpool_limits(limits=1):
        table = run_study(config, tmp_path, workers=0, chunk=4, quiet=True).rows  # runs 0..3 in one process, in order
        alone = [run_controller(config, 2, r, "test_montecarlo:stateful_factory", "zero", 0.2)[0] for r in (3, 1)]
    assert _numbers([table[3], table[1]]) == _numbers(alone)
    assert len({r["eta"] for r in table}) == 4


def test_studies_of_named_scenarios_and_network_files_replay_bit_for_bit(tmp_path, capsys):
    from conftest import two_area_toml

    net = tmp_path / "two.toml"
    net.write_text(two_area_toml(name="twoarea", Tsim=60))
    out = tmp_path / "study"
    rc, _, _ = _main(capsys, "--runs", "1", "--scenario", "scenario1", "pnp", "--network", str(net), "--controller",
                     "centralized", "test_montecarlo:equilibrium_factory", "--load-max", "0.2", "--workers", "0",
                     "--quiet", "--out", str(out))
    assert rc == 0
    for png in ("distributions.png", "eta_vs_mismatch.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    rows = read_rows(out / RUNS_FILE)
    assert [(r["scenario"], r["run"], r["controller"]) for r in rows] == [
        (s, 0, c) for s in (1, "pnp", "twoarea") for c in ("centralized", "test_montecarlo:equilibrium_factory")]
    assert all(r["status"] == "optimal" and r["steps"] == {1: 100, "pnp": 150, "twoarea": 60}[r["scenario"]]
               for r in rows)
    md = (out / "summary.md").read_text()
    assert "## scenario1\n" in md and "## pnp\n" in md and "## twoarea\n" in md
    assert json.loads((out / "study.json").read_text())["config"]["networks"][0][0] == "twoarea"
    net.write_text("this file changed after the study: the study keeps its own copy")
    for scenario in ("pnp", "twoarea"):
        rc, stdout, _ = _main(capsys, "replay", "--out", str(out), "--scenario", scenario, "--run", "0",
                              "--controller", "centralized")
        assert rc == 0 and "equal to runs.csv bit for bit" in stdout


def test_more_runs_extend_a_finished_study(tmp_path):
    config = StudyConfig(scenarios=(1,), controllers=("test_montecarlo:equilibrium_factory",), runs=3,
                         mismatch=(0.1,), seed=3, load_max=0.2)
    with threadpool_limits(limits=1):
        run_study(config, tmp_path / "study", workers=0, quiet=True)
        more = run_study(dataclasses.replace(config, runs=5), tmp_path / "study", workers=0, quiet=True)
        whole = run_study(dataclasses.replace(config, runs=5), tmp_path / "whole", workers=0, quiet=True)
    assert (more.runs_skipped, more.runs_done) == (3, 2)
    assert _numbers(more.rows) == _numbers(whole.rows)
    assert json.loads((tmp_path / "study" / "study.json").read_text())["config"]["runs"] == 5
