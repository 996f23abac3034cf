"""Tests of the generic terminal-ingredient designer :mod:`lmi`.

Reference values come ONLY from ``tests/data/hycon2_reference.npz`` (written by
``tests/derive_reference.py`` from the benchmark's ``dataSim.mat`` files): the arrays
``<scenario>/<disc>_<mpc>/{A,B,Q,R,S,load}``; the reference log det S of a case is
``slogdet`` of its stored ``S`` (MPCfull files for structure "full", MPCdiag files for
"block"), e.g. 59.2086 for scenario1/D_MPCfull and 64.8926 for scenario1/D_MPCdiag.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

import lmi
from lmi.structure import block_masks

NPZ = Path(__file__).resolve().parent / "data" / "hycon2_reference.npz"
# u_max per area from the benchmark paper's Table 1 (areas 1..5); scenario 3 has areas
# 1, 2, 3, 5 in that order.
U_MAX = {
    "scenario1": [0.5, 0.65, 0.65, 0.55],
    "scenario2": [0.5, 0.65, 0.65, 0.55, 0.5],
    "scenario3": [0.5, 0.65, 0.65, 0.5],
}
CASES = [(s, d, st) for s in U_MAX for d in ("D", "Dss") for st in ("full", "block")]



@pytest.fixture(scope="module")
def npz():
    return np.load(NPZ)


def benchmark_problem(npz, scenario: str, disc: str, structure: str) -> dict:
    mpc = "MPCfull" if structure == "full" else "MPCdiag"
    key = f"{scenario}/{disc}_{mpc}/"
    A, B, Q, R = (npz[key + k] for k in "ABQR")
    M = B.shape[1]
    state_bound = np.full(4 * M, np.inf)
    state_bound[::4] = 0.1  # |dtheta_i| <= 0.1 (paper, Table 1)
    margin = np.abs(npz[key + "load"]).max(axis=0)  # room for u^O = dP_L
    kw = dict(state_bound=state_bound, input_bound=np.array(U_MAX[scenario]) - margin,
              structure=structure)
    if structure == "block":
        kw["partition"] = (np.full(M, 4), np.ones(M, dtype=int))
    ref_logdet = np.linalg.slogdet(npz[key + "S"])[1]
    return {"args": (A, B, Q, R), "kw": kw, "ref_logdet": ref_logdet, "M": M}


def assert_certified(d: lmi.TerminalDesign, tol: float = 1e-9) -> None:
    c = d.certificate
    assert c.passed, c.failures
    assert c.lyapunov_residual <= tol
    assert c.min_eig_S > 0
    assert c.spectral_radius < 1
    assert np.all(c.state_margins >= 0) and np.all(c.input_margins >= 0)
    # independent re-check of the Lyapunov inequality
    A, B, Q, R = d.extras["_problem"] if "_problem" in d.extras else (None,) * 4
    if A is not None:
        Acl = A + B @ d.K
        Mx = Acl.T @ d.S @ Acl - d.S + Q + d.K.T @ R @ d.K
        assert np.linalg.eigvalsh(0.5 * (Mx + Mx.T))[-1] <= tol * np.linalg.norm(d.S, 2)


def assert_block_exact(d: lmi.TerminalDesign, state_sizes, input_sizes) -> None:
    me, my = block_masks(np.asarray(state_sizes), np.asarray(input_sizes))
    assert np.all(d.S[~me] == 0.0)
    assert np.all(d.K[~my] == 0.0)
    assert np.array_equal(d.S, d.S.T)


@pytest.mark.parametrize("scenario,disc,structure", CASES)
def test_benchmark_designs(npz, scenario, disc, structure):
    p = benchmark_problem(npz, scenario, disc, structure)
    d = lmi.design_terminal(*p["args"], **p["kw"])
    d.extras["_problem"] = p["args"]
    assert_certified(d)
    if structure == "block":
        assert_block_exact(d, np.full(p["M"], 4), np.ones(p["M"], dtype=int))
    logdet = np.linalg.slogdet(d.S)[1]
    # requirement: relative 1e-3; we obtain |diff| <= ~1e-5 absolute (~2e-7 relative)
    assert abs(logdet - p["ref_logdet"]) <= 1e-3 * abs(p["ref_logdet"])
    assert abs(logdet - p["ref_logdet"]) <= 1e-4


def test_benchmark_full_is_riccati_solution(npz):
    """Finding: the benchmark's MPCfull S is the DARE solution (constraints inactive)."""
    for scenario in U_MAX:
        for disc in ("D", "Dss"):
            key = f"{scenario}/{disc}_MPCfull/"
            A, B, Q, R = (npz[key + k] for k in "ABQR")
            P = sla.solve_discrete_are(A, B, Q, R)
            S = npz[key + "S"]
            assert np.abs(P - S).max() <= 1e-7 * np.abs(S).max()


@pytest.mark.parametrize("scenario,disc", [("scenario3", "Dss")])
def test_benchmark_full_by_sdp(npz, scenario, disc):
    """The SDP path (no Riccati shortcut) reaches the same optimum, certified."""
    p = benchmark_problem(npz, scenario, disc, "full")
    d = lmi.design_terminal(*p["args"], **p["kw"], method="sdp")
    assert d.extras["method"] == "sdp"
    assert_certified(d)
    assert abs(np.linalg.slogdet(d.S)[1] - p["ref_logdet"]) <= 1e-4


# ----------------------------------------------------------------- generic systems
def random_system(seed: int, state_sizes, input_sizes, coupling: float = 0.05):
    """Seeded block system: unstable-ish subsystems, weakly coupled, each controllable."""
    rng = np.random.default_rng(seed)
    n, m = int(sum(state_sizes)), int(sum(input_sizes))
    A = coupling * rng.standard_normal((n, n))
    B = np.zeros((n, m))
    s0, i0 = np.cumsum([0, *state_sizes]), np.cumsum([0, *input_sizes])
    for k in range(len(state_sizes)):
        a, b, c, e = s0[k], s0[k + 1], i0[k], i0[k + 1]
        Ak = rng.standard_normal((b - a, b - a))
        A[a:b, a:b] = 1.1 * Ak / max(abs(np.linalg.eigvals(Ak)))
        B[a:b, c:e] = rng.standard_normal((b - a, e - c))
    G = rng.standard_normal((n, n))
    Q = G @ G.T / n + 0.1 * np.eye(n)
    Q = np.kron(np.eye(1), Q)
    R = np.diag(rng.uniform(0.5, 2.0, m))
    return A, B, Q, R


GENERIC = [
    (1, [3], [1], "full"),
    (2, [2, 3], [1, 1], "block"),
    (3, [3, 3, 2], [1, 1, 1], "block"),
    (4, [4, 4], [2, 1], "block"),
    (5, [6], [2], "full"),
]


@pytest.mark.parametrize("seed,ss,ii,structure", GENERIC)
def test_generic_random_systems(seed, ss, ii, structure):
    A, B, Q, R = random_system(seed, ss, ii)
    n, m = B.shape
    kw = {"structure": structure}
    if structure == "block":
        kw["partition"] = (ss, ii)
    # unconstrained full design by SDP equals the Riccati solution
    if structure == "full":
        d0 = lmi.design_terminal(A, B, Q, R, method="sdp")
        P = sla.solve_discrete_are(A, B, Q, R)
        assert abs(np.linalg.slogdet(d0.S)[1] - np.linalg.slogdet(P)[1]) <= 1e-5 * n
    free = lmi.design_terminal(A, B, Q, R, method="sdp", **kw)
    E = np.linalg.inv(free.S)
    # constraints tight enough to be active: half the unconstrained extent
    sb = 0.5 * np.sqrt(np.diag(E))
    ub = 0.5 * np.sqrt(np.diag(free.K @ E @ free.K.T))
    H = np.random.default_rng(seed).standard_normal((2, n))
    h = np.sqrt(np.einsum("ij,jk,ik->i", H, E, H))
    d = lmi.design_terminal(A, B, Q, R, state_bound=sb, input_bound=ub,
                            state_constraints=(H, h), **kw)
    d.extras["_problem"] = (A, B, Q, R)
    for des in (free, d):
        des.extras["_problem"] = (A, B, Q, R)
        assert_certified(des)
        if structure == "block":
            assert_block_exact(des, ss, ii)
    margins = np.concatenate([d.certificate.state_margins, d.certificate.input_margins])
    assert margins.min() <= 1e-4  # some constraint is active at the optimum
    assert np.linalg.slogdet(d.S)[1] > np.linalg.slogdet(free.S)[1]  # smaller ellipsoid


# ------------------------------------------------------------------------ errors
def small():
    return np.array([[1.2, 0.3], [0.0, 0.9]]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)


@pytest.mark.parametrize(
    "change,match",
    [
        (dict(B=np.ones((3, 1))), r"B must have shape \(2x\?\)"),
        (dict(Q=np.array([[1.0, 0.5], [0.0, 1.0]])), "Q must be symmetric"),
        (dict(Q=-np.eye(2)), "Q must be positive semidefinite"),
        (dict(R=np.zeros((1, 1))), "R must be positive definite"),
        (dict(A=np.ones((2, 3))), "A must be square"),
        (dict(A=np.array([[np.nan, 0], [0, 1]])), "A contains NaN"),
    ],
)
def test_bad_matrices(change, match):
    A, B, Q, R = small()
    args = dict(A=A, B=B, Q=Q, R=R)
    args.update(change)
    with pytest.raises(lmi.LmiInputError, match=match):
        lmi.design_terminal(args["A"], args["B"], args["Q"], args["R"])


def test_bad_options():
    A, B, Q, R = small()
    with pytest.raises(lmi.LmiInputError, match="structure must be"):
        lmi.design_terminal(A, B, Q, R, structure="diag")
    with pytest.raises(lmi.LmiInputError, match="needs partition"):
        lmi.design_terminal(A, B, Q, R, structure="block")
    with pytest.raises(lmi.LmiInputError, match=r"sum to \(3, 1\), expected \(n, m\) = \(2, 1\)"):
        lmi.design_terminal(A, B, Q, R, structure="block", partition=([1, 2], [1, 0]))
    with pytest.raises(lmi.LmiInputError, match="state_bound must have length 2"):
        lmi.design_terminal(A, B, Q, R, state_bound=[1.0])
    with pytest.raises(lmi.LmiInputError, match=r"state_constraints\[0\] must have shape"):
        lmi.design_terminal(A, B, Q, R, state_constraints=(np.ones((1, 3)), [1.0]))
    with pytest.raises(ValueError):  # LmiInputError is a ValueError
        lmi.design_terminal(A, B, Q, R, method="fast")


def test_infeasible_designs():
    A, B, Q, R = small()
    with pytest.raises(lmi.LmiInfeasibleError, match="state_bound"):
        lmi.design_terminal(A, B, Q, R, state_bound=[0.0, np.inf])
    with pytest.raises(lmi.LmiInfeasibleError, match="input_bound"):
        lmi.design_terminal(A, B, Q, R, input_bound=[-1.0])
    # unstable mode 1.2 not controllable
    with pytest.raises(lmi.LmiInfeasibleError, match="not stabilizable"):
        lmi.design_terminal(np.diag([1.2, 0.5]), np.array([[0.0], [1.0]]), Q, R)
    # decentralized fixed mode: subsystem 1 (mode 1.5) has no input of its own
    Ab = np.array([[1.5, 1.0], [0.0, 0.5]])
    with pytest.raises(lmi.LmiInfeasibleError, match="infeasible"):
        lmi.design_terminal(Ab, B, Q, R, structure="block", partition=([1, 1], [0, 1]))


def test_never_returns_unverified(monkeypatch):
    A, B, Q, R = random_system(7, [3, 3], [1, 1])
    part = ([3, 3], [1, 1])
    # an iteration-limited solve is not accepted as a design
    with pytest.raises(lmi.LmiNumericalError, match="could not certify"):
        lmi.design_terminal(A, B, Q, R, structure="block", partition=part,
                            solver_options={"max_iter": 2})
    # a solver claiming "optimal" with a wrong answer is caught by the certificate
    import lmi.design as design_mod

    real = design_mod.solve_scaled

    def corrupt(*args, **kwargs):
        raw = real(*args, **kwargs)
        raw.E = 1.5 * raw.E  # 50% too large an ellipsoid: Lyapunov inequality fails
        return raw

    monkeypatch.setattr(design_mod, "solve_scaled", corrupt)
    with pytest.raises(lmi.LmiNumericalError, match="Lyapunov residual"):
        lmi.design_terminal(A, B, Q, R, structure="block", partition=part)


def test_certificate_detects_bad_design():
    A, B, Q, R = small()
    d = lmi.design_terminal(A, B, Q, R, state_bound=[1.0, 1.0])
    H = np.eye(2)
    ok = lmi.certify(A, B, Q, R, d.S, d.K, H, np.zeros((0, 1)))
    assert ok.passed
    bad = lmi.certify(A, B, Q, R, 0.9 * d.S, d.K, H, np.zeros((0, 1)))
    assert not bad.passed and any("Lyapunov" in f for f in bad.failures)
    wide = lmi.certify(A, B, Q, R, d.S, d.K, H, np.zeros((0, 1)), level=4.0 * d.certificate.max_level)
    assert not wide.passed and any("state constraint" in f for f in wide.failures)


def test_repair_small_failure_and_refuse_large():
    """A narrowly failing S is repaired (and re-verified); a clearly wrong one is not."""
    from lmi._validate import validate
    from lmi.repair import certify_repaired

    A, B, _, R = small()
    Q = np.diag([1.0, 1e-8])  # badly scaled weight
    d = lmi.design_terminal(A, B, Q, R)
    prob = validate(A, B, Q, R, None, None, None, None, "full", None)
    for eps in (1e-10, 1e-8):  # S too small by eps: positive residual ~eps
        S, cert, rep = certify_repaired(prob, np.linalg.inv(d.S * (1 - eps)), d.K, 1e-9)
        assert cert.passed and cert.lyapunov_max_eig <= 0 and rep["kind"] != "none"
        assert 0 < rep["logdet_change"] <= 2 * 1e-6
    S, cert, rep = certify_repaired(prob, np.linalg.inv(d.S * (1 - 1e-3)), d.K, 1e-9)
    assert not cert.passed and rep["kind"] == "none"


@pytest.mark.parametrize("seed", [3, 6, 42])
def test_generic_badly_scaled(seed):
    """Q with eigenvalues over ~12 decades and random bounds: certified or typed error.

    Seeds from a 60-system stress run of the same generator in which they hit solver
    NumericalError (with qdldl) or needed the Lyapunov-shift repair; here the random
    bounds are always imposed.
    """
    r = np.random.default_rng(seed)
    nb = r.integers(1, 4)
    ss, ii = list(r.integers(1, 5, nb)), list(r.integers(0, 3, nb))
    if sum(ii) == 0:
        ii[0] = 1
    A, B, Q, R = random_system(seed, ss, ii, r.choice([0.0, 0.05, 0.3]))
    D = np.diag(10.0 ** r.uniform(-3, 3, len(Q)))
    Q = D @ Q @ D
    n, m = B.shape
    for structure in ("full", "block"):
        kw = {"structure": structure, "method": "sdp",
              "state_bound": 10.0 ** r.uniform(-2, 0, n),
              "input_bound": 10.0 ** r.uniform(-2, 0, m)}
        if structure == "block":
            kw["partition"] = (ss, ii)
        try:
            d = lmi.design_terminal(A, B, Q, R, **kw)
        except lmi.LmiInfeasibleError as exc:
            assert structure == "block" and "infeasible" in str(exc)
            continue
        d.extras["_problem"] = (A, B, Q, R)
        assert_certified(d)
        if structure == "block":
            assert_block_exact(d, ss, ii)


DOUBLE_INTEGRATOR = (np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.0], [1.0]]))


@pytest.mark.parametrize("Q", [np.zeros((2, 2)), np.diag([0.0, 1.0])], ids=["Q=0", "x1 unseen"])
def test_unbounded_volume_is_the_documented_error(Q):
    A, B = DOUBLE_INTEGRATOR
    for kw in ({}, {"method": "sdp"}, {"structure": "block", "partition": ([2], [1])}):
        with pytest.raises(lmi.LmiInputError, match=r"^the ellipsoid volume is unbounded: .*mode 1 of A is not "
                                                      r"seen by Q"):
            lmi.design_terminal(A, B, Q, np.eye(1), **kw)
    # a singular Q that sees every mode bounds the volume: the Riccati solution, certified
    d = lmi.design_terminal(A, B, np.diag([1.0, 0.0]), np.eye(1))
    P = sla.solve_discrete_are(A, B, np.diag([1.0, 0.0]), np.eye(1))
    assert d.certificate.passed and np.allclose(d.S, P, rtol=1e-8)


def test_badly_scaled_stabilizable_system_is_a_numerical_failure():
    A, B = DOUBLE_INTEGRATOR
    with pytest.raises(lmi.LmiNumericalError, match=r"^the full design exists \(\(A, B\) is stabilizable .* "
                                                      r"badly scaled .*spectral radius of A 1e\+06"):
        lmi.design_terminal(1e6 * A, B, np.eye(2), np.eye(1), input_bound=[1.0])


def test_no_warning_reaches_the_user():
    # this design used to print cvxpy's "Solution may be inaccurate" UserWarning, scipy's
    # LinAlgWarning and an overflow RuntimeWarning of the certificate
    A, B = DOUBLE_INTEGRATOR
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        d = lmi.design_terminal(1e4 * A, B, np.eye(2), np.eye(1), input_bound=[1.0], method="sdp")
        with pytest.raises(lmi.LmiNumericalError):
            lmi.design_terminal(1e6 * A, B, np.eye(2), np.eye(1), input_bound=[1.0])
    assert d.certificate.passed
    assert [f"{w.category.__name__}: {w.message}" for w in caught] == []
