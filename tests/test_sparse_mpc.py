"""The sparse multiple-shooting MPC (pnsmpc.control.sparse) and its QP solver (pnsmpc.qp.sparse_box).

Cross-checks: the sparse controller's inputs equal the condensed CentralizedMpc's (an
independent formulation and solver) to 1e-8 along closed loops, with and without active
constraints; the box-QP solver alone on a problem with a hand-computed solution.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pnsmpc import continuous_model, discretize, load_scenario
from pnsmpc.control import sparse as sparse_module
from pnsmpc.control.area_split import AREA_SPLIT_MAX_HORIZON, area_split
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.control.sparse import SparseMpc, choose_formulation
from pnsmpc.errors import ControllerConfigError, ModelError
from pnsmpc.io.native import native_stdout_silenced
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.network.synthetic import synthetic_network
from pnsmpc.qp.area_kkt import AreaKkt
from pnsmpc.qp.soft import SoftSolution, SparseSoftQp
from pnsmpc.qp.sparse_box import SparseBoxQp
from pnsmpc.settings import VERIFY_TOL
from support.networks import stressed_scenario2, with_theta_max


def _problem(net, scheme="Dss", N=None):
    mod = discretize(continuous_model(net), scheme, net.Ts)
    return mod, MpcProblem.for_power_network(mod.A, mod.B, mod.L, theta_max=net.theta_max,
                                             u_max=net.u_max, N=net.mpc.N if N is None else N)


def _compare(net, steps, scheme="Dss"):
    """Closed loop driven by the condensed controller; the sparse one answers the same (x, load)."""
    mod, pb = _problem(net, scheme)
    dense, sparse = CentralizedMpc(pb), SparseMpc(pb)
    loads = net.load_profile()
    x = np.zeros(pb.n)
    rows = []
    for k in range(steps):
        a, b = dense.step(x, loads[k]), sparse.step(x, loads[k])
        rows.append((a.status, b.status, float(np.abs(a.u - b.u).max()), b.extras.get("active_bounds", 0),
                     b.extras.get("kkt", np.inf), a.extras.get("min_violation"), b.extras.get("min_violation")))
        x = mod.step(x, a.u, loads[k])
    return rows, x


@pytest.mark.parametrize("which", ["scenario2", "synthetic10"])
def test_equals_condensed_unconstrained(which):
    net = load_scenario(2) if which == "scenario2" else synthetic_network(10, "ring_chords", seed=1, Tsim=30)
    rows, x = _compare(net, 30)
    assert all(a == "optimal" and b == "optimal" for a, b, *_ in rows)
    assert max(r[2] for r in rows) <= 1e-8
    assert max(r[4] for r in rows) <= VERIFY_TOL
    assert np.abs(x).max() > 1e-3  # the loop was excited by the load steps


def test_equals_condensed_with_active_constraints():
    # 10 areas, |dtheta| <= 0.005: angle bounds become active after the load steps (11 of 30 steps)
    net = with_theta_max(synthetic_network(10, "ring_chords", seed=1, Tsim=30), 0.005)
    rows, _ = _compare(net, 30)
    assert all(a == "optimal" and b == "optimal" for a, b, *_ in rows)
    assert max(r[2] for r in rows) <= 1e-8
    assert sum(r[3] > 0 for r in rows) >= 8  # steps with active bounds were compared


def test_stressed_scenario2_statuses_and_inputs_agree():
    # doubled loads, |dtheta| <= 0.004: many active bounds, and 4 steps where P^N is infeasible
    rows, _ = _compare(stressed_scenario2(), 40)
    assert [a for a, *_ in rows] == [b for _, b, *_ in rows]
    assert sum(a == "infeasible" for a, *_ in rows) == 4
    for r in rows:  # both certify violation: the condensed rows' bound (soft multipliers), the sparse
        if r[0] == "infeasible":  # bounds' (dual ray; a weaker bound, down to 9e-4 here)
            assert r[5] > 1e-3 and r[6] > 100 * VERIFY_TOL
    opt = [r for r in rows if r[0] == "optimal"]
    assert max(r[2] for r in opt) <= 1e-8
    assert sum(r[3] > 0 for r in opt) >= 6  # optimal steps with active bounds


def test_plan_satisfies_dynamics_and_terminal():
    net = load_scenario(1)
    mod, pb = _problem(net, "D")
    load = net.load_profile()[30]
    X, U = SparseMpc(pb).plan(np.full(pb.n, 0.01), load)
    assert X.shape == (pb.N + 1, pb.n) and U.shape == (pb.N, pb.m)
    for k in range(pb.N):
        assert np.allclose(X[k + 1], mod.step(X[k], U[k], load), atol=1e-12)
    assert np.array_equal(X[-1], pb.Ex @ load)


def test_verification_refuses_wrong_answers():
    """Only a point that passes the KKT check on the QP data is "optimal": the exact answer
    passes, a feasible but not optimal point, wrong-signed multipliers or an infeasible
    point fail (stationarity, complementarity, bounds)."""
    c = np.array([1.0, 0.2, -1.0])
    qp = SparseBoxQp(np.eye(3), np.ones((1, 3)), np.zeros(3), np.full(3, 0.6))
    g, d = -c, np.array([1.0])
    sol = qp.solve(g, d)
    assert qp.kkt_residual(sol.z, sol.nu, sol.mu, g, d) <= 1e-14
    assert qp.kkt_residual(np.array([0.5, 0.5, 0.0]), sol.nu, sol.mu, g, d) >= 0.05
    assert qp.kkt_residual(sol.z, sol.nu, -sol.mu, g, d) >= 0.5
    assert qp.kkt_residual(sol.z + 0.1, sol.nu, sol.mu, g, d) >= 0.1


def test_box_qp_known_solution():
    # min 1/2 |z - c|^2  s.t.  z1 + z2 + z3 = 1,  0 <= z <= 0.6,  c = (1, 0.2, -1), worked by hand:
    # z = (0.6, 0.4, 0); stationarity z - c + nu + mu = 0 gives nu = -0.2 (z2 free),
    # mu = (0.6, 0, -0.8): upper bound of z1 (> 0) and lower bound of z3 (< 0) active
    c = np.array([1.0, 0.2, -1.0])
    qp = SparseBoxQp(np.eye(3), np.ones((1, 3)), np.zeros(3), np.full(3, 0.6))
    sol = qp.solve(-c, np.array([1.0]))
    assert sol.status == "optimal" and sol.kkt <= 1e-14
    assert np.allclose(sol.z, [0.6, 0.4, 0.0], rtol=0, atol=1e-14)
    assert np.allclose(sol.nu, [-0.2], rtol=0, atol=1e-14)
    assert np.allclose(sol.mu, [0.6, 0.0, -0.8], rtol=0, atol=1e-14)
    assert sorted(sol.active) == [(0, 1), (2, -1)]
    warm = qp.solve(-c, np.array([1.0]), warm=sol.active)
    assert warm.iterations == 0 and np.allclose(warm.z, sol.z, rtol=0, atol=1e-14)
    wrong = qp.solve(-c, np.array([1.0]), warm=((1, 1), (2, 1)))  # a wrong guess is repaired
    assert wrong.status == "optimal" and np.allclose(wrong.z, sol.z, rtol=0, atol=1e-14)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_box_qp_many_active_bounds_equal_qpoases(seed):
    """A random QP whose optimum has dozens of active bounds, against qpOASES (dense, exact)."""
    import casadi as ca

    rng = np.random.default_rng(seed)
    nz, ne = 80, 20
    F = rng.standard_normal((nz, nz))
    H = F @ F.T / nz + 0.1 * np.eye(nz)
    C = rng.standard_normal((ne, nz))
    lb, ub = -0.1 * np.ones(nz), 0.1 * np.ones(nz)
    d = C @ rng.uniform(-0.05, 0.05, nz)  # feasible
    g = 3.0 * rng.standard_normal(nz)
    qp = SparseBoxQp(H, C, lb, ub)
    sol = qp.solve(g, d)
    ref_solver = ca.conic("ref", "qpoases", {"h": ca.DM(H).sparsity(), "a": ca.DM(C).sparsity()},
                          {"printLevel": "none"})
    with native_stdout_silenced():
        ref = ref_solver(h=H, g=g, a=C, lba=d, uba=d, lbx=lb, ubx=ub)
    assert sol.status == "optimal" and sol.kkt <= VERIFY_TOL
    assert len(sol.active) >= 30
    assert np.abs(sol.z - np.array(ref["x"]).ravel()).max() <= 1e-9
    assert np.abs(sol.mu - np.array(ref["lam_x"]).ravel()).max() <= 1e-7 * max(1.0, np.abs(sol.mu).max())
    again = qp.solve(g + 0.01 * rng.standard_normal(nz), d, warm=sol.active)  # warm start near the optimum
    assert again.status == "optimal" and again.iterations < sol.iterations


def test_box_qp_infeasible_and_singular():
    qp = SparseBoxQp(np.eye(2), np.ones((1, 2)), np.zeros(2), np.ones(2))
    assert qp.solve(np.zeros(2), np.array([3.0])).status == "infeasible"  # z1 + z2 = 3 with z <= 1
    assert qp.solve(np.zeros(2), np.array([1.5])).status == "optimal"
    with pytest.raises(ModelError):
        SparseBoxQp(np.eye(2), np.array([[1.0, 1.0], [2.0, 2.0]]), np.zeros(2), np.ones(2))


def test_farkas_bound_of_a_small_infeasible_qp():
    # z1 + z2 + z3 = 3 and z3 = 0 with z1, z2 in [0, 1], z3 free: the least total bound violation
    # is 1 (HiGHS's LP); the dual ray of the active-set method certifies exactly 1 once its
    # multipliers are projected onto (C_F)'nu = 0 for the free z3
    C = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    qp = SparseBoxQp(np.eye(3), C, [0.0, 0.0, -np.inf], [1.0, 1.0, np.inf])
    d = np.array([3.0, 0.0])
    res = qp.solve(np.zeros(3), d)
    assert res.status == "infeasible" and len(res.extras["certificate_nu"]) == 2  # the ray, the last nu
    bound = max(qp.farkas_bound(s * nu, d) for nu in res.extras["certificate_nu"] for s in (1, -1))
    assert bound == pytest.approx(1.0, abs=1e-12)
    assert qp.min_violation(d) == pytest.approx(1.0, abs=1e-9)
    assert qp.farkas_bound(np.array([-1.0, 1.0]), d) == pytest.approx(1.0, abs=1e-12)  # C'nu = (-1, -1, 0)
    # (0, 1) is projected onto (C_F)'nu = 0 first: (-1/2, 1/2), the same certificate
    assert qp.farkas_bound(np.array([0.0, 1.0]), d) == pytest.approx(1.0, abs=1e-12)
    assert qp.farkas_bound(np.array([1.0, -1.0]), d) == pytest.approx(-3.0, abs=1e-12)  # valid, no proof
    assert qp.farkas_bound(np.array([1.0, 1.0]), d) == -np.inf  # projected to zero
    assert qp.farkas_bound(np.array([0.0, 0.0]), d) == -np.inf


def test_infeasible_steps_certified_by_the_dual_ray():
    # 10 areas, one area's angle at 0.5 rad (the bounds 0.1 are out of reach in N steps)
    net = synthetic_network(10, "ring_chords", seed=1, Tsim=30)
    _, pb = _problem(net)
    ctrl = SparseMpc(pb)
    load = net.load_profile()[0]
    rng = np.random.default_rng(5)
    for area in range(3):
        x = np.zeros(pb.n)
        x[4 * area] = 0.5
        st = ctrl.step(x, load)
        assert st.status == "infeasible" and st.extras["detail"].endswith("(certified by the dual ray)")
        d = ctrl._D_x @ x + ctrl._D_l @ load
        lp = ctrl.qp.min_violation(d)
        assert 1e-3 < st.extras["min_violation"] <= lp + 1e-9  # a lower bound of the LP optimum
        # weak duality for any multipliers: never above the LP's optimum
        for _ in range(20):
            value = ctrl.qp.farkas_bound(rng.standard_normal(pb.N * pb.n), d)
            assert np.isfinite(value) and value <= lp + 1e-9


def test_soft_re_solve_equals_the_condensed_one():
    # scenario 2 (Dss): an angle at 0.5 rad (P^N infeasible) or a load at 1.2 u_max (infeasible
    # equilibrium) in each area. With the condensed controller's c both formulations state the
    # same soft problem: the sparse one by Clarabel (to 1e-10), the condensed one by DAQP's soft
    # rows (KKT-verified): u(0) agrees to 1e-5 (Clarabel's accuracy, as in bench_soft)
    net = load_scenario(2)
    _, pb = _problem(net)
    dense, sparse = CentralizedMpc(pb), SparseMpc(pb)
    same_c = sparse.soft_qp(quadratic=dense._soft.quadratic)
    assert same_c.c == dense._soft.quadratic
    load0 = net.load_profile()[0]
    for area in range(net.n_areas):
        x, load = np.zeros(pb.n), load0.copy()
        x[4 * area] = 0.5
        questions = [("infeasible", x, load0)]
        load[area] = 1.2 * net.u_max[area]
        questions.append(("infeasible_load", np.zeros(pb.n), load))
        for status, xq, lq in questions:
            ref = dense.step(xq, lq)
            assert (ref.status, ref.path, ref.extras["soft_path"]) == (status, "soft_qp", "daqp_soft")
            soft = sparse.soft_solve(same_c, *sparse.qp_data(xq, lq))
            assert soft.found and not soft.verified and soft.max_slack > 1e-3
            np.testing.assert_allclose(soft.z[:pb.m], ref.u, rtol=0, atol=1e-5)
            got = sparse.step(xq, lq)  # the controller's own soft re-solve (c from the sparse H)
            assert (got.status, got.path, got.extras["soft_path"]) == (status, "soft_qp", "clarabel")
            assert not got.extras["soft_verified"] and got.extras["max_slack"] > 1e-3
            assert np.all(np.abs(got.u) <= net.u_max + 1e-12)

def test_without_a_soft_answer_the_soft_plan_is_shifted(monkeypatch):
    net = load_scenario(2)
    _, pb = _problem(net)
    ctrl = SparseMpc(pb)
    x = np.zeros(pb.n)
    x[0] = 0.5
    load = net.load_profile()[0]
    first = ctrl.step(x, load)
    assert (first.status, first.path) == ("infeasible", "soft_qp")
    plan = ctrl.soft_solve(ctrl.soft_qp(), *ctrl.qp_data(x, load)).z  # the same soft problem again
    monkeypatch.setattr(SparseSoftQp, "solve", lambda self, g, e, lo, hi: SoftSolution(False, None, np.inf, False))
    second = ctrl.step(x, load)
    assert (second.status, second.path) == ("infeasible", "shifted_plan")
    np.testing.assert_allclose(second.u, plan[ctrl._iu[1]:ctrl._iu[1] + pb.m], rtol=0, atol=1e-6)


def test_soft_answer_must_keep_the_hard_constraints():
    _, pb = _problem(load_scenario(2))
    ctrl = SparseMpc(pb)
    soft = ctrl.soft_qp()
    x = np.zeros(pb.n)
    x[0] = 0.5
    g, d = ctrl.qp_data(x, np.zeros(pb.p))
    got = ctrl.soft_solve(soft, g, d)
    e = d[ctrl._dynamics_rows]
    assert got.found and soft.hard_ok(got.z, e)  # the dynamics hold to rounding
    assert not soft.hard_ok(got.z, e + 1e-6)  # a point off the dynamics by 1e-6 is refused
    bad = got.z.copy()
    bad[0] = pb.u_upper[0] + 1e-6  # u(0) beyond its hard bound
    assert not soft.hard_ok(bad, e)


def test_no_soft_re_solve_above_its_size(monkeypatch):
    net = load_scenario(2)
    _, pb = _problem(net)
    small = SparseMpc(pb)
    size = small._soft_variables
    assert size == small.nz + 14 * 5 + 20  # z, the angle bounds of x(1..N-1), the rows of x(N) = xO
    monkeypatch.setattr(sparse_module, "SPARSE_SOFT_MAX_VARIABLES", size - 1)
    ctrl = SparseMpc(pb)
    x = np.zeros(pb.n)
    x[0] = 0.5
    st = ctrl.step(x, net.load_profile()[0])
    assert (st.status, st.path) == ("infeasible", "clipped_equilibrium") and ctrl._soft is None


def test_unreachable_terminal_refused_at_build():
    # N = 1 with x(1) = xO: 20 equations, 5 inputs
    _, pb = _problem(load_scenario(2), N=1)
    with pytest.raises(ModelError, match="x\\(N\\) = xO"):
        SparseMpc(pb)


def test_bad_arguments():
    _, pb = _problem(load_scenario(1), "D")
    with pytest.raises(ControllerConfigError, match="schur"):
        SparseMpc(pb, "daqp")
    with pytest.raises(ModelError, match="x has shape"):
        SparseMpc(pb).step(np.zeros(3), np.zeros(pb.p))


def test_choose_formulation():
    assert choose_formulation(16, 15) == "condensed"  # the benchmark's scenarios
    assert choose_formulation(20, 15) == "condensed"
    assert choose_formulation(400, 15) == "sparse"   # M = 100
    assert choose_formulation(20, 100) == "sparse"   # long horizon
    assert choose_formulation(400, 15, "diag") == "condensed"  # the ellipsoid needs the SOCP path
    with pytest.raises(ModelError, match="n_states"):
        choose_formulation(0, 15)
    with pytest.raises(ModelError, match="terminal"):
        choose_formulation(400, 15, "box")


# --------------------------------------------------------------------------- the KKT solver by areas
def _area_parts(M, topology):
    net = synthetic_network(M, topology, seed=2, Tsim=30)
    _, pb = _problem(net)
    ctrl = SparseMpc(pb)
    return net, pb, ctrl


@pytest.mark.parametrize("topology", ["ring_chords", "grid"])
def test_area_kkt_solves_the_kkt_system(topology):
    """AreaKkt (interiors by area, the angle interface by block elimination) against SuperLU
    on the same KKT matrix: backward error at rounding level before any refinement, the same
    solution, and the mapped right-hand side equal to the explicit one."""
    import scipy.sparse.linalg as spla

    net, pb, ctrl = _area_parts(24, topology)
    kkt = ctrl.qp.kkt_matrix
    assert isinstance(kkt, AreaKkt) and kkt.n_i == 9 * pb.N - 4 and kkt.n_g == 2 * (pb.N - 1)
    rng = np.random.default_rng(3)
    rhs = rng.standard_normal(kkt.n)
    ref = spla.spsolve(kkt.K.tocsc(), rhs)
    raw = kkt._raw(rhs)
    scale = kkt._norm_inf * np.abs(raw).max()
    assert np.abs(kkt.K @ raw - rhs).max() <= 1e-14 * scale
    assert np.abs(raw - ref).max() <= 1e-9 * np.abs(ref).max()
    x, load = rng.standard_normal(pb.n) * 0.01, net.load_profile()[20]
    g, d = ctrl.qp_data(x, load)
    y_map, err = kkt.solve_map(np.concatenate((x, load)))
    y, _ = kkt.solve(np.concatenate((-g, d)))
    assert err <= 1e-14 * kkt._norm_inf * np.abs(y_map).max()
    assert np.abs(y_map - y).max() <= 1e-10 * np.abs(y).max()


def test_area_kkt_only_for_the_area_structure():
    # the D model couples every state of every area: QDLDL's factorization
    _, pb = _problem(load_scenario(1), "D")
    assert not isinstance(SparseMpc(pb).qp.kkt_matrix, AreaKkt)
    _, pb = _problem(load_scenario(2))  # Dss: by areas
    assert isinstance(SparseMpc(pb).qp.kkt_matrix, AreaKkt)


def test_area_split_refuses_other_structures():
    net = synthetic_network(6, "ring_chords", seed=1, Tsim=30)
    mod, pb = _problem(net)
    ctrl = SparseMpc(pb)
    args = (ctrl._iu, ctrl._ix, ctrl.nz, ctrl.qp.kkt_matrix.K)
    assert area_split(pb, *args) is not None
    A = mod.A.copy()
    A[0, 4] *= 1.5  # area 0's coupling to area 1 no longer parallel to its other couplings
    assert area_split(dataclasses.replace(pb, A=A), *args) is None
    A = mod.A.copy()
    A[0, 5] = 1e-3  # a coupling to a speed, not an angle
    assert area_split(dataclasses.replace(pb, A=A), *args) is None
    B = pb.B.copy()
    B[4, 0] = 0.1  # input 0 acting on area 1
    assert area_split(dataclasses.replace(pb, B=B), *args) is None
    _, long = _problem(net, N=AREA_SPLIT_MAX_HORIZON + 1)  # interiors dense in time: QDLDL's factor instead
    assert not isinstance(SparseMpc(long).qp.kkt_matrix, AreaKkt)


def test_area_kkt_refuses_a_split_that_does_not_fit():
    net, pb, ctrl = _area_parts(6, "ring_chords")
    Ke, interior, interface = area_split(pb, ctrl._iu, ctrl._ix, ctrl.nz, ctrl.qp.kkt_matrix.K)
    swapped = interior.copy()
    swapped[[0, 1], 0] = swapped[[1, 0], 0]  # area 0's first input listed as area 1's
    with pytest.raises(ModelError, match="coupled to another area"):
        AreaKkt(ctrl.qp.kkt_matrix.K, Ke, swapped, interface)


def test_large_problem_is_stored_sparse_and_gives_the_same_controller():
    """Above CONDENSED_MAX_STATES mpc_problem keeps the model's sparse A, a sparse diagonal Q
    and an empty sparse S; the condensed controller on it equals the one on the dense
    problem, and both formulations agree."""
    import scipy.sparse as sp

    from pnsmpc.mpc.problem import mpc_problem

    net = synthetic_network(12, "ring_chords", seed=1, Tsim=30)
    mod = discretize(continuous_model(net), "Dss", net.Ts)
    pb = mpc_problem(net, mod)
    assert sp.issparse(pb.A) and sp.issparse(pb.Q) and sp.issparse(pb.S) and pb.S.nnz == 0
    dense = MpcProblem.for_power_network(mod.A, mod.B, mod.L, theta_max=net.theta_max, u_max=net.u_max,
                                         N=net.mpc.N, q_diag=net.mpc.Q, r=net.mpc.R)
    assert isinstance(dense.A, np.ndarray) and isinstance(dense.Q, np.ndarray)
    a, b, c = CentralizedMpc(pb), CentralizedMpc(dense), SparseMpc(pb)
    x = np.zeros(pb.n)
    for load in net.load_profile()[:30:3]:
        ua, ub, uc = a.step(x, load).u, b.step(x, load).u, c.step(x, load).u
        assert np.abs(ua - ub).max() <= 1e-12 and np.abs(ua - uc).max() <= 1e-8
        x = mod.step(x, ua, load)
    assert np.abs(x).max() > 1e-3


def test_sparse_problem_checks():
    import scipy.sparse as sp

    _, pb = _problem(synthetic_network(4, "ring_chords", seed=1, Tsim=30))
    Q = sp.lil_matrix(pb.Q)
    Q[0, 1] = 1.0
    with pytest.raises(ModelError, match="symmetric"):
        dataclasses.replace(pb, A=sp.csr_matrix(pb.A), Q=Q.tocsr())
    with pytest.raises(ModelError, match="semidefinite"):
        dataclasses.replace(pb, Q=-sp.csr_matrix(pb.Q))
    with pytest.raises(ModelError, match="S = 0"):
        dataclasses.replace(pb, S=sp.identity(pb.n, format="csr"))
    with pytest.raises(ModelError, match="non-finite"):
        dataclasses.replace(pb, A=sp.csr_matrix(pb.A) * np.inf)


def test_area_kkt_with_an_area_without_ties_equals_condensed():
    net = synthetic_network(8, "ring_chords", seed=1, Tsim=30)
    net = dataclasses.replace(net, ties=tuple(t for t in net.ties if 3 not in t.between))
    assert isinstance(SparseMpc(_problem(net)[1]).qp.kkt_matrix, AreaKkt)
    rows, x = _compare(net, 30)
    assert all(a == "optimal" and b == "optimal" for a, b, *_ in rows)
    assert max(r[2] for r in rows) <= 1e-8
    assert np.abs(x).max() > 1e-3
