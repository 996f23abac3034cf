"""The one-sided rows of a ParametricQp as an index map (the memory-lean form used at large M)
against the dense rows written out row by row, and the conic plugin built at the first QP solve.

The index map and the dense form must give the same numbers bit for bit: the laws, the
active-set detection and therefore every controller answer are the same in both.
"""

from __future__ import annotations

import numpy as np
import pytest

from pnsmpc import continuous_model, discretize
from pnsmpc.control import centralized
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.network.synthetic import synthetic_network
from pnsmpc.qp.active_set import ActiveSetMap
from pnsmpc.qp.parametric import OneSidedRows, ParametricQp


def condensed_qp(M: int = 6, seed: int = 2) -> ParametricQp:
    net = synthetic_network(M, "ring_chords", seed=seed, Tsim=20)
    mod = discretize(continuous_model(net), "Dss", net.Ts)
    pb = MpcProblem.for_power_network(mod.A, mod.B, mod.L, theta_max=net.theta_max, u_max=net.u_max, N=6)
    return build_condensed(pb).qp


def mixed_qp() -> ParametricQp:
    """Bounds and rows with one, two or no finite sides."""
    rng = np.random.default_rng(0)
    nz, ng, nth = 5, 4, 3
    H = np.eye(nz) * 2.0
    return ParametricQp(H=H, F=rng.standard_normal((nz, nth)),
                        lbz=np.array([-1.0, -np.inf, -2.0, -np.inf, 0.0]),
                        ubz=np.array([1.0, 3.0, np.inf, np.inf, 0.5]),
                        A=rng.standard_normal((ng, nz)), lba=np.array([-1.0, -np.inf, -np.inf, 0.0]),
                        uba=np.array([2.0, 1.0, np.inf, np.inf]), Ath=rng.standard_normal((ng, nth)))


def dense_reference(qp: ParametricQp):
    """Ain, b0, bth, source, sign written out constraint by constraint (upper, then lower side)."""
    a, b0, bth, src, sign = [], [], [], [], []
    eye = np.eye(qp.nz)
    for j in range(qp.nz):
        for s, bound in ((1.0, qp.ubz[j]), (-1.0, -qp.lbz[j])):
            if np.isfinite(bound):
                a.append(s * eye[j]); b0.append(bound); bth.append(np.zeros(qp.nth)); src.append(j); sign.append(s)
    for i in range(qp.ng):
        for s, bound in ((1.0, qp.uba[i]), (-1.0, -qp.lba[i])):
            if np.isfinite(bound):
                a.append(s * qp.A[i]); b0.append(bound); bth.append(s * qp.Ath[i]); src.append(qp.nz + i)
                sign.append(s)
    return (np.array(a).reshape(-1, qp.nz), np.array(b0), np.array(bth).reshape(-1, qp.nth),
            np.array(src), np.array(sign))


def as_map(qp: ParametricQp) -> OneSidedRows:
    r = qp.rows
    return OneSidedRows(qp.A, qp.Ath, r.b0, r.n_bound, r.source, r.sign, dense_bytes=0)


def bits(a: np.ndarray) -> tuple:
    return a.shape, np.ascontiguousarray(a).tobytes()


@pytest.mark.parametrize("make", [mixed_qp, condensed_qp], ids=["mixed", "condensed"])
def test_rows_index_map_equals_the_dense_rows_bit_for_bit(make):
    qp = make()
    Ain, b0, bth, src, sign = dense_reference(qp)
    dense, lean = qp.rows, as_map(qp)
    assert dense.dense and not lean.dense
    assert bits(dense.b0) == bits(b0) and list(dense.source) == list(src) and bits(dense.sign) == bits(sign)
    assert dense.n_bound == int(np.sum(src < qp.nz))
    rng = np.random.default_rng(1)
    z, theta = rng.standard_normal(qp.nz), rng.standard_normal(qp.nth)
    Mz = rng.standard_normal((qp.nz, qp.nth + 1))
    idx = np.sort(rng.choice(len(b0), min(7, len(b0)), replace=False))
    ref_map = np.hstack((bth, b0[:, None])) - Ain @ Mz
    for rows in (dense, lean):
        assert bits(rows.Ain) == bits(Ain) and bits(rows.bth) == bits(bth)
        assert bits(rows.take(idx)[0]) == bits(Ain[idx]) and bits(rows.take(idx)[1]) == bits(bth[idx])
        assert bits(rows.slack(z, theta, idx)) == bits(b0[idx] + bth[idx] @ theta - Ain[idx] @ z)
        np.testing.assert_allclose(rows.slack(z, theta), b0 + bth @ theta - Ain @ z, rtol=0, atol=1e-13)
        np.testing.assert_allclose(rows.product(Mz), Ain @ Mz, rtol=0, atol=1e-13)
        np.testing.assert_allclose(rows.slack_map(Mz), ref_map, rtol=0, atol=1e-13)


def test_laws_on_the_index_map_equal_the_dense_laws():
    qp = condensed_qp()
    lean_qp = ParametricQp(H=qp.H, F=qp.F, lbz=qp.lbz, ubz=qp.ubz, A=qp.A, lba=qp.lba, uba=qp.uba,
                           Ath=qp.Ath, Aeq=qp.Aeq, beq=qp.beq, Eeq=qp.Eeq)
    lean_qp.__dict__["rows"] = as_map(qp)  # the cached property, as a large QP would have it
    n_bound = qp.rows.n_bound
    for W in ((), (0, 3), (1, n_bound + 3), (0, 5, n_bound + 2)):
        a, b = ActiveSetMap(qp).law(W), ActiveSetMap(lean_qp).law(W)
        assert a is not None and b is not None
        k = qp.nz + qp.ne
        assert bits(a.Pc[:k]) == bits(b.Pc[:k]) and a.res_bound == b.res_bound  # z and nu: same bits
        np.testing.assert_allclose(a.Pc, b.Pc, rtol=0, atol=1e-12)


def test_daqp_is_built_at_the_first_qp_solve(monkeypatch):
    net = synthetic_network(6, "ring_chords", seed=2, Tsim=20)
    mod = discretize(continuous_model(net), "Dss", net.Ts)
    pb = MpcProblem.for_power_network(mod.A, mod.B, mod.L, theta_max=net.theta_max, u_max=net.u_max, N=6)
    small = CentralizedMpc(pb)  # 96 soft variables: plugin and soft re-solve built at construction
    assert small.qp_solver._backend is not None and small._soft is not None
    # above SOFT_VERIFIED_MAX_VARIABLES soft variables (nz + ng + ne) both wait for a need
    monkeypatch.setattr(centralized, "SOFT_VERIFIED_MAX_VARIABLES", small.qp.nz + small.qp.ng + small.qp.ne - 1)
    ctrl = CentralizedMpc(pb)
    assert ctrl.qp_solver._backend is None and ctrl._soft is None
    x, load = np.zeros(pb.n), np.zeros(pb.p)
    st = ctrl.step(x, load)  # the unconstrained law answers at the equilibrium
    assert (st.status, st.path) == ("optimal", "active_set_map") and ctrl.qp_solver._backend is None
    ctrl.reset()  # nothing to reset in an unbuilt plugin
    assert ctrl.qp_solver._backend is None
    load[0] = 0.9 * net.u_max[0]  # an active input bound: no cached law answers
    st = ctrl.step(x, load)
    assert (st.status, st.path) == ("optimal", "qp")
    backend = ctrl.qp_solver._backend
    assert backend is not None and ctrl.backend is backend
    ctrl.reset()
    assert ctrl.qp_solver._backend is backend  # reset keeps the instance, forgets its warm start
    assert backend._warm is None
    assert ctrl.step(x, load).path == "qp"
