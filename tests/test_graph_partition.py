"""Coupling graph and partitioned model: queries vs brute force, round trips, M = 1000 pipeline."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import SCENARIOS
from scipy.sparse.csgraph import connected_components

from pnsmpc import NetworkError, continuous_model, discretize, load_scenario, read_network, write_network
from pnsmpc.errors import ModelError, PnsmpcError
from pnsmpc.model.discretize import zoh
from pnsmpc.model.partitioned import AreaBlocks, PartitionedModel
from pnsmpc.network.graph import CouplingGraph
from pnsmpc.network.network import Area, Network, TieLine
from pnsmpc.network.synthetic import ring_chords_edges, synthetic_network


def _networks():
    return [load_scenario(s) for s in SCENARIOS] + [
        synthetic_network(20, seed=3), synthetic_network(30, "grid", seed=1)]


def _brute_neighbours(net: Network, index: int) -> list[tuple[int, float]]:
    # brute force: an O(E) scan over the tie list, by ids
    ids = [a.id for a in net.areas]
    out = []
    for t in net.ties:
        a, b = ids.index(t.between[0]), ids.index(t.between[1])
        if a == index:
            out.append((b, t.P))
        elif b == index:
            out.append((a, t.P))
    return out


def _states(net_or_ids, area_ids) -> np.ndarray:
    pos = [net_or_ids.index(a) for a in area_ids]
    return np.concatenate([np.arange(4 * k, 4 * k + 4) for k in sorted(pos)])


# -- coupling graph -------------------------------------------------------------------------------
@pytest.mark.parametrize("net", _networks(), ids=lambda n: n.name)
def test_neighbour_queries_equal_brute_force_scan(net):
    g = net.graph
    for i in range(net.n_areas):
        assert list(g.neighbours(i)) == _brute_neighbours(net, i)
        assert net.neighbours(i) == _brute_neighbours(net, i)
        assert [(net.area_ids[j], P) for j, P in _brute_neighbours(net, i)] == list(g.neighbour_ids(net.area_ids[i]))
    ids = [a.id for a in net.areas]
    assert net.tie_indices() == [(ids.index(t.between[0]), ids.index(t.between[1]), t.P) for t in net.ties]
    assert [net.area_index(a) for a in ids] == list(range(net.n_areas))


def test_unknown_area_id_is_a_network_error():
    net = load_scenario("scenario2")
    with pytest.raises(NetworkError, match=r"found unknown id 42") as info:
        net.area_index(42)
    assert isinstance(info.value, ValueError)
    with pytest.raises(NetworkError, match=r"position in \[0, 5\), found 5"):
        net.graph.neighbours(5)


def test_graph_constructor_refuses_bad_ties():
    with pytest.raises(NetworkError, match=r"tie\[1\]: expected ids of existing areas, found unknown id 5"):
        CouplingGraph([1, 2], [(1, 5, 1.0)])
    with pytest.raises(NetworkError, match=r"tie\[2\]: expected two distinct areas"):
        CouplingGraph([1, 2], [(1, 2, 1.0), (2, 2, 1.0)])
    with pytest.raises(NetworkError, match=r"tie\[1\]\.P: expected a finite number > 0, found -1.0"):
        CouplingGraph([1, 2], [(1, 2, -1.0)])
    with pytest.raises(NetworkError, match=r"at most one tie per pair"):
        CouplingGraph([1, 2], [(1, 2, 1.0), (2, 1, 2.0)])
    with pytest.raises(NetworkError, match=r"unique ids, found 1 again"):
        CouplingGraph([1, 1], [])


def test_remove_and_add_area():
    net = synthetic_network(20, seed=3)
    g = net.graph
    gone = net.area_ids[5]
    h = g.remove_area(gone)
    assert gone not in h and h.n_areas == 19
    assert h.area_ids == tuple(a for a in net.area_ids if a != gone)
    # the same as the graph of the network without that area and its ties, built from scratch
    sub = Network(name="sub", areas=tuple(a for a in net.areas if a.id != gone),
                  ties=tuple(t for t in net.ties if gone not in t.between))
    for i in range(sub.n_areas):
        assert list(h.neighbours(i)) == _brute_neighbours(sub, i)
    # adding it back (appended last) with its ties restores every neighbour set, by id
    back = h.add_area(gone, {j: P for j, P in g.neighbour_ids(gone)})
    assert back.area_ids[-1] == gone
    for a in net.area_ids:
        assert sorted(back.neighbour_ids(a)) == sorted(g.neighbour_ids(a))
    assert g.n_areas == 20 and gone in g  # the original is unchanged
    with pytest.raises(NetworkError, match="expected a new area id, found existing id 1"):
        g.add_area(1)
    with pytest.raises(NetworkError, match="unknown id 99"):
        h.add_area(gone, {99: 1.0})
    with pytest.raises(NetworkError, match="unknown id 99"):
        g.remove_area(99)


def _scipy_components(g: CouplingGraph) -> set[frozenset[int]]:
    M = g.n_areas
    ij = np.array([(i, j) for i, j, _ in g.tie_indices()]).reshape(-1, 2)
    adj = sp.coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(M, M))
    _, labels = connected_components(adj, directed=False)
    return {frozenset(g.area_ids[k] for k in np.flatnonzero(labels == c)) for c in set(labels)}


def test_components_match_scipy_and_find_isolated_areas():
    net = synthetic_network(30, "grid", seed=1)
    g = net.graph
    assert g.is_connected() and g.components() == (net.area_ids,)
    # cut every tie of area 1 (a corner of the grid): it becomes a component of its own
    h = CouplingGraph(net.area_ids, [t for t in g.ties if 1 not in t[:2]])
    assert (1,) in h.components() and not h.is_connected()
    # a grid minus a column-cut is in pieces: compare with scipy's connected components
    cut = CouplingGraph(net.area_ids, [t for t in g.ties if not ({t[0], t[1]} & {3, 9, 15, 21, 27})])
    comps = cut.components()
    assert {frozenset(c) for c in comps} == _scipy_components(cut)
    assert len(comps) > 2
    assert [c[0] for c in comps] == sorted((c[0] for c in comps), key=net.area_index)
    assert sorted(a for c in comps for a in c) == sorted(net.area_ids)


def test_subgraph_and_boundary_ties():
    net = synthetic_network(20, seed=3)
    keep = [net.area_ids[k] for k in (11, 2, 7, 3, 15, 16)]
    sg = net.graph.subgraph(keep)
    assert sg.area_ids == tuple(sorted(keep, key=net.area_index))
    inside = set(keep)
    assert list(sg.ties) == [(t.between[0], t.between[1], t.P) for t in net.ties if set(t.between) <= inside]
    bt = net.graph.boundary_ties(keep)
    expected = [(t.between[0], t.between[1], t.P) if t.between[0] in inside else (t.between[1], t.between[0], t.P)
                for t in net.ties if len(set(t.between) & inside) == 1]
    assert list(bt) == expected and len(bt) > 0
    with pytest.raises(NetworkError, match="unique ids, found 3 again"):
        net.graph.subgraph([3, 3])


# -- partitioned model ----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["continuous", "Dss"])
@pytest.mark.parametrize("net", _networks(), ids=lambda n: n.name)
def test_partition_assembles_the_global_matrices(net, kind):
    cont = continuous_model(net)
    model = cont if kind == "continuous" else discretize(cont, "Dss", net.Ts)
    pm = model.partition
    assert pm.kind == kind and pm.area_ids == net.area_ids and pm.angle_only()
    A, B, L = pm.assemble(sparse=False)
    As, Bs, Ls = pm.assemble()
    assert all(sp.issparse(X) for X in (As, Bs, Ls))
    np.testing.assert_array_equal(As.toarray(), A)
    # the blocks, re-cut from the dense matrices along the graph, are the same blocks
    again = PartitionedModel.from_dense(model.A, model.B, model.L, net.graph, kind)
    for b, c in zip(pm.blocks, again.blocks):
        assert b.area_id == c.area_id and list(b.A_ij) == list(c.A_ij)
        for X, Y in [(b.A_ii, c.A_ii), (b.B_i, c.B_i), (b.L_i, c.L_i), *zip(b.A_ij.values(), c.A_ij.values())]:
            np.testing.assert_array_equal(X, Y)
    for name, X in zip("ABL", (A, B, L)):
        np.testing.assert_array_equal(X, getattr(model, name), err_msg=name)
    # area i's rows from its own data and its neighbours' angles only
    rng = np.random.default_rng(0)
    x, u, w = rng.normal(size=net.n_states), rng.normal(size=net.n_areas), rng.normal(size=net.n_areas)
    full = model.A @ x + model.B @ u + model.L @ w
    for i in range(net.n_areas):
        r = slice(4 * i, 4 * i + 4)
        local = pm.A_ii(i) @ x[r] + pm.B_i(i)[:, 0] * u[i] + pm.L_i(i)[:, 0] * w[i] \
            + pm.theta_coupling(i) @ x[pm.theta_columns(i)]
        np.testing.assert_allclose(local, full[r], rtol=0, atol=1e-14)
        assert pm.neighbours(i) == tuple(j for j, _ in net.neighbours(i))


@pytest.mark.parametrize("kind", ["continuous", "Dss"])
def test_restrict_round_trip(kind):
    net = synthetic_network(20, seed=3)
    pm = PartitionedModel.from_network(net, kind)
    A, B, L = pm.assemble(sparse=False)
    keep = [net.area_ids[k] for k in (11, 2, 7, 3, 15, 16)]
    sub = pm.restrict(keep)
    rows = _states(net.graph, keep)
    cols = np.array(sorted(net.area_index(a) for a in keep))
    As, Bs, Ls = sub.assemble(sparse=False)
    np.testing.assert_array_equal(As, A[np.ix_(rows, rows)])
    np.testing.assert_array_equal(Bs, B[np.ix_(rows, cols)])
    np.testing.assert_array_equal(Ls, L[np.ix_(rows, cols)])
    assert sorted(sub.dropped) == sorted((a, b) for a, b, _ in net.graph.boundary_ties(keep))
    everything = pm.restrict(reversed(net.area_ids))
    assert everything.dropped == ()
    for X, Y in zip(everything.assemble(sparse=False), (A, B, L)):
        np.testing.assert_array_equal(X, Y)
    with pytest.raises(NetworkError, match="unknown id 77"):
        pm.restrict([1, 77])


def test_from_dense_refuses_the_D_discretization():
    net = load_scenario("scenario1")
    d = discretize(continuous_model(net), "D")
    with pytest.raises(ModelError, match="outside the area blocks"):
        PartitionedModel.from_dense(d.A, d.B, d.L, net.graph, "Dss")
    with pytest.raises(ModelError, match=r"A has shape \(4, 4\) but should be \(16, 16\) for 4 areas") as info:
        PartitionedModel.from_dense(d.A[:4, :4], d.B, d.L, net.graph, "Dss")
    assert isinstance(info.value, PnsmpcError) and isinstance(info.value, ValueError)
    with pytest.raises(ModelError, match=r"area 1: B_i has shape \(4,\) but should be \(4, 1\)"):
        AreaBlocks(1, np.eye(4), np.zeros(4), np.zeros((4, 1)), {})
    with pytest.raises(ModelError, match="kind: expected one of continuous, Dss, found 'D'"):
        PartitionedModel((), "D")


def test_isolated_area_has_no_couplings():
    areas = tuple(Area(id=i, H=5.0 + i, R=0.05, D=0.8, Tt=0.5, Tg=0.2, u_max=0.5) for i in (7, 3, 9))
    net = Network(name="two_and_one", areas=areas, ties=(TieLine((7, 3), 1.5),))
    pm = PartitionedModel.from_network(net, "Dss")
    assert pm.A_ij(2) == {} and pm.theta_coupling(2).shape == (4, 0) and pm.theta_columns(2).size == 0
    assert list(pm.A_ij(0)) == [1] and list(pm.A_ij(1)) == [0]


# -- large networks ---------------------------------------------------------------------------------
def test_m1000_pipeline_is_sparse(tmp_path):
    net0 = synthetic_network(1000, seed=0)
    path = tmp_path / "m1000.toml"
    write_network(net0, path)
    net = read_network(path)
    assert net.n_areas == 1000 and len(net.ties) == len(net0.ties)
    M, E = net.n_areas, len(net.ties)
    cont = continuous_model(net)
    # per area: 8 nonzeros of A_ii (the angle row needs a tie), 2 per tie (one each way)
    assert cont.A_sparse.nnz == 8 * M + 2 * E
    dss = discretize(cont, "Dss", net.Ts)
    As = dss.A_sparse
    assert As.nnz <= 16 * M + 8 * E and dss.B_sparse.nnz <= 4 * M and dss.L_sparse.nnz <= 4 * M
    # no dense n x n matrix was built along the way
    assert "A" not in vars(cont) and dss._dense is None
    # spot check: one area's rows against its own small exact hold, from the continuous blocks
    i = 321
    pm = cont.partition
    cols = pm.theta_columns(i)
    rows = slice(4 * i, 4 * i + 4)
    block = As[rows].toarray()
    Aii, Gd = zoh(pm.A_ii(i), np.hstack([pm.B_i(i), pm.L_i(i), pm.theta_coupling(i)]), net.Ts)
    np.testing.assert_array_equal(block[:, rows], Aii)
    np.testing.assert_array_equal(block[:, cols], Gd[:, 2:])
    others = np.setdiff1d(np.arange(4 * M), np.r_[np.arange(4 * i, 4 * i + 4), cols])
    assert not np.any(block[:, others])


def _ring_chords_by_listing(M, n_chords, rng):
    # brute force: list every candidate pair, draw indices into the list
    ring = [(0, 1)] if M == 2 else [(min(i, (i + 1) % M), max(i, (i + 1) % M)) for i in range(M)]
    on_ring = set(ring)
    candidates = [(i, j) for i in range(M) for j in range(i + 1, M) if (i, j) not in on_ring]
    picked = rng.choice(len(candidates), size=n_chords, replace=False) if n_chords else []
    return ring + sorted(candidates[int(k)] for k in picked), len(candidates)


@pytest.mark.parametrize("M", [2, 3, 4, 5, 8, 13, 40])
def test_ring_chords_equal_the_listing_of_all_pairs(M):
    _, n_max = _ring_chords_by_listing(M, 0, np.random.default_rng(0))
    for n in sorted({0, min(1, n_max), n_max // 3, n_max}):
        for seed in range(3):
            expected, _ = _ring_chords_by_listing(M, n, np.random.default_rng(seed))
            assert ring_chords_edges(M, n, np.random.default_rng(seed)) == expected
    with pytest.raises(NetworkError, match=f"expected at most {n_max} chords for M={M}, found {n_max + 1}"):
        ring_chords_edges(M, n_max + 1, np.random.default_rng(0))
