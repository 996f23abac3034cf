"""CI tables comparison: the 18 benchmark experiments against the paper and the reference runs.

The default sweep runs once per session (``--no-plots``, two worker processes). Checked:

- eta, all 18: within 5e-5 of the paper's printed value (Table ``simulationsEta``);
- Phi, MPCzero: within 5e-5 of the paper and 2e-6 of the reference run;
- Phi, MPCfull/MPCdiag: within 2e-4 of the paper (the reference full/diag runs are inexact
  solves, see /work/shared/reference/hycon2/README.md);
- eta vs the reference run: within 2e-6 for MPCzero; for MPCfull/MPCdiag the gap (below 2e-5)
  is the reference run's own (inexact solve): our exact controller with the *reference's* S
  gives our eta to 1e-10, in all 12;
- the note of ``tables.md`` on the reference runs states this run's figures (recomputed here).
Reference values: ``tests/data/hycon2_reference_indexes.json`` / ``hycon2_reference.npz``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiments import sweep
from experiments.paper import PAPER_ETA, PAPER_PHI
from pnsmpc import continuous_model, discretize, load_mat, load_scenario, simulate_closed_loop

KEYS = [(s, d, m) for s in ("scenario1", "scenario2", "scenario3") for d in ("D", "Dss")
        for m in ("full", "diag", "zero")]


def ref_key(key: tuple[str, str, str]) -> str:
    s, d, m = key
    return f"{s}/{d}_MPC{m}"


@pytest.fixture(scope="session")
def sweep_out(tmp_path_factory) -> tuple[int, Path]:
    out = tmp_path_factory.mktemp("sweep") / "results"
    rc = sweep.main(["--out", str(out), "--no-plots", "--quiet", "--jobs", "2"])
    return rc, out


@pytest.fixture(scope="session")
def records(sweep_out) -> dict[tuple[str, str, str], dict]:
    doc = json.loads((sweep_out[1] / "results.json").read_text())
    return {(r["scenario"], r["discretization"], r["mpc"]): r for r in doc["experiments"]}


def test_all_18_ok(sweep_out, records):
    rc, out = sweep_out
    assert list(records) == KEYS
    bad = {ref_key(k): (r["status"], r["reason"]) for k, r in records.items() if r["status"] != "ok"}
    assert not bad
    assert rc == 0
    for key in KEYS:
        assert (out / ref_key(key) / "dataSim.mat").is_file()


@pytest.mark.parametrize("key", KEYS, ids=ref_key)
def test_eta_vs_paper(records, key):
    assert abs(records[key]["eta"] - PAPER_ETA[key]) <= 5e-5


@pytest.mark.parametrize("key", KEYS, ids=ref_key)
def test_phi_vs_paper(records, key):
    tol = 5e-5 if key[2] == "zero" else 2e-4
    assert abs(records[key]["phi"] - PAPER_PHI[key]) <= tol


@pytest.mark.parametrize("key", [k for k in KEYS if k[2] == "zero"], ids=ref_key)
def test_mpczero_vs_reference(records, reference, key):
    ref = reference.indexes[ref_key(key)]
    assert abs(records[key]["eta"] - ref["eta"]) <= 2e-6
    assert abs(records[key]["phi"] - ref["Phi"]) <= 2e-6


def _eta_with_reference_S(reference, key) -> float:
    from pnsmpc.control.centralized import CentralizedMpc
    from pnsmpc.mpc.problem import mpc_problem

    s, d, _ = key
    net = load_scenario(s)
    model = discretize(continuous_model(net), d, net.Ts)
    S = reference[ref_key(key)]["S"]
    problem = mpc_problem(net, model, S)  # make_controller's problem, with the reference's S
    res = simulate_closed_loop(net, CentralizedMpc(problem), model=model, S=S)
    assert res.all_optimal
    return res.eta


@pytest.mark.parametrize("key", [k for k in KEYS if k[2] != "zero"], ids=ref_key)
def test_full_diag_eta_vs_reference(records, reference, key):
    # The gap to the reference run is the reference's (inexact solves): our exact controller with the
    # reference's own S gives our eta (measured: within 3e-14 on all 12), and the gap stays below 2e-5.
    ours, ref = records[key]["eta"], reference.indexes[ref_key(key)]["eta"]
    assert abs(ours - ref) <= 2e-5
    assert abs(_eta_with_reference_S(reference, key) - ours) <= 1e-10


@pytest.mark.parametrize("key", [k for k in KEYS if k[2] != "zero"], ids=ref_key)
def test_full_diag_design_matches_reference_S(sweep_out, reference, key):
    S = load_mat(sweep_out[1] / ref_key(key) / "dataSim.mat").setup["S"]
    S_ref = reference[ref_key(key)]["S"]
    # the reference MPCdiag S is block-diagonal only to ~1e-5 (off-block entries ~4e-6)
    assert np.linalg.norm(S - S_ref) <= 1e-4 * np.linalg.norm(S_ref)


def _note(md: str) -> str:
    head = "**Note on the benchmark's reference runs.** "
    assert md.count(head) == 1
    return md.split(head)[1].split("\n")[0]


def test_tables_md_note_is_computed_from_the_run(sweep_out, records, reference):
    """Every figure of the note is this run's, recomputed here from results.json and tests/data."""
    note = _note((sweep_out[1] / "tables.md").read_text())
    fd = [k for k in KEYS if k[2] != "zero"]
    phi_gaps = [reference.indexes[ref_key(k)]["Phi"] - records[k]["phi"] for k in fd]
    eta_gap = max(abs(records[k]["eta"] - reference.indexes[ref_key(k)]["eta"]) for k in fd)
    rest = max(np.abs(reference[ref_key(k)]["u"][-1] - reference[ref_key(k)]["load"][-1]).max() for k in fd)
    steps = sum(records[k]["steps"] for k in fd)
    zero = [k for k in KEYS if k[2] == "zero"]
    z_eta = max(abs(records[k]["eta"] - reference.indexes[ref_key(k)]["eta"]) for k in zero)
    z_phi = max(abs(records[k]["phi"] - reference.indexes[ref_key(k)]["Phi"]) for k in zero)
    assert (f"(solver daqp; {steps} of {steps} MPCfull/MPCdiag steps KKT-verified optima) our Phi is below "
            f"the benchmark's reference runs' Phi in 12 of 12 MPCfull/MPCdiag experiments (reference minus ours "
            f"from {min(phi_gaps):.2g} to {max(phi_gaps):.2g}), and our eta differs from theirs by at most "
            f"{eta_gap:.2g}.") in note
    assert f"at rest their input stays up to {rest:.2g} off the load" in note
    assert (f"|eta - reference| <= {z_eta:.2g} and |Phi - reference| <= {z_phi:.2g} in this run.") in note
    # the facts behind the note, as measured on the benchmark
    assert all(5e-6 <= g <= 1.5e-4 for g in phi_gaps), phi_gaps
    assert eta_gap <= 2e-5 and 1.75e-4 <= rest <= 1.85e-4
    assert z_eta <= 2e-6 and z_phi <= 2e-6


def test_report_reference_data_is_the_reference(reference):
    from experiments.paper import REFERENCE, REFERENCE_REST_OFFSET

    assert sorted(REFERENCE) == sorted(KEYS) == sorted(REFERENCE_REST_OFFSET)
    for key in KEYS:
        stored = reference.indexes[ref_key(key)]
        assert REFERENCE[key] == (stored["eta"], stored["Phi"])
        ref = reference[ref_key(key)]
        assert REFERENCE_REST_OFFSET[key] == float(np.abs(ref["u"][-1] - ref["load"][-1]).max())
