"""Plant simulation, metrics and result files against the benchmark's reference runs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import EXPERIMENTS

from pnsmpc.control.protocol import ControlStep
from pnsmpc.errors import ResultFileError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import discretize
from pnsmpc.model.plant import ExactPlant, IntegratorPlant
from pnsmpc.network.scenarios import load_scenario
from pnsmpc.sim.closed_loop import simulate_closed_loop
from pnsmpc.sim.metrics import eta_index, phi_index
from pnsmpc.sim.results import load_mat, save_mat


class Replay:
    """Applies a stored input sequence, checking it is fed the stored loads."""

    def __init__(self, u, load):
        self.u, self.load, self.k = u, load, 0

    def step(self, x, load):
        np.testing.assert_array_equal(load, self.load[self.k])
        self.k += 1
        return ControlStep(u=self.u[self.k - 1], status="optimal", solve_time=0.0, path="replay")


@pytest.mark.parametrize("key", EXPERIMENTS)
def test_metrics_reproduce_reference(reference, key):
    # eta and Phi stored in each dataSim.mat, recomputed from its stored x, deltaPref, deltaPload
    ref = reference[key]
    net = load_scenario(key.split("/")[0])
    Ex, Eu = net.equilibrium_maps()
    np.testing.assert_array_equal(ref["load"] @ Ex.T, ref["xO"])
    np.testing.assert_array_equal(ref["load"] @ Eu.T, ref["uO"])
    np.testing.assert_array_equal(net.load_profile(), ref["load"])
    eta = eta_index(ref["x"], ref["u"], ref["xO"], ref["uO"], ref["Q"], ref["R"])
    phi = phi_index(ref["x"][:, net.theta_indices()], net.tie_indices(), 1.0, 100)
    stored = reference.indexes[key]
    assert abs(eta - stored["eta"]) <= 1e-10
    assert abs(phi - stored["Phi"]) <= 1e-10


@pytest.mark.parametrize("key", ["scenario1/D_MPCzero", "scenario2/Dss_MPCfull", "scenario3/Dss_MPCdiag"])
def test_exact_plant_reproduces_reference_states(reference, key):
    # The reference x was produced by Simulink (variable-step ode45) applying deltaPref to the
    # continuous plant; it departs from the exact ZOH solution by at most 6.9e-9 over the 18
    # files (measured), hence 1e-8 here and 1e-9 on the indexes (measured 3.4e-10 at worst).
    ref = reference[key]
    net = load_scenario(key.split("/")[0])
    res = simulate_closed_loop(net, Replay(ref["u"], ref["load"]), label="replay")
    np.testing.assert_allclose(res.x, ref["x"], rtol=0, atol=1e-8)
    assert abs(res.eta - reference.indexes[key]["eta"]) <= 1e-9
    assert abs(res.phi - reference.indexes[key]["Phi"]) <= 1e-9


def test_integrator_plant_agrees_with_exact_plant(reference):
    ref = reference["scenario2/D_MPCzero"]
    net = load_scenario(2)
    model = continuous_model(net)
    exact, integ = ExactPlant(model), IntegratorPlant(model, tol=1e-12)
    rng = np.random.default_rng(0)
    for k in (0, 5, 20, 40, 77):
        x = ref["x"][k] + 1e-3 * rng.standard_normal(net.n_states)
        a = exact.step(x, ref["u"][k], ref["load"][k])
        b = integ.step(x, ref["u"][k], ref["load"][k])
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-10)
    closed = simulate_closed_loop(net, Replay(ref["u"], ref["load"]), plant="cvodes")
    replay = simulate_closed_loop(net, Replay(ref["u"], ref["load"]), plant="exact")
    np.testing.assert_allclose(closed.x, replay.x, rtol=0, atol=1e-10)


def test_mat_round_trip(tmp_path, reference):
    ref = reference["scenario3/D_MPCzero"]
    net = load_scenario(3)
    model = discretize(continuous_model(net), "Dss")
    res = simulate_closed_loop(net, Replay(ref["u"], ref["load"]), model=model, label="MPCzero")
    path = tmp_path / "dataSim.mat"
    save_mat(res, path)
    back = load_mat(path)
    for name in ("x", "u", "load", "xO", "uO", "solve_time"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name), err_msg=name)
    assert (back.eta, back.phi, back.status, back.path) == (res.eta, res.phi, res.status, res.path)
    assert (back.name, back.scheme, back.controller, back.N, back.Ts) == ("scenario3", "Dss", "MPCzero", 15, 1.0)
    assert back.setup.keys() == res.setup.keys()
    for name, value in res.setup.items():
        np.testing.assert_array_equal(back.setup[name], value, err_msg=name)
    assert [p.name for p in tmp_path.iterdir()] == ["dataSim.mat"]
    assert back == res and not back != res  # the same result, field by field (arrays element by element)


def test_results_and_steps_compare_by_value():
    net = load_scenario(1)
    from pnsmpc.factory import make_controller

    res = simulate_closed_loop(net, make_controller(net, "Dss", controller="admm"))
    again = simulate_closed_loop(net, make_controller(net, "Dss", controller="admm"))
    assert res == res and res.communication == res.communication
    assert res != again  # the step times differ (wall clock), everything else is equal
    again.solve_time, again.communication.area_times = res.solve_time, res.communication.area_times
    assert res == again
    again.u[3, 1] += 1e-15
    assert res != again and res != "a result"
    a = ControlStep(np.array([0.1, np.nan]), "optimal", 0.0, "x", extras={"kkt": np.ones(2)}, u_plan=np.ones((3, 2)))
    b = ControlStep(np.array([0.1, np.nan]), "optimal", 0.0, "x", extras={"kkt": np.ones(2)}, u_plan=np.ones((3, 2)))
    assert a == b
    assert a != ControlStep(np.array([0.1, 0.2]), "optimal", 0.0, "x", extras={"kkt": np.ones(2)})
    assert a != ControlStep(np.array([0.1, np.nan]), "optimal", 0.0, "x", extras={"kkt": np.ones(3)},
                            u_plan=np.ones((3, 2)))


def test_the_communication_of_a_distributed_run_survives_the_mat_file(tmp_path):
    from pnsmpc.factory import make_controller

    net = load_scenario(2)
    res = simulate_closed_loop(net, make_controller(net, "Dss", controller="jacobi"))
    assert res.communication is not None and res.communication.floats.shape == (100, 5)
    save_mat(res, tmp_path / "dataSim.mat")
    back = load_mat(tmp_path / "dataSim.mat")
    assert back.communication == res.communication and back == res


def test_mat_layout_matches_reference_structure(tmp_path, reference):
    import scipy.io as sio

    ref = reference["scenario1/D_MPCzero"]
    net = load_scenario(1)
    model = discretize(continuous_model(net), "D")
    res = simulate_closed_loop(net, Replay(ref["u"], ref["load"]), model=model)
    save_mat(res, tmp_path / "d.mat")
    d = sio.loadmat(tmp_path / "d.mat")
    x = d["x"][0, 0]
    assert set(x.dtype.names) == {"time", "signals", "blockName"}
    assert x["time"].shape == (1, 101) and x["signals"][0, 0]["values"].shape == (101, 16)
    assert set(d["deltaPref"][0, 0].dtype.names) == {"signals", "time"}
    assert d["deltaPload"][0, 0]["signals"][0, 0]["values"].shape == (100, 4)
    for name in ("Ac", "Bc", "Lc", "A", "B", "L", "Q", "R", "S", "xO", "uO", "eta", "Phi", "N", "Ts", "Tsim"):
        assert name in d, name


def test_load_mat_reports_missing_variable(tmp_path):
    import scipy.io as sio

    sio.savemat(tmp_path / "bad.mat", {"eta": 1.0})
    with pytest.raises(ResultFileError, match=r"bad\.mat: variable 'x' is missing"):
        load_mat(tmp_path / "bad.mat")


def test_atomic_writes_leave_ordinary_permissions_and_no_partial_file(tmp_path):
    import os

    from pnsmpc.io.atomic import atomic_path, write_text_atomic

    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "hello")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
        with pytest.raises(RuntimeError):
            with atomic_path(tmp_path / "b.txt") as tmp:
                open(tmp, "w").write("half")
                raise RuntimeError("interrupted")
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_atomic_write_error_names_the_users_path(tmp_path):
    from pnsmpc.errors import OutputWriteError, PnsmpcError
    from pnsmpc.io.atomic import write_text_atomic

    (tmp_path / "plain").write_text("not a folder")
    target = tmp_path / "plain" / "tables.md"
    with pytest.raises(OutputWriteError) as info:
        write_text_atomic(target, "x")
    assert str(info.value).startswith(f"cannot write {target}: ")
    assert ".tmp" not in str(info.value) and info.value.path == str(target)
    assert isinstance(info.value, OSError) and isinstance(info.value, PnsmpcError)


def test_atomic_write_does_not_flip_the_umask(tmp_path, monkeypatch):
    # os.umask(0) even for an instant races with other threads creating files
    import os

    from pnsmpc.io.atomic import write_text_atomic

    def refuse(mask):
        raise AssertionError(f"os.umask({mask:#o}) called")

    monkeypatch.setattr(os, "umask", refuse)
    write_text_atomic(tmp_path / "a.txt", "hello")
    assert (tmp_path / "a.txt").read_text() == "hello"
