"""The distributed controllers and a user's factory through ``python -m experiments.sweep``."""

from __future__ import annotations

import json

import pytest

from experiments import sweep
from pnsmpc import factory
from pnsmpc.distributed.admm import AdmmMpc


class _WithoutSpec:
    """A user's controller need not carry a spec: ADMM behind an object that has only ``step``."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def step(self, x, load):
        return self.inner.step(x, load)


def user_admm(network, model, options):
    """A user's factory (loaded by the sweep as ``test_distributed_sweep:user_admm``)."""
    return _WithoutSpec(AdmmMpc(network, model))


def _run(args, capsys):
    try:
        rc = sweep.main(args)
    except SystemExit as exc:
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.err


def _table_rows(text: str, scenario: str) -> dict[str, list[str]]:
    """Rows of the ranking table of ``scenario`` keyed by controller."""
    lines = text.split(f"### {scenario}\n", 1)[1].lstrip("\n").split("\n\n", 1)[0].splitlines()
    rows = [line.strip("|").split(" | ") for line in lines[2:]]
    return {r[2].strip(): [c.strip() for c in r] for r in rows}


def test_user_factory_and_admm_through_the_sweep(tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _run(["--scenario", "1", "--discretization", "Dss", "--mpc", "zero", "--controller", "centralized",
                    "admm", "test_distributed_sweep:user_admm", "--out", str(out), "--no-plots", "--quiet"], capsys)
    assert rc == 0, err
    recs = {r["controller"]: r for r in json.loads((out / "results.json").read_text())["experiments"]}
    assert set(recs) == {"centralized", "admm", "test_distributed_sweep:user_admm"}
    admm, user, cent = recs["admm"], recs["test_distributed_sweep:user_admm"], recs["centralized"]
    assert user["eta"] == admm["eta"] and user["phi"] == admm["phi"]  # the same controller, deterministic
    assert user["iterations_mean"] == admm["iterations_mean"] and admm["iterations_mean"] >= 1
    assert admm["floats_per_step"] > 0 and cent["floats_per_step"] is None
    assert admm["max_constraint_violation"] == 0.0 and admm["design_info"] == "neighbours"
    assert user["guarantee"] == "not stated" and admm["guarantee"].startswith("MPCzero's")
    assert abs(admm["eta"] / cent["eta"] - 1.0) < 1e-4  # the 0.01% target on scenario 1
    assert (out / "scenario1" / "Dss_admm_MPCzero" / "dataSim.mat").is_file()
    rows = _table_rows((out / "tables.md").read_text(), "scenario1")
    assert set(rows) == set(recs)
    for name, rec in recs.items():
        assert float(rows[name][3]) == pytest.approx(rec["eta"], abs=5e-7)
    assert float(rows["admm"][4]) == pytest.approx(100 * (admm["eta"] / cent["eta"] - 1), abs=5e-5)
    # the paper tables hold the centralized record only
    paper_part = (out / "tables.md").read_text().split("## Ranking")[0]
    assert f"{cent['eta']:.6f}" in paper_part and paper_part.count("| scenario1 | Dss |") == 2


def test_unsupported_mpc_for_a_controller_is_a_usage_error(tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _run(["--scenario", "1", "--controller", "jacobi", "--mpc", "full", "--out", str(out)], capsys)
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()
    assert factory.supported_mpc("jacobi") == ("zero", "diag")
    assert {"admm", "decentralized", "jacobi", "pnp-dempc", "agc"} == set(factory.DISTRIBUTED_KINDS)
