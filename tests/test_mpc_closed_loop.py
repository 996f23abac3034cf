"""Closed loops of the centralized MPC against the HYCON2 PNS benchmark reference runs.

Reference data: ``tests/data/hycon2_reference.npz``, derived by
``tests/derive_reference.py`` from the benchmark's Matlab ``dataSim.mat`` files
(Riverso & Ferrari-Trecate, 2012).  The plant is the exact ZOH discretization, which
is the (A, B, L) of the ``D_MPCzero`` run of the same scenario; the controller predicts
with the run's own (A, B, L) (per-area discretization for ``Dss``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.mpc.problem import MpcProblem
from support.cvxpy_reference import ClarabelMpc

DATA = np.load(Path(__file__).resolve().parent / "data" / "hycon2_reference.npz")
U_MAX = {"scenario1": (0.5, 0.65, 0.65, 0.55), "scenario2": (0.5, 0.65, 0.65, 0.55, 0.5),
         "scenario3": (0.5, 0.65, 0.65, 0.5)}  # scenario 3: areas 1, 2, 3, 5
THETA_MAX = 0.1
RUNS = [(s, d) for s in U_MAX for d in ("D", "Dss")]


def reference(scenario: str, disc: str, mpc: str) -> dict[str, np.ndarray]:
    key = f"{scenario}/{disc}_{mpc}/"
    return {k[len(key):]: DATA[k] for k in DATA.files if k.startswith(key)}


def problem_of(ref: dict, scenario: str, mpc: str) -> MpcProblem:
    terminal = "zero" if mpc == "MPCzero" else "ellipsoid"
    return MpcProblem.for_power_network(ref["A"], ref["B"], ref["L"], theta_max=THETA_MAX,
                                        u_max=U_MAX[scenario], terminal=terminal,
                                        S=None if terminal == "zero" else ref["S"])


def closed_loop(controller, scenario: str, loads: np.ndarray):
    plant = reference(scenario, "D", "MPCzero")
    A, B, L = plant["A"], plant["B"], plant["L"]
    x = np.zeros(A.shape[0])
    xs, us, steps = [x], [], []
    for k in range(loads.shape[0]):
        st = controller.step(x, loads[k])
        steps.append(st)
        us.append(st.u)
        x = A @ x + B @ st.u + L @ loads[k]
        xs.append(x)
    return np.array(xs), np.array(us), steps


def assert_constraints(pb: MpcProblem, xs: np.ndarray, us: np.ndarray) -> None:
    assert np.all(us <= pb.u_upper + 1e-12) and np.all(us >= pb.u_lower - 1e-12)
    assert np.all(xs <= pb.x_upper + 1e-12) and np.all(xs >= pb.x_lower - 1e-12)


@pytest.mark.parametrize("scenario,disc", RUNS)
def test_zero_terminal_reproduces_reference(scenario, disc):
    ref = reference(scenario, disc, "MPCzero")
    pb = problem_of(ref, scenario, "MPCzero")
    ctrl = CentralizedMpc(pb)
    xs, us, steps = closed_loop(ctrl, scenario, ref["load"])
    assert all(s.status == "optimal" for s in steps)
    np.testing.assert_allclose(us, ref["u"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(xs, ref["x"], rtol=0, atol=1e-7)
    assert_constraints(pb, xs, us)
    assert sum(ctrl.path_counts.values()) == len(steps)


@pytest.mark.parametrize("mpc", ["MPCfull", "MPCdiag"])
@pytest.mark.parametrize("scenario,disc", RUNS)
def test_ellipsoid_terminal_exact_and_close_to_reference(scenario, disc, mpc):
    ref = reference(scenario, disc, mpc)
    pb = problem_of(ref, scenario, mpc)
    ctrl = CentralizedMpc(pb)
    xs, us, steps = closed_loop(ctrl, scenario, ref["load"])
    assert all(s.status == "optimal" for s in steps)
    assert_constraints(pb, xs, us)
    # Exactness: the same problem solved by cvxpy + Clarabel at high accuracy, on a
    # sample of the closed loop's own states (including the steps after load changes).
    clar = ClarabelMpc(pb)
    for k in (0, 10, 11, 20, 21, 40, 41, 99):
        np.testing.assert_allclose(us[k], clar.step(xs[k], ref["load"][k]).u, rtol=0, atol=1e-7)
    # The reference full/diag runs used an inexact solver: their inputs sit at a steady
    # offset from the exact optimum, measured here between 2.2e-5 (scenario2 D_MPCfull)
    # and 2.7e-4 (scenario3 Dss_MPCdiag), also when the exact controller is evaluated at
    # the reference's own states.  The 1e-4 holds for 5 of the 12 runs; we do
    # not tune to the offset and assert the measured envelope 3e-4 instead.
    assert np.abs(us - ref["u"]).max() <= 3e-4
