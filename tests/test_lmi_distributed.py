"""Distributed terminal design (lmi.distributed, pnsmpc.mpc.distributed_terminal).

Every certificate is cross-checked by an independent dense computation from the dense
``Dss`` model of :func:`pnsmpc.discretize` (not the per-area blocks the design used).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sla

import pnsmpc
from lmi import LmiInfeasibleError, LmiInputError, LmiNumericalError
from lmi._distributed_local import (
    local_lmi,
    local_lqr,
    local_matrix,
    tie_keys,  # the tie orientation the design used
    validated,
    view,
)
from lmi.distributed import Subsystem, certify_global, check_plug_in, design_distributed, redesign
from pnsmpc.errors import DesignError
from pnsmpc.mpc.distributed_terminal import area_subsystems, distributed_terminal, plug_in, unplug
from pnsmpc.network.synthetic import synthetic_network


def _margin(net):
    return np.abs(net.load_profile()).max(axis=0)


@pytest.fixture(scope="module")
def scenarios():
    nets = {k: pnsmpc.load_scenario(f"scenario{k}") for k in (1, 2, 3)}
    return {k: (net, distributed_terminal(net, _margin(net))) for k, net in nets.items()}


def _dense(net, design):
    """Dense Dss model and the block-diagonal S, K of a design, in the network's state order."""
    model = pnsmpc.discretize(pnsmpc.continuous_model(net), "Dss", net.Ts)
    S = sla.block_diag(*[design.S[i] for i in net.area_ids])
    K = sla.block_diag(*[design.K[i] for i in net.area_ids])
    return model, S, K


def _dense_violation(net, design, eps=0.0):
    """lambda_max((A+BK)'S(A+BK) - (1-eps)S + Q + K'RK) / lambda_max(S) and rho(A+BK), dense."""
    model, S, K = _dense(net, design)
    Acl = model.A + model.B @ K
    D = Acl.T @ S @ Acl - (1.0 - eps) * S + net.Q_matrix() + K.T @ net.R_matrix() @ K
    return np.linalg.eigvalsh(0.5 * (D + D.T))[-1] / np.linalg.eigvalsh(S)[-1], np.abs(np.linalg.eigvals(Acl)).max()


def _check_against_dense(net, res, margin=None):
    """The design's certificate, re-derived densely; ``margin``: the input margin it was made with."""
    margin = _margin(net) if margin is None else np.array([margin[a] for a in net.area_ids])
    rel, rho = _dense_violation(net, res.design, res.design.eps)
    assert rel <= 1e-9
    assert rho < 1.0
    # the network terminal set {x'Sx <= c} meets every area's constraints (dense S^-1)
    _, S, K = _dense(net, res.design)
    E = np.linalg.inv(S)
    c = res.network_level
    # c is the largest such level, so one bound is met with equality (to rounding)
    assert np.all(np.sqrt(c * np.diag(E)[net.theta_indices()]) <= net.theta_max * (1 + 1e-12))
    assert np.all(np.sqrt(c * np.diag(K @ E @ K.T)) <= (net.u_max - margin) * (1 + 1e-12))
    assert res.certificate.passed, res.certificate.failures


def test_area_subsystems_are_the_blocks_of_the_dense_dss_model(scenarios):
    for net, _ in scenarios.values():
        model = pnsmpc.discretize(pnsmpc.continuous_model(net), "Dss", net.Ts)
        subs = area_subsystems(net)
        for i, a in enumerate(net.area_ids):
            r = slice(4 * i, 4 * i + 4)
            np.testing.assert_array_equal(subs[a].A, model.A[r, r])
            np.testing.assert_array_equal(subs[a].B[:, 0], model.B[r, i])
            assert list(subs[a].coupling) == [net.area_ids[j] for j, _ in net.neighbours(i)]
            for j, _ in net.neighbours(i):
                np.testing.assert_array_equal(subs[a].coupling[net.area_ids[j]][:, 0], model.A[r, 4 * j])


def test_global_certificate_holds_on_the_scenarios(scenarios):
    for net, res in scenarios.values():
        _check_against_dense(net, res)
        assert res.certificate.decrease_ok and res.certificate.schur_ok
        assert set(res.S) == set(net.area_ids)
        assert res.design.gain_weight == 1.0  # the plain local LQR gains suffice: first rung


def test_local_lmis_sum_to_the_global_decrease(scenarios):
    """sum_i T_i' X_i T_i = -[(A+BK)'S(A+BK) - (1-eps)S + Q + K'RK]: the tie matrices cancel."""
    net, res = scenarios[2]
    d = res.design
    subs, nbrs = validated(d.subsystems)
    keys = tie_keys(d.labels, nbrs, d)
    total = np.zeros((net.n_states, net.n_states))
    for i, lab in enumerate(d.labels):
        loc = local_lmi(lab, subs, nbrs, keys, d.K[lab], d.eps, d.scale)
        W = [view(d.Z[k] / d.scale, k, lab, pf) for k, pf in zip(loc.keys, loc.p_first)]
        S_coeffs = (d.S[lab] / d.scale)[np.triu_indices(4)]
        X = local_matrix(loc, S_coeffs, W)
        T = np.zeros((loc.N, net.n_states))
        T[:4, 4 * i:4 * i + 4] = np.eye(4)
        for r, j in enumerate(loc.nbrs):
            T[4 + r, 4 * net.area_index(j)] = 1.0
        total += T.T @ X @ T
    model, S, K = _dense(net, d)
    Acl = model.A + model.B @ K
    D = (Acl.T @ S @ Acl - (1 - d.eps) * S + net.Q_matrix() + K.T @ net.R_matrix() @ K) / d.scale
    np.testing.assert_allclose(total, -D, rtol=0, atol=1e-9 * np.abs(D).max())


def test_global_certificate_holds_on_a_synthetic_network():
    net = synthetic_network(10, seed=3)
    res = distributed_terminal(net, _margin(net))
    _check_against_dense(net, res)
    assert res.design.redesigned == net.area_ids


def test_a_bad_local_design_is_caught(scenarios):
    net, res = scenarios[2]
    d = res.design
    bad_S = dataclasses.replace(d, S={**d.S, 3: 0.5 * d.S[3]})
    bad_K = dataclasses.replace(d, K={**d.K, 2: 1.8 * d.K[2]})
    for bad in (bad_S, bad_K):
        rel, _ = _dense_violation(net, bad, bad.eps)
        assert rel > 1e-6  # the dense oracle: really not a Lyapunov function
        cert = certify_global(bad)
        assert not cert.passed
        assert not cert.decrease_ok  # the sparse LDL' inertia sees it, not only the local check
        assert cert.local_min_eig < 0
    assert certify_global(d).passed


def _common_margin():
    """One input margin per area id for the whole event sequence (largest load of scenario 2)."""
    s2 = pnsmpc.load_scenario("scenario2")
    return dict(zip(s2.area_ids, _margin(s2)))


@pytest.fixture(scope="module")
def scenario1_common():
    s1 = pnsmpc.load_scenario("scenario1")
    return s1, distributed_terminal(s1, _common_margin())


def test_plug_in_redesigns_only_the_new_area_and_its_neighbours(scenario1_common):
    s1, r1 = scenario1_common
    s2 = pnsmpc.load_scenario("scenario2")  # scenario 1 + area 5 with ties 2-5 and 4-5
    decision, after = plug_in(r1, s2, 5, _common_margin())
    assert decision.accepted, decision.reason
    assert set(decision.redesigned) == {2, 4, 5}
    for k in (1, 3):  # untouched, bit for bit
        assert np.array_equal(after.S[k], r1.S[k]) and np.array_equal(after.K[k], r1.K[k])
        assert after.levels[k] == r1.levels[k]
    assert set(after.design.checked) == {1, 3}
    _check_against_dense(s2, after, _common_margin())


def test_unplug_redesigns_at_most_the_leaving_areas_neighbours(scenarios):
    s2, r2 = scenarios[2]  # designed with scenario 2's largest loads = _common_margin()
    s3 = pnsmpc.load_scenario("scenario3")  # scenario 2 without area 4 (neighbours 3 and 5)
    decision, after = unplug(r2, s3, 4, _common_margin())
    assert decision.accepted, decision.reason
    assert set(decision.redesigned) <= {3, 5}
    for k in set(s3.area_ids) - set(decision.redesigned):
        assert np.array_equal(after.S[k], r2.S[k]) and np.array_equal(after.K[k], r2.K[k])
    assert np.array_equal(after.design.Z[(1, 2)], r2.design.Z[(1, 2)])  # a tie away from the event
    _check_against_dense(s3, after, _common_margin())


def test_unstabilizable_area_is_refused_with_its_label():
    net = pnsmpc.load_scenario("scenario1")
    subs = area_subsystems(net)
    design = design_distributed(subs)
    dead = dataclasses.replace(subs[1], A=1.2 * np.eye(4), B=np.zeros((4, 1)))  # unstable, no input
    new = {**subs, 9: Subsystem(dead.A, dead.B, dead.Q, dead.R, dead.H, {1: subs[2].coupling[1]},
                                dead.state_bound, dead.input_bound)}
    new[1] = dataclasses.replace(subs[1], coupling={**subs[1].coupling, 9: subs[2].coupling[1]})
    decision = check_plug_in(design, new, 9)
    assert not decision.accepted and "9" in decision.reason and "stabiliz" in decision.reason


def test_bad_input_is_named():
    net = pnsmpc.load_scenario("scenario1")
    subs = area_subsystems(net)
    with pytest.raises(LmiInputError, match=r"subsystem 2: A has shape \(3, 4\)"):
        design_distributed({**subs, 2: dataclasses.replace(subs[2], A=np.zeros((3, 4)))})
    with pytest.raises(LmiInputError, match="subsystem 1: coupling names 7"):
        design_distributed({**subs, 1: dataclasses.replace(subs[1], coupling={7: np.zeros((4, 1))})})
    with pytest.raises(LmiInfeasibleError, match=r"subsystem 3: input_bound\[0\]"):
        design_distributed({**subs, 3: dataclasses.replace(subs[3], input_bound=np.array([0.0]))})
    with pytest.raises(DesignError, match="area 1: u_max - input_margin"):
        area_subsystems(net, np.full(4, 0.5))
    design = design_distributed(subs)
    changed = {**subs, 1: dataclasses.replace(subs[1], Q=2 * subs[1].Q)}
    with pytest.raises(LmiInputError, match="subsystem 1 is not redesigned"):
        redesign(design, changed, [2])
    assert redesign(design, changed, [1]).certificate.passed


def test_sparse_ldl_inertia_agrees_with_dense_eigenvalues():
    import scipy.sparse as sp

    from lmi._distributed_certificate import min_pivot

    rng = np.random.default_rng(0)
    seen = set()
    for shift in (-0.5, 0.5, 3.0):
        X = rng.standard_normal((30, 30)) * (rng.random((30, 30)) < 0.1)
        M = X @ X.T / 30 + shift * np.eye(30)
        definite = np.linalg.eigvalsh(M)[0] > 0
        seen.add(bool(definite))
        assert (min_pivot(sp.csc_matrix(M)) > 0) == definite
    assert seen == {True, False}  # both outcomes exercised
    assert min_pivot(sp.csc_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))) == float("-inf")


def test_an_area_without_ties_is_designed_alone():
    net = pnsmpc.load_scenario("scenario1")
    subs = area_subsystems(net)
    lone = dataclasses.replace(subs[1], coupling={})
    design = design_distributed({"alone": lone, **subs})
    assert design.certificate.passed
    # the lone area's S is a plain Lyapunov certificate of its own closed loop
    Acl = lone.A + lone.B @ design.K["alone"]
    D = Acl.T @ design.S["alone"] @ Acl - design.S["alone"] + lone.Q + design.K["alone"].T @ lone.R @ design.K["alone"]
    assert np.linalg.eigvalsh(D)[-1] <= 0


def _dense_decrease(subs, design):
    """lambda_max of the assembled global decrease matrix / lambda_max(S) and rho(A+BK), dense."""
    labels = list(subs)
    pos = {a: k for k, a in enumerate(labels)}
    n = 4 * len(labels)
    A = np.zeros((n, n))
    for a in labels:
        i = 4 * pos[a]
        A[i:i + 4, i:i + 4] = subs[a].A
        for j, C in subs[a].coupling.items():
            A[i:i + 4, 4 * pos[j]:4 * pos[j] + 4] += np.asarray(C) @ subs[j].H
    B = sla.block_diag(*[subs[a].B for a in labels])
    K = sla.block_diag(*[design.K[a] for a in labels])
    S = sla.block_diag(*[design.S[a] for a in labels])
    Q = sla.block_diag(*[subs[a].Q for a in labels])
    R = sla.block_diag(*[subs[a].R for a in labels])
    Acl = A + B @ K
    D = Acl.T @ S @ Acl - (1.0 - design.eps) * S + Q + K.T @ R @ K
    return np.linalg.eigvalsh(0.5 * (D + D.T))[-1] / np.linalg.eigvalsh(S)[-1], np.abs(np.linalg.eigvals(Acl)).max()


def test_the_gain_ladder_moves_on_when_a_rung_cannot_certify():
    """Scenario 2 with a first rung of very weak gains (R x 1e4): alone it finds no certified
    design; in a ladder it is given up after ``rung_rounds`` and the next rung's LQR gains certify."""
    net = pnsmpc.load_scenario("scenario2")
    subs = area_subsystems(net, _margin(net))
    weak = (1.0, 1e4)
    with pytest.raises(LmiNumericalError, match=r"stays infeasible.*gain rungs \(w, r\) tried: \(\(1\.0, 10000\.0\),\)"):
        design_distributed(subs, gain_ladder=(weak,), max_iterations=10)
    d = design_distributed(subs, gain_ladder=(weak, (0.5, 1.0)), rung_rounds=3)
    assert (d.gain_weight, d.input_weight) == (0.5, 1.0) and d.iterations > 3
    assert d.certificate.passed and d.certificate.decrease_ok and d.certificate.schur_ok
    rel, rho = _dense_decrease(subs, d)  # the independent dense check of (1)
    assert rel <= 1e-9 and rho < 1.0
    for a in net.area_ids:  # the rung's LQR gains: non-output weights x 0.5 (H picks the angle)
        Qg = subs[a].Q.copy()
        Qg[1:, 1:] *= 0.5
        P = sla.solve_discrete_are(subs[a].A, subs[a].B, Qg / d.scale, subs[a].R / d.scale)
        K = -np.linalg.solve(subs[a].R / d.scale + subs[a].B.T @ P @ subs[a].B, subs[a].B.T @ P @ subs[a].A)
        np.testing.assert_allclose(d.K[a], K, rtol=1e-10, atol=0)
        assert not np.allclose(d.K[a], local_lqr(a, subs[a], d.scale))


def test_gain_ladder_input_is_checked():
    subs = area_subsystems(pnsmpc.load_scenario("scenario1"))
    for bad in ((), (0.0,), (1.0, 1.5), ((0.1, 0.0),), ((0.1,),), ("a",)):
        with pytest.raises(LmiInputError, match="gain_ladder"):
            design_distributed(subs, gain_ladder=bad)
    with pytest.raises(LmiInputError, match="rung_rounds"):
        design_distributed(subs, rung_rounds=0)
