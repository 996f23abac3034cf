"""Tests of the glue :func:`pnsmpc.mpc.terminal.design_terminal_ingredients`.

References come only from ``tests/data/hycon2_reference.npz`` (see
``tests/derive_reference.py``): A, B, Q, R, load and the stored S of
``<scenario>/<disc>_MPCfull`` (structure "full") and ``<scenario>/<disc>_MPCdiag``
(structure "diag"). u_max per area: paper Table 1, (0.5, 0.65, 0.65, 0.55, 0.5) for areas
1..5; scenario 3 holds areas 1, 2, 3, 5.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import lmi
from pnsmpc.mpc.terminal import design_terminal_ingredients

NPZ = Path(__file__).resolve().parent / "data" / "hycon2_reference.npz"
U_MAX = {"scenario2": [0.5, 0.65, 0.65, 0.55, 0.5], "scenario3": [0.5, 0.65, 0.65, 0.5]}


@pytest.fixture(scope="module")
def npz():
    return np.load(NPZ)


def _case(npz, scenario, disc, structure):
    key = f"{scenario}/{disc}_{'MPCfull' if structure == 'full' else 'MPCdiag'}/"
    A, B, Q, R = (npz[key + k] for k in "ABQR")
    M = B.shape[1]
    return (A, B, Q, R, np.full(M, 0.1), np.array(U_MAX[scenario])), npz[key + "load"], npz[key + "S"]


@pytest.mark.parametrize("scenario,disc,structure",
                         [("scenario2", "D", "full"), ("scenario3", "D", "diag")])
def test_glue_reproduces_benchmark(npz, scenario, disc, structure):
    args, load, S_ref = _case(npz, scenario, disc, structure)
    margin = np.abs(load).max(axis=0)
    d = design_terminal_ingredients(*args, structure, input_margin=margin)
    d0 = design_terminal_ingredients(*args, structure)  # default margin
    ref = np.linalg.slogdet(S_ref)[1]
    for des in (d, d0):
        assert des.certificate.passed
        assert abs(np.linalg.slogdet(des.S)[1] - ref) <= 1e-4
    # the benchmark's constraints are inactive: the margin does not change S
    assert np.allclose(d.S, d0.S, rtol=1e-4, atol=1e-6 * np.abs(d.S).max())
    if structure == "diag":
        M = args[1].shape[1]
        off = ~np.kron(np.eye(M, dtype=bool), np.ones((4, 4), dtype=bool))
        assert np.all(d.S[off] == 0) and np.all(d.K[~np.kron(np.eye(M, dtype=bool), np.ones((1, 4), dtype=bool))] == 0)


def test_glue_theta_is_state_4i(npz):
    args, _, _ = _case(npz, "scenario3", "D", "full")
    A, B, Q, R, theta, umax = args
    d = design_terminal_ingredients(A, B, Q, R, np.full(4, 0.01), umax, "full")
    E = np.linalg.inv(d.S)
    assert np.all(np.sqrt(np.diag(E)[::4]) <= 0.01 * (1 + 1e-9))
    assert d.certificate.passed


def test_glue_errors(npz):
    args, _, _ = _case(npz, "scenario3", "D", "full")
    A, B, Q, R, theta, umax = args
    with pytest.raises(lmi.LmiInputError, match="theta_max must have length M = 4"):
        design_terminal_ingredients(A, B, Q, R, theta[:3], umax, "full")
    with pytest.raises(lmi.LmiInputError, match="structure must be 'full' or 'diag'"):
        design_terminal_ingredients(A, B, Q, R, theta, umax, "block")
    with pytest.raises(lmi.LmiInputError, match=r"B must have shape \(4M, M\)"):
        design_terminal_ingredients(A, B[:-1], Q, R, theta, umax, "full")
    with pytest.raises(lmi.LmiInfeasibleError, match="input_bound"):
        design_terminal_ingredients(A, B, Q, R, theta, umax, "diag", input_margin=umax + 0.1)


def test_large_sparse_block_design_uses_chordal_decomposition_and_is_certified():
    # 10 synthetic areas (40 states, Dss): from lmi._sdp.CHORDAL_MIN_STATES states on,
    # Clarabel's chordal decomposition is on; the answer is still certified and block-diagonal
    from lmi._sdp import CHORDAL_MIN_STATES
    from pnsmpc import continuous_model, discretize
    from pnsmpc.mpc.terminal import terminal_design
    from pnsmpc.network.synthetic import synthetic_network

    net = synthetic_network(10, seed=0)
    model = discretize(continuous_model(net), "Dss")
    assert model.A.shape[0] >= CHORDAL_MIN_STATES
    d = terminal_design(net, model, "diag")  # the sweep's design (make_controller)
    cert = d.certificate
    assert cert.passed and cert.lyapunov_residual <= 1e-9 and cert.min_eig_S > 0 and cert.spectral_radius < 1
    off = ~np.kron(np.eye(10, dtype=bool), np.ones((4, 4), dtype=bool))
    assert np.all(d.S[off] == 0)
