"""Unit tests of the centralized MPC: Opti reference, active constraints, ellipsoid,
fallbacks, solver selection, problem validation, generic networks.

Model matrices come from ``tests/data/hycon2_reference.npz`` (derived by
``tests/derive_reference.py`` from the HYCON2 PNS benchmark's Matlab runs).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.errors import ControllerConfigError, ModelError, PnsmpcError
from pnsmpc.mpc.problem import MpcProblem
from support.cvxpy_reference import ClarabelMpc
from support.opti_reference import OptiReferenceMpc

DATA = np.load(Path(__file__).resolve().parent / "data" / "hycon2_reference.npz")
U_MAX2 = (0.5, 0.65, 0.65, 0.55, 0.5)


def scenario2(mpc="MPCzero", disc="D", **kw) -> MpcProblem:
    key = f"scenario2/{disc}_{mpc}/"
    terminal = "zero" if mpc == "MPCzero" else "ellipsoid"
    return MpcProblem.for_power_network(
        DATA[key + "A"], DATA[key + "B"], DATA[key + "L"], theta_max=0.1, u_max=U_MAX2,
        terminal=terminal, S=None if terminal == "zero" else DATA[key + "S"], **kw)


def random_points(pb: MpcProblem, count: int, seed: int):
    """Seeded states/loads, large enough that input and angle bounds become active."""
    rng = np.random.default_rng(seed)
    scale = np.tile([0.03, 0.05, 0.1, 0.1], pb.n // 4)
    for _ in range(count):
        yield rng.normal(size=pb.n) * scale, rng.uniform(-0.45, 0.45, pb.p)


#: What the independent cvxpy + Clarabel solve says about a point -> the one right status.
EXPECTED_STATUS = {"optimal": "optimal", "optimal_inaccurate": "optimal", "infeasible": "infeasible"}


@pytest.mark.parametrize("mpc,level", [("MPCzero", 1.0), ("MPCfull", 1.0), ("MPCdiag", 1e-3)])
def test_fast_controller_equals_opti_reference(mpc, level):
    # every point is checked: feasible ones (per Clarabel) must be optimal and equal the Opti
    # reference; infeasible ones must be reported "infeasible" (phase-1 certificate)
    pb = scenario2(mpc, level=level)
    fast, opti, clar = CentralizedMpc(pb), OptiReferenceMpc(pb), ClarabelMpc(pb)
    compared, infeasible, active = 0, 0, 0
    for x, load in random_points(pb, 12, seed=7):
        got = fast.step(x, load)
        clar.step(x, load)
        assert np.all(got.u <= pb.u_upper) and np.all(got.u >= pb.u_lower)
        expected = EXPECTED_STATUS[str(clar.prob.status)]
        assert got.status == expected
        if expected == "infeasible":  # certified infeasible by Clarabel, independently
            assert got.path == "soft_qp"
            infeasible += 1
            continue
        want = opti.step(x, load)
        assert want.status == "optimal"
        np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-8)
        compared += 1
        active += got.path != "active_set_map" or bool(fast.map.recent()[0])
    assert compared >= 6 and infeasible >= 1 and active >= 1


def test_active_constraints_match_clarabel_and_use_the_map_again():
    pb = scenario2("MPCzero")
    fast, clar = CentralizedMpc(pb), ClarabelMpc(pb)
    x = np.zeros(pb.n)
    x[1] = 0.1  # a frequency deviation after which an angle bound becomes active
    load = np.zeros(pb.p)
    got = fast.step(x, load)
    assert got.path == "qp" and got.status == "optimal"
    assert min(fast.map.recent()[0]) >= fast.qp.rows.n_bound  # a state row is active
    np.testing.assert_allclose(got.u, clar.step(x, load).u, atol=1e-7, rtol=0)
    again = fast.step(x * 1.001, load)  # same active set: explicit law, no solver call
    assert again.path == "active_set_map"
    np.testing.assert_allclose(again.u, clar.step(x * 1.001, load).u, atol=1e-7, rtol=0)


def test_ellipsoid_active_goes_through_socp_and_is_exact():
    x = np.zeros(20)
    x[1] = 0.05
    load = np.array([0.1, 0.0, -0.1, 0.05, 0.0])
    free = CentralizedMpc(scenario2("MPCfull", level=1e9))
    free.step(x, load)
    level = free.socp.terminal_value(free._plan, np.concatenate((x, load))) / 4
    pb = scenario2("MPCfull", level=level)
    fast, clar = CentralizedMpc(pb), ClarabelMpc(pb)
    got = fast.step(x, load)
    assert got.path == "socp" and got.status == "optimal" and got.extras["polished"]
    np.testing.assert_allclose(got.u, clar.step(x, load).u, atol=1e-7, rtol=0)
    z = fast._plan
    assert fast.socp.terminal_value(z, np.concatenate((x, load))) == pytest.approx(level, rel=1e-9)
    assert fast.path_counts["socp"] == 1


def test_infeasible_load_gives_status_and_admissible_fallback():
    pb = scenario2("MPCzero")
    fast = CentralizedMpc(pb)
    load = np.array([0.6, 0.0, 0.0, 0.0, 0.0])  # |dP_L1| > u_max_1 = 0.5
    st = fast.step(np.zeros(pb.n), load)
    assert st.status == "infeasible_load" and st.path == "soft_qp"
    assert st.extras["reason"] == "infeasible_load"
    assert np.all(st.u <= pb.u_upper + 1e-12) and np.all(st.u >= pb.u_lower - 1e-12)
    assert st.u[0] == pytest.approx(0.5, abs=1e-6)  # pushes as hard as it may
    assert fast.status_counts == {"infeasible_load": 1}


def test_infeasible_state_gives_status_and_fallback():
    pb = scenario2("MPCzero")
    fast = CentralizedMpc(pb)
    x = np.zeros(pb.n)
    x[0] = 0.5  # far outside what the bounded inputs can bring back in N steps
    st = fast.step(x, np.zeros(pb.p))
    clar = ClarabelMpc(pb)
    clar.step(x, np.zeros(pb.p))
    assert str(clar.prob.status) == "infeasible"  # independent: no feasible point
    assert st.status == "infeasible" and st.path == "soft_qp"
    assert np.all(st.u <= pb.u_upper + 1e-12) and np.all(st.u >= pb.u_lower - 1e-12)
    ok = fast.step(np.zeros(pb.n), np.zeros(pb.p))  # recovers on the next feasible step
    assert ok.status == "optimal"


@pytest.mark.parametrize("name", ["highs", "qpoases", "osqp", "gurobi"])
def test_refused_solvers(name):
    # DAQP is the condensed QP's solver; any other name is refused before any work
    with pytest.raises(ControllerConfigError, match=rf"solver: expected 'auto' or 'daqp' .*, found '{name}'"):
        CentralizedMpc(scenario2(), solver=name)
    assert CentralizedMpc(scenario2(), solver="DAQP").solver_name == "daqp"


def test_problem_validation_messages():
    pb = scenario2()
    with pytest.raises(ModelError, match=r"L has shape \(20, 3\) but should be \(20, p\)|"
                                              r"Ex has shape"):
        MpcProblem(A=pb.A, B=pb.B, L=pb.L[:, :3], Q=pb.Q, R=pb.R, N=15, x_lower=pb.x_lower,
                   x_upper=pb.x_upper, u_lower=pb.u_lower, u_upper=pb.u_upper, Ex=pb.Ex,
                   Eu=pb.Eu)
    with pytest.raises(ModelError, match=r"R has shape \(4, 4\) but should be \(5, 5\)"):
        MpcProblem(A=pb.A, B=pb.B, L=pb.L, Q=pb.Q, R=np.eye(4), N=15, x_lower=pb.x_lower,
                   x_upper=pb.x_upper, u_lower=pb.u_lower, u_upper=pb.u_upper, Ex=pb.Ex,
                   Eu=pb.Eu)
    with pytest.raises(PnsmpcError, match="terminal"):
        scenario2(terminal="box") if False else MpcProblem.for_power_network(
            pb.A, pb.B, pb.L, theta_max=0.1, u_max=U_MAX2, terminal="box")
    with pytest.raises(ModelError, match="needs S"):
        MpcProblem.for_power_network(pb.A, pb.B, pb.L, theta_max=0.1, u_max=U_MAX2,
                                     terminal="full")


def test_generic_problem_any_size():
    """A non-power-network problem (n=3, m=2, p=1) with a bound on state 2 only."""
    rng = np.random.default_rng(3)
    A = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 2))
    L = rng.normal(size=(3, 1))
    Eu = np.array([[0.2], [0.1]])
    Ex = np.linalg.solve(np.eye(3) - A, B @ Eu + L)  # a true equilibrium for any load
    pb = MpcProblem(A=A, B=B, L=L, Q=np.diag([1.0, 2.0, 0.0]), R=np.eye(2), N=6,
                    x_lower=[-np.inf, -0.3, -np.inf], x_upper=[np.inf, 0.3, np.inf],
                    u_lower=[-1.0, -1.0], u_upper=[1.0, 1.0], Ex=Ex, Eu=Eu)
    fast, clar, opti = CentralizedMpc(pb, solver="daqp"), ClarabelMpc(pb), OptiReferenceMpc(pb)
    for _ in range(10):
        x, load = rng.normal(size=3) * 0.5, rng.normal(size=1) * 0.5
        got, want = fast.step(x, load), opti.step(x, load)
        if want.status == "optimal":
            assert got.status == "optimal"
            np.testing.assert_allclose(got.u, want.u, atol=1e-8, rtol=0)
            np.testing.assert_allclose(got.u, clar.step(x, load).u, atol=1e-7, rtol=0)
        else:
            assert got.status != "optimal"


def test_controller_paths_are_step_paths():
    # every path the centralized controllers report is one of the StepPath Literal's values
    from pnsmpc.control import centralized
    from pnsmpc.control.protocol import PATHS

    assert set(centralized.PATHS) <= set(PATHS) and "sparse_schur" in PATHS
    fast = CentralizedMpc(scenario2())
    assert set(fast.path_counts) == set(centralized.PATHS)
