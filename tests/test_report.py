"""tables.md states only what the run measured: the note follows the records it is given."""

from __future__ import annotations

import csv
import io

from experiments import report, runner
from experiments.paper import REFERENCE, paper_values
from experiments.ranking import rank_rows, ranking_markdown
from pnsmpc import load_scenario


def records(phi_shift: float = 0.0, solver: str = "daqp", optimal_drop: int = 0) -> list[dict]:
    """Records of the 6 scenario-1/2 full and zero experiments with the reference's own values."""
    out = []
    for (s, d, m), (eta, phi) in REFERENCE.items():
        if s == "scenario3" or m == "diag":
            continue
        p_eta, p_phi = paper_values(s, d, m)
        shift = phi_shift if m == "full" else 0.0
        out.append({"scenario": s, "discretization": d, "mpc": m, "controller": "centralized",
                    "status": "ok", "eta": eta + (1e-6 if m == "full" else 0.0), "phi": phi - shift,
                    "steps": 100, "steps_optimal": 100 - (optimal_drop if m == "full" else 0),
                    "solver": solver, "paper": {"eta": p_eta, "phi": p_phi}, "reason": None})
    return out


def test_note_states_this_runs_figures():
    note = report.reference_note(records(phi_shift=3e-5))
    assert note.startswith("In this run (solver daqp; 400 of 400 MPCfull/MPCdiag steps KKT-verified optima) "
                           "our Phi is below the benchmark's reference runs' Phi in 4 of 4 MPCfull/MPCdiag "
                           "experiments (reference minus ours from 3e-05 to 3e-05), and our eta differs "
                           "from theirs by at most 1e-06.")
    assert note.endswith("MPCzero (400 of 400 steps verified optima), an exact optimum in the reference too: "
                         "|eta - reference| <= 0 and |Phi - reference| <= 0 in this run.")
    assert "up to 9e-05 off the load" in note  # the largest of the 4 full runs: scenario1 Dss, 9.03e-5
    md = report.markdown_text(records(phi_shift=3e-5))
    assert md.count(note) == 1


def test_note_follows_a_solver_change_and_worse_runs():
    note = report.reference_note(records(phi_shift=-2e-5, solver="osqp", optimal_drop=3))
    assert "(solver osqp; 388 of 400 MPCfull/MPCdiag steps KKT-verified optima)" in note
    assert "below the benchmark's reference runs' Phi in 0 of 4" in note
    assert "reference minus ours from -2e-05 to -2e-05" in note


def test_no_note_without_values():
    recs = records()
    for r in recs:
        r.update(eta=None, phi=None)
    assert report.reference_note(recs) is None


def test_note_and_failures_with_other_controllers():
    recs = records(phi_shift=3e-5)
    other = [dict(r, controller="admm", phi=r["phi"] + 1.0, status="degraded", reason="max_iterations", paper=None)
             for r in recs]
    assert report.reference_note(recs + other) == report.reference_note(recs)  # centralized runs only
    md = report.markdown_text(recs + other)
    assert "- scenario1/D_admm_MPCfull: degraded: max_iterations" in md.splitlines()


def test_csv_names_the_controller_and_compares_only_the_papers_experiments():
    net = load_scenario("scenario1")
    central = runner.base_record(runner.ExperimentSpec(net, "Dss", "zero"))
    admm = runner.base_record(runner.ExperimentSpec(net, "Dss", "zero", controller="admm"))
    user = runner.base_record(runner.ExperimentSpec(net, "Dss", "zero", controller="my_agc:factory"))
    assert central["paper"] == {"eta": 0.0249, "phi": 0.0028} and admm["paper"] is None and user["paper"] is None
    for rec, eta in ((central, 0.0249013), (admm, 0.0249007), (user, 0.03)):
        rec.update(eta=eta, phi=0.0028, status="ok")
    central["paper"].update(eta_diff=1.3e-6, phi_diff=3.7e-5)
    rows = list(csv.DictReader(io.StringIO(report.csv_text([central, admm, user]))))
    assert [r["controller"] for r in rows] == ["centralized", "admm", "my_agc:factory"]
    assert rows[0]["paper_eta"] == "0.0249" and rows[0]["eta_diff"] == "1.3e-06"
    assert all(r[k] == "" for r in rows[1:] for k in ("paper_eta", "paper_phi", "eta_diff", "phi_diff"))


def ranked(scope_of_admm: str = "neighbours", accuracy: float = 1e-5) -> list[tuple[int, str]]:
    base = {"scenario": "scenario1", "discretization": "Dss", "mpc": "zero", "status": "ok"}
    recs = [dict(base, controller="centralized", eta=0.024901352, phi=0.002837, design_info="whole network",
                 accuracy=1e-8),
            dict(base, controller="admm", eta=0.024900708, phi=0.0028373, design_info=scope_of_admm,
                 accuracy=accuracy),  # 6.4e-7 below in eta, 3e-7 above in Phi: within ADMM's tolerance
            dict(base, controller="jacobi", eta=0.024922059, phi=0.002915, design_info="neighbours", accuracy=1e-8),
            dict(base, controller="decentralized", eta=0.026208, phi=0.003812, design_info="own model",
                 accuracy=1e-8),
            dict(base, controller="broken", eta=None, phi=None, design_info=None, accuracy=None, status="failed")]
    return [(rank, r["controller"]) for rank, r in rank_rows(recs, max(r["accuracy"] or 0.0 for r in recs))]


def test_ranking_ties_within_the_stated_accuracy_then_ranks_the_more_decentralized_design():
    assert ranked() == [(1, "admm"), (2, "centralized"), (3, "jacobi"), (4, "decentralized"), (5, "broken")]
    assert ranked("whole network") == [(1, "admm"), (1, "centralized"), (3, "jacobi"), (4, "decentralized"),
                                       (5, "broken")]  # a tie on every criterion: one rank
    # with a tighter solver the difference is real: eta decides
    assert ranked(accuracy=1e-8)[:2] == [(1, "admm"), (2, "centralized")]
    assert ranked("whole network", accuracy=1e-8)[:2] == [(1, "admm"), (2, "centralized")]


def test_ranking_table_states_its_accuracy_and_what_each_event_rebuilt():
    base = {"scenario": "pnp", "discretization": "Dss", "mpc": "zero", "status": "ok", "timings": {}}
    events = [{"time": 50, "action": "plug_in", "area": 5, "accepted": True, "redesigned": [1, 2, 3, 4, 5],
               "design_time": 0.1, "rebuilt": True}]
    local = [{"time": 50, "action": "plug_in", "area": 5, "accepted": True, "redesigned": [2, 4, 5],
              "design_time": 0.03, "rebuilt": False}]
    recs = [dict(base, controller="centralized", eta=0.0921, phi=0.01, design_info="whole network", accuracy=1e-8,
                 events=events),
            dict(base, controller="decentralized", eta=0.1, phi=0.02, design_info="own model", accuracy=1e-8,
                 events=events),
            dict(base, controller="admm", eta=0.0921, phi=0.01, design_info="neighbours", accuracy=1e-5,
                 events=local)]
    md = ranking_markdown(recs)
    rows = {ln.split(" | ")[2]: ln for ln in md.splitlines() if ln.startswith("| ") and "MPCzero" in ln}
    assert "| all 5, rebuilt whole (t=50) |" in rows["decentralized"]  # its design is local, it was rebuilt whole
    assert "| 5 (t=50) |" in rows["centralized"] and "| 3 (t=50) |" in rows["admm"]
    rank = {name: ln.rsplit(" | ", 1)[1] for name, ln in rows.items()}  # the last column
    assert rank == {"admm": "1 |", "centralized": "2 |", "decentralized": "3 |"}  # tied: the local design first
    assert "Stated accuracy: Dss MPCzero: ties within 1e-05 (admm)." in md


def test_tables_of_a_user_network_without_centralized_controller_state_only_what_ran():
    recs = [{"scenario": "ring50", "discretization": "Dss", "mpc": "zero", "controller": "admm", "status": "ok",
             "eta": 0.02, "phi": 0.003, "paper": None, "design_info": "neighbours", "accuracy": 1e-5, "timings": {}}]
    md = report.markdown_text(recs, ["--controller admm: skipped D (a distributed controller runs on the Dss "
                                     "partition)"])
    assert md.startswith("# Performance indexes: ring50\n")
    assert "HYCON2" not in md and "## eta" not in md and "Paper values" not in md and "| paper |" not in md
    assert "in CI" not in md and "In this run (" not in md
    assert "## Not run\n\n- --controller admm: skipped D" in md
    central = dict(recs[0], controller="centralized")
    assert "## eta\n" in report.markdown_text(recs + [central])  # its index tables, without the paper's columns
