"""Exact D/Dss discretization vs. the benchmark's A, B, L and vs. a cvodes integration."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from conftest import EXPERIMENTS, SCENARIOS

from pnsmpc.errors import PnsmpcError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import DiscreteModel, discretize, discretize_by_integration
from pnsmpc.model.plant import make_plant
from pnsmpc.network.scenarios import load_scenario
from pnsmpc.network.synthetic import synthetic_network


@pytest.mark.parametrize("key", EXPERIMENTS)
def test_discretization_matches_reference(reference, key):
    # A, B, L of each dataSim.mat: the model its controller used (D or Dss), Ts = 1
    scenario, rest = key.split("/")
    scheme = rest.split("_")[0]
    ref = reference[key]
    d = discretize(continuous_model(load_scenario(scenario)), scheme, 1.0)
    for name in ("A", "B", "L"):
        np.testing.assert_allclose(getattr(d, name), ref[name], rtol=0, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("scenario", ["scenario2", "scenario3"])
@pytest.mark.parametrize("scheme", ["D", "Dss"])
def test_matrix_exponential_equals_cvodes(scenario, scheme):
    model = continuous_model(load_scenario(scenario))
    exact = discretize(model, scheme)
    integ = discretize_by_integration(model, scheme, tol=1e-13)
    for name in ("A", "B", "L"):
        M, I = getattr(exact, name), getattr(integ, name)
        assert np.abs(M - I).max() <= 1e-9 * max(1.0, np.abs(M).max()), name


def test_dss_keeps_input_decoupling_and_d_does_not():
    model = continuous_model(load_scenario("scenario1"))
    dss, d = discretize(model, "Dss"), discretize(model, "D")
    off_block = np.ones(dss.B.shape, dtype=bool)
    for i in range(4):
        off_block[4 * i : 4 * i + 4, i] = False
    assert np.all(dss.B[off_block] == 0) and np.all(dss.L[off_block] == 0)
    assert np.abs(d.B[off_block]).max() > 1e-4


def test_unknown_scheme_is_refused():
    with pytest.raises(PnsmpcError, match=r"expected one of D, Dss, found 'ZOH'") as info:
        discretize(continuous_model(load_scenario(1)), "ZOH")
    assert isinstance(info.value, ValueError)


def _dss_over_all_states(A: np.ndarray, B: np.ndarray, L: np.ndarray, Ts: float):
    # the previous implementation: area i's exponential takes every other state as a held input
    n, m = B.shape
    Ad, Bd, Ld = np.zeros((n, n)), np.zeros((n, m)), np.zeros((n, m))
    for i in range(m):
        rows = slice(4 * i, 4 * i + 4)
        off = np.ones(n, dtype=bool)
        off[rows] = False
        G = np.hstack([B[rows, i : i + 1], L[rows, i : i + 1], A[rows][:, off]])
        aug = np.zeros((4 + G.shape[1], 4 + G.shape[1]))
        aug[:4, :4] = A[rows, rows]
        aug[:4, 4:] = G
        E = scipy.linalg.expm(aug * Ts)
        Ad[rows, rows] = E[:4, :4]
        Ad[np.ix_(np.arange(n)[rows], np.flatnonzero(off))] = E[:4, 6:]
        Bd[rows, i] = E[:4, 4]
        Ld[rows, i] = E[:4, 5]
    return Ad, Bd, Ld


@pytest.mark.parametrize("net", [load_scenario(s) for s in SCENARIOS] + [synthetic_network(20, seed=3)],
                         ids=lambda n: n.name)
def test_neighbour_only_dss_equals_full_computation(net):
    model = continuous_model(net)
    dss = discretize(model, "Dss", net.Ts)
    assert dss.partition is not None and dss.partition.kind == "Dss"
    full = _dss_over_all_states(model.A, model.B, model.L, net.Ts)
    for name, X in zip("ABL", full):
        np.testing.assert_allclose(getattr(dss, name), X, rtol=0, atol=1e-14, err_msg=name)
        np.testing.assert_array_equal(getattr(dss, f"{name}_sparse").toarray(), getattr(dss, name), err_msg=name)


def test_discrete_model_needs_matrices_or_a_partition():
    with pytest.raises(PnsmpcError, match="expected A, B and L, or a partition"):
        DiscreteModel(np.eye(4), None, None, 1.0, "D")
    d = discretize(continuous_model(load_scenario(2)), "D")
    assert d.partition is None and d.n_states == 20 and d.n_areas == 5
    np.testing.assert_array_equal(d.A_sparse.toarray(), d.A)


def test_partitioned_dss_steps_without_dense_matrices():
    net = synthetic_network(20, seed=3)
    dss = discretize(continuous_model(net), "Dss", net.Ts)
    rng = np.random.default_rng(2)
    x, u, w = rng.normal(size=80), rng.normal(size=20), rng.normal(size=20)
    nxt = dss.step(x, u, w)
    assert dss._dense is None  # the step used the sparse matrices
    np.testing.assert_allclose(nxt, dss.A @ x + dss.B @ u + dss.L @ w, rtol=0, atol=1e-14)


@pytest.mark.parametrize("net", [load_scenario(s) for s in SCENARIOS] + [synthetic_network(20, seed=3)],
                         ids=lambda n: n.name)
def test_sparse_exact_plant_equals_the_dense_exact_plant(net):
    model = continuous_model(net)
    dense, sparse = make_plant(model, "exact", net.Ts), make_plant(model, "exact_sparse", net.Ts)
    rng = np.random.default_rng(3)
    x = np.zeros(net.n_states)
    for k in range(20):  # a trajectory with random held inputs and loads
        u, w = 0.1 * rng.normal(size=net.n_areas), 0.1 * rng.normal(size=net.n_areas)
        x_next = dense.step(x, u, w)
        np.testing.assert_allclose(sparse.step(x, u, w), x_next, rtol=0, atol=1e-14 * max(1.0, np.abs(x_next).max()))
        x = x_next
    assert np.abs(x).max() > 1e-2  # the comparison was not between zeros


def test_unknown_plant_kind_is_refused():
    with pytest.raises(PnsmpcError, match="plant: expected one of exact, cvodes, exact_sparse, found 'euler'") as info:
        make_plant(continuous_model(load_scenario(1)), "euler")
    assert isinstance(info.value, ValueError)
