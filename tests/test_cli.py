"""The command lines as people type them: list flags, --help/--version, refusals before work,
overload notes, the output manifest, --controller, and the synthetic generator's --out."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import two_area_toml

from experiments import sweep
from pnsmpc import __version__

ROOT = Path(__file__).resolve().parents[1]

GOOD = {"name": "twoarea", "Tsim": 30, "H": 10.0, "R": 0.0625, "level": -0.1, "N": 15}


def net_file(tmp_path: Path, **changes) -> Path:
    values = GOOD | changes
    path = tmp_path / f"{values['name']}.toml"
    path.write_text(two_area_toml(**values))
    return path


def run(args: list[str], capsys) -> tuple[int, str, str]:
    try:
        rc = sweep.main(args)
    except SystemExit as exc:
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def specs_of(args: list[str]) -> list[str]:
    specs, _, _ = sweep.resolve(sweep.build_parser().parse_args(args))
    return [f"{s.key}@{s.controller}" for s in specs]


@pytest.mark.parametrize("flag, a, b", [
    ("--scenario", "1", "3"), ("--discretization", "Dss", "D"), ("--mpc", "zero", "full"),
])
def test_repeated_list_flags_add_up(flag, a, b, tmp_path):
    out = ["--out", str(tmp_path / "o")]
    repeated = specs_of([flag, a, flag, b] + out)
    assert repeated == specs_of([flag, a, b] + out)
    assert repeated != specs_of([flag, b] + out)  # the last flag alone is not what was asked


def test_repeated_network_flag_adds_up(tmp_path):
    a, b = net_file(tmp_path, name="neta"), net_file(tmp_path, name="netb")
    out = ["--out", str(tmp_path / "o"), "--mpc", "zero"]
    repeated = specs_of(["--network", str(a), "--network", str(b)] + out)
    assert repeated == specs_of(["--network", str(a), str(b)] + out)
    assert {k.split("/")[0] for k in repeated} == {"neta", "netb"}


def test_help_states_the_exit_codes_and_version_exists(capsys):
    rc, out, _ = run(["--help"], capsys)
    assert rc == 0
    codes = dict(re.findall(r"^  (\d+)\s+(.+)$", out.split("exit codes:")[1], flags=re.M))
    assert sorted(int(c) for c in codes) == [0, 1, 2, 130]
    assert codes["2"].startswith("bad usage or input")
    rc, out, _ = run(["--version"], capsys)
    assert rc == 0 and out.strip() == f"python -m experiments.sweep (pnsmpc {__version__})"


REFUSALS = [  # the values of the issue: (changes, field, what the message says)
    ({"Tsim": 1000000000}, "Tsim", "expected at most"),
    ({"N": 100000}, "mpc.N", "expected a horizon of at most"),
    ({"R": 1e-12}, "area[2].R", "not finite"),
    ({"H": 1e-300}, "area[2].H", "not finite"),
    ({"level": 1e308}, "load_step[2].level", "expected |level| <= 1e+06"),
]

_CAPPED = """
import contextlib, io, json, resource, runpy, sys
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
out = []
for module, args in json.loads(sys.argv[1]):
    err, std = io.StringIO(), io.StringIO()
    sys.argv = [module] + args
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)  # as python -m MODULE ARGS
            rc = 0
        except SystemExit as exc:
            rc = exc.code
    out.append([rc, std.getvalue(), err.getvalue()])
print(json.dumps(out))
"""


def _capped(jobs: list) -> list:
    """``python -m MODULE ARGS`` for each (module, args), in one child process limited to 4 GiB of address
    space (a regression that allocates what it should refuse fails there, it cannot swamp the machine); an
    uncaught exception would end the child with its traceback. Returns (exit code, stdout, stderr) each."""
    proc = subprocess.run([sys.executable, "-c", _CAPPED, json.dumps(jobs)], cwd=ROOT, capture_output=True,
                          text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def test_refusals_before_work_are_one_line_exit_2_in_a_real_process(tmp_path):
    cases = []
    for k, (changes, field, limit) in enumerate(REFUSALS):
        path = net_file(tmp_path, name=f"net{k}", **changes)
        cases.append((f"{path}: {field}: ", limit, tmp_path / f"out{k}", ["--network", str(path)]))
    cases.append(("--mpc best: ", "unknown MPC 'best'", tmp_path / "bad", ["--mpc", "best"]))
    jobs = [["experiments.sweep", args + ["--out", str(out)]] for _, _, out, args in cases]
    jobs.append(["experiments.montecarlo", ["--runs", "2", "--scenario", "4", "--out", str(tmp_path / "study")]])
    results = _capped(jobs)
    for (where, limit, out, _), (rc, stdout, stderr) in zip(cases, results):
        assert rc == 2 and stdout == ""
        lines = stderr.splitlines()
        assert len(lines) == 1 and "Traceback" not in stderr
        if where.startswith("--mpc"):
            assert lines[0] == "python -m experiments.sweep: error: unknown MPC 'best': expected one of full, diag, zero"
        else:
            assert lines[0].startswith(f"python -m experiments.sweep: error: {where}")
            assert limit in lines[0] and "found" in lines[0]
        assert not out.exists()
    rc, stdout, stderr = results[-1]
    assert rc == 2 and stdout == "" and stderr.count("\n") == 1
    assert stderr.startswith("python -m experiments.montecarlo: error: --scenario: expected some of 1 2 3")
    assert not (tmp_path / "study").exists()


def test_overload_is_stated_up_front_and_still_runs(tmp_path, capsys):
    path = net_file(tmp_path, level=-0.9)  # |level| > area 7's u_max = 0.65
    out = tmp_path / "out"
    rc, _, err = run(["--network", str(path), "--mpc", "zero", "--discretization", "D", "--out", str(out),
                      "--no-plots"], capsys)
    lines = err.splitlines()
    assert lines[0] == ("python -m experiments.sweep: note: twoarea: load_step[2].level = -0.9 in area 7 "
                        "exceeds area[2].u_max = 0.65: from sample 12 on the load cannot be balanced "
                        "(steps 'infeasible_load', soft re-solve)")
    assert lines[1].startswith("[ 1/1] twoarea/D_MPCzero")
    rec = json.loads((out / "results.json").read_text())["experiments"][0]
    assert rec["status_counts"] == {"infeasible_load": 18, "optimal": 12}
    assert rc == 1


def test_manifest_replaces_the_earlier_sweeps_files_only(tmp_path, capsys):
    path = net_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "twoarea").mkdir()
    (out / "twoarea" / "sketch.png").write_bytes(b"mine")
    args = ["--network", str(path), "--discretization", "D", "--out", str(out)]
    assert run(args + ["--mpc", "full", "zero"], capsys)[0] == 0
    assert (out / "twoarea" / "D_MPCfull" / "dataSim.mat").is_file()
    assert run(args + ["--mpc", "zero", "--no-plots"], capsys)[0] == 0
    listed = json.loads((out / "manifest.json").read_text())["files"]
    present = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    foreign = ["notes.txt", "twoarea/sketch.png"]
    assert listed == ["results.csv", "results.json", "tables.md", "twoarea/D_MPCzero/dataSim.mat"]
    assert present == sorted(listed + foreign + ["manifest.json"])
    assert not (out / "twoarea" / "D_MPCfull").exists()  # emptied folder removed too


def test_foreign_manifest_removes_nothing(tmp_path, capsys):
    path = net_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / "manifest.json").write_text(json.dumps({"files": ["keep.txt"]}))
    rc, _, err = run(["--network", str(path), "--discretization", "D", "--mpc", "zero", "--out", str(out),
                      "--no-plots", "--quiet"], capsys)
    assert rc == 0 and (out / "keep.txt").read_text() == "mine"
    assert err.splitlines() == [f"python -m experiments.sweep: note: {out / 'manifest.json'}: ignored, not a "
                                "manifest of experiments.sweep; no old file removed"]


def _write_hold_controller(path) -> None:
    """A user controller module: ``factory`` returns a controller that holds u = the load."""
    path.write_text(
        "import numpy as np\nfrom pnsmpc import ControlStep\n"
        "class Hold:\n    def step(self, x, load):\n"
        "        return ControlStep(np.asarray(load, float).copy(), 'optimal', 0.0, 'hold')\n"
        "def factory(network, model, options):\n    return Hold()\n")


def test_controller_flag(tmp_path, capsys, monkeypatch):
    path = net_file(tmp_path)
    rc, _, err = run(["--network", str(path), "--controller", "no_such_mod_q:f", "--out", str(tmp_path / "o")],
                     capsys)
    assert rc == 2 and err.count("\n") == 1 and "cannot import module 'no_such_mod_q'" in err
    _write_hold_controller(tmp_path / "hold_ctrl.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    rc, _, _ = run(["--network", str(path), "--controller", "hold_ctrl:factory", "--controller", "centralized",
                    "--mpc", "zero", "--discretization", "D", "--out", str(out), "--no-plots", "--quiet"], capsys)
    assert rc == 0
    recs = json.loads((out / "results.json").read_text())["experiments"]
    assert [r["controller"] for r in recs] == ["hold_ctrl:factory", "centralized"]
    assert (out / "twoarea" / "D_hold_ctrl.factory_MPCzero" / "dataSim.mat").is_file()
    assert (out / "twoarea" / "D_MPCzero" / "dataSim.mat").is_file()
    assert recs[0]["eta"] != recs[1]["eta"]
    sys.modules.pop("hold_ctrl", None)


def test_synthetic_unwritable_out_exits_2_without_traceback(tmp_path, capsys):
    from pnsmpc.network import synthetic

    (tmp_path / "plain").write_text("a file, not a folder")
    target = tmp_path / "plain" / "net.toml"
    assert synthetic.main(["6", "--out", str(target)]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err == f"python -m pnsmpc.network.synthetic: error: cannot write {target}: Not a directory\n"


@pytest.mark.parametrize("mpc_flags", [[], ["--mpc", "full", "diag", "zero"]])
def test_unsupported_combinations_are_skipped_and_stated_the_same_either_way(mpc_flags, tmp_path):
    specs, _, skipped = sweep.resolve(sweep.build_parser().parse_args(
        ["--scenario", "1", "--controller", "admm", "pnp-dempc", "centralized", "--out", str(tmp_path)] + mpc_flags))
    assert [s.key.split("/")[1] for s in specs] == [
        "Dss_admm_MPCdiag", "Dss_admm_MPCzero", "Dss_pnp-dempc_MPCdiag",
        "D_MPCfull", "D_MPCdiag", "D_MPCzero", "Dss_MPCfull", "Dss_MPCdiag", "Dss_MPCzero"]
    assert skipped == [
        "--controller admm: skipped D (a distributed controller runs on the Dss partition)",
        "--controller admm: skipped MPCfull (it supports MPCdiag, MPCzero)",
        "--controller pnp-dempc: skipped D (a distributed controller runs on the Dss partition)",
        "--controller pnp-dempc: skipped MPCfull, MPCzero (it supports MPCdiag)"]


def test_nothing_to_run_is_a_usage_error(tmp_path, capsys):
    rc, _, err = run(["--scenario", "1", "--controller", "pnp-dempc", "--mpc", "zero", "--out", str(tmp_path / "o")],
                     capsys)
    assert rc == 2 and err.count("\n") == 1
    assert "nothing to run: --controller pnp-dempc: skipped D" in err and "skipped MPCzero (it supports MPCdiag)" in err
    assert not (tmp_path / "o").exists()


def test_notes_of_the_network_are_stated_up_front_and_it_still_runs(tmp_path, capsys):
    path = net_file(tmp_path)
    path.write_text(path.read_text().replace("u_max = 0.5", "u_max = 0.5\ntheta_max = 5.7", 1))
    out = tmp_path / "out"
    rc, _, err = run(["--network", str(path), "--mpc", "zero", "--discretization", "D", "--out", str(out),
                      "--no-plots", "--quiet"], capsys)
    assert rc == 0 and err.splitlines() == [
        "python -m experiments.sweep: note: twoarea: area[1].theta_max = 5.7 rad is above the plausible range "
        "(0, 0.785] rad of the linear model (the benchmark's is 0.1 rad; 5.7 degrees would be 0.0995 rad)"]


def _write_slow_controller(path) -> None:
    path.write_text(
        "import time\nimport numpy as np\nfrom pnsmpc import ControlStep\n"
        "class Slow:\n    def step(self, x, load):\n        time.sleep(0.02)\n"
        "        return ControlStep(np.asarray(load, float).copy(), 'optimal', 0.0, 'hold')\n"
        "def factory(network, model, options):\n    time.sleep(0.3)\n    return Slow()\n")


def test_a_long_build_and_closed_loop_show_their_progress(tmp_path, capsys, monkeypatch):
    from experiments import progress

    monkeypatch.setattr(progress, "DELAY", 0.05)
    _write_slow_controller(tmp_path / "slow_ctrl.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    args = ["--network", str(net_file(tmp_path)), "--controller", "slow_ctrl:factory", "--mpc", "zero",
            "--discretization", "D", "--out", str(tmp_path / "out"), "--no-plots"]
    rc, _, err = run(args, capsys)
    assert rc == 0 and "twoarea/D_slow_ctrl.factory_MPCzero: simulating" in err and "sample" in err
    assert "\rtwoarea/D_slow_ctrl.factory_MPCzero: building: done in " in err  # a build of 0.3 s > DELAY
    rc, _, err = run(args + ["--quiet"], capsys)
    assert rc == 0 and err == ""
    sys.modules.pop("slow_ctrl", None)


def test_long_step_progress_on_stderr_and_quiet_silences_it(capsys, monkeypatch):
    import time

    from experiments import progress

    monkeypatch.setattr(progress, "DELAY", 0.1)
    with progress.elapsed("scenario9/D_MPCdiag: building (terminal design)", interval=0.05):
        time.sleep(0.4)
    err = capsys.readouterr().err
    assert re.search(r"\rscenario9/D_MPCdiag: building \(terminal design\): done in \d+\.\d s\n$", err)
    with progress.elapsed("quick", interval=5.0):
        time.sleep(0.02)  # shorter than the delay: nothing shown
    with progress.elapsed("silenced", enabled=False, interval=0.05):
        time.sleep(0.4)
    assert capsys.readouterr().err == ""


def test_quiet_sweep_passes_progress_off(tmp_path):
    path = net_file(tmp_path)
    loud = sweep.resolve(sweep.build_parser().parse_args(["--network", str(path), "--out", str(tmp_path / "o")]))
    quiet = sweep.resolve(sweep.build_parser().parse_args(["--network", str(path), "--out", str(tmp_path / "o"),
                                                           "--quiet"]))
    assert all(s.progress for s in loud[0]) and not any(s.progress for s in quiet[0])


def test_write_error_names_the_users_file(tmp_path, capsys):
    path = net_file(tmp_path)
    out = tmp_path / "out"
    (out / "twoarea" / "D_MPCzero" / "dataSim.mat").mkdir(parents=True)  # a folder where the file goes
    rc, _, err = run(["--network", str(path), "--discretization", "D", "--mpc", "zero", "--out", str(out),
                      "--no-plots", "--quiet"], capsys)
    assert rc == 2
    assert err == (f"python -m experiments.sweep: error: cannot write {out / 'twoarea' / 'D_MPCzero' / 'dataSim.mat'}"
                   ": Is a directory\n")


def test_user_controller_without_spec_is_labelled_by_its_name(tmp_path, capsys, monkeypatch):
    from pnsmpc import load_mat

    path = net_file(tmp_path)
    _write_hold_controller(tmp_path / "hold_ctrl2.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    rc, _, _ = run(["--network", str(path), "--controller", "hold_ctrl2:factory", "--mpc", "zero",
                    "--discretization", "D", "--out", str(out), "--no-plots", "--quiet"], capsys)
    assert rc == 0
    res = load_mat(out / "twoarea" / "D_hold_ctrl2.factory_MPCzero" / "dataSim.mat")
    assert res.controller == "hold_ctrl2:factory MPCzero"
    sys.modules.pop("hold_ctrl2", None)
