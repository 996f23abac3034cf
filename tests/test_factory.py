"""make_controller: one way from a network to a controller, and the closed loop's spec checks."""

from __future__ import annotations

import dataclasses
import re
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import pnsmpc
from experiments.runner import ExperimentSpec, run_experiment
from pnsmpc.mpc.terminal import terminal_design


def _own_mpc_network(tmp_path):
    """Scenario 1 written to a file with its own [mpc] (N = 5, other Q and R), 60 samples."""
    net = pnsmpc.load_scenario("scenario1")
    net = dataclasses.replace(net, name="own_mpc", Tsim=60,
                              mpc=pnsmpc.MpcSettings(N=5, Q=(400.0, 0.02, 0.01, 5.0), R=3.0))
    path = tmp_path / "own_mpc.toml"
    pnsmpc.write_network(net, path)
    return path


def test_readme_example_gives_the_sweeps_eta(tmp_path):
    # the README example with MPCzero (MPCdiag, as written in the README: test_readme_example_run_as_written)
    path = _own_mpc_network(tmp_path)
    net = pnsmpc.read_network(path)
    result = pnsmpc.simulate_closed_loop(net, pnsmpc.make_controller(net, "D", "zero"))
    sweep = run_experiment(ExperimentSpec(pnsmpc.read_network(path), "D", "zero", builtin=False))
    assert sweep.record["status"] == "ok"
    assert abs(result.eta - sweep.record["eta"]) <= 1e-12
    assert abs(result.phi - sweep.record["phi"]) <= 1e-12
    # what was run is what is saved: the file's horizon and weights, the spec's S and model
    assert result.N == 5
    np.testing.assert_array_equal(result.setup["Q"], net.Q_matrix())
    np.testing.assert_array_equal(result.setup["R"], 3.0 * np.eye(4))
    model = pnsmpc.discretize(pnsmpc.continuous_model(net), "D", net.Ts)
    np.testing.assert_array_equal(result.setup["A"], model.A)
    assert result.controller == "MPCzero" and result.scheme == "D"
    assert not np.any(result.setup["S"])


def test_controller_uses_the_networks_mpc_settings(tmp_path):
    net = pnsmpc.read_network(_own_mpc_network(tmp_path))
    ctrl = pnsmpc.make_controller(net, "Dss", "full")
    spec = ctrl.spec
    assert (spec.kind, spec.mpc, spec.N, spec.Q, spec.R) == ("centralized", "full", 5,
                                                             (400.0, 0.02, 0.01, 5.0), 3.0)
    assert spec.guarantee == "recursive feasibility and asymptotic stability (terminal set)"
    assert spec.design_scope == "whole network"
    assert ctrl.problem.N == 5
    np.testing.assert_array_equal(ctrl.problem.Q, net.Q_matrix())
    np.testing.assert_array_equal(ctrl.problem.R, net.R_matrix())
    np.testing.assert_array_equal(ctrl.problem.u_upper, net.u_max)
    np.testing.assert_array_equal(ctrl.problem.x_upper[0::4], net.theta_max)
    assert ctrl.spec.terminal.certificate.passed
    np.testing.assert_array_equal(ctrl.problem.S, 0.5 * (ctrl.spec.terminal.S + ctrl.spec.terminal.S.T))
    assert pnsmpc.make_controller(net, "D").spec.guarantee == (
        "recursive feasibility and asymptotic stability (zero terminal constraint)")


def test_terminal_design_leaves_the_input_margin():
    # the margin is each area's largest |dP_L|: the design's input bound is u_max - margin
    net = pnsmpc.load_scenario("scenario2")
    model = pnsmpc.discretize(pnsmpc.continuous_model(net), "D", net.Ts)
    design = terminal_design(net, model, "full")
    margin = np.abs(net.load_profile()).max(axis=0)
    assert np.any(margin > 0)
    # u = K x on {x'Sx <= level}: max |K_a x| = sqrt(level K_a S^-1 K_a')
    reach = np.sqrt(design.level * np.einsum("ij,ji->i", design.K, np.linalg.solve(design.S, design.K.T)))
    assert np.all(reach <= net.u_max - margin + 1e-9)
    assert terminal_design(net, model, "zero") is None


def test_mismatched_controller_is_refused():
    net = pnsmpc.load_scenario("scenario1")
    ctrl = pnsmpc.make_controller(net, "D", "zero")
    other = dataclasses.replace(net, mpc=pnsmpc.MpcSettings(N=7))
    with pytest.raises(pnsmpc.ControllerConfigError, match=r"horizon N = 15, the network's mpc.N = 7"):
        pnsmpc.simulate_closed_loop(other, ctrl)
    weights = dataclasses.replace(net, mpc=pnsmpc.MpcSettings(R=2.0))
    with pytest.raises(pnsmpc.ControllerConfigError, match=r"R = 10.0, the network's mpc.R = 2.0"):
        pnsmpc.simulate_closed_loop(weights, ctrl)
    dss = pnsmpc.discretize(pnsmpc.continuous_model(net), "Dss", net.Ts)
    with pytest.raises(pnsmpc.ControllerConfigError, match="model= differs"):
        pnsmpc.simulate_closed_loop(net, ctrl, model=dss)
    with pytest.raises(pnsmpc.ControllerConfigError, match="S= differs"):
        pnsmpc.simulate_closed_loop(net, ctrl, S=np.eye(16))


@pytest.mark.parametrize("args, kwargs, match", [
    (("DD", "zero"), {}, r"discretization: expected one of D, Dss, found 'DD'"),
    (("D", "box"), {}, r"mpc: expected one of full, diag, zero, found 'box'"),
    (("D", "zero"), {"controller": ""}, r"controller: expected a non-empty name"),
    (("D", "zero"), {"options": {"cache": 3}}, r"options: unknown key\(s\) \['cache'\]"),
    (("D", "zero"), {"controller": "no_such_module_xyz:f"}, r"cannot import module 'no_such_module_xyz'"),
    (("D", "zero"), {"controller": "pnsmpc.errors:no_such"}, r"has no attribute 'no_such'"),
    (("D", "zero"), {"controller": "pnsmpc.errors:"}, r"expected 'package.module:factory'"),
])
def test_bad_names_are_typed_errors(args, kwargs, match):
    net = pnsmpc.load_scenario("scenario1")
    with pytest.raises(pnsmpc.ControllerConfigError, match=match) as info:
        pnsmpc.make_controller(net, *args, **kwargs)
    assert isinstance(info.value, ValueError)


def test_unknown_controller_kind_is_a_typed_error():
    net = pnsmpc.load_scenario("scenario1")
    with pytest.raises(pnsmpc.PnsmpcError, match="no-such-kind") as info:
        pnsmpc.make_controller(net, "D", controller="no-such-kind")
    assert isinstance(info.value, ValueError)


def test_user_factory_is_loaded(tmp_path, monkeypatch):
    (tmp_path / "my_ctrl_pkg.py").write_text(textwrap.dedent("""
        import numpy as np
        from pnsmpc import ControlStep

        class Hold:
            def __init__(self, m):
                self.m = m
            def step(self, x, load):
                return ControlStep(u=np.asarray(load, float).copy(), status="optimal",
                                   solve_time=0.0, path="hold")

        def factory(network, model, options):
            assert model.B.shape == (network.n_states, network.n_areas)
            return Hold(network.n_areas)

        not_callable = 3
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    net = pnsmpc.load_scenario("scenario1")
    ctrl = pnsmpc.make_controller(net, "Dss", controller="my_ctrl_pkg:factory")
    result = pnsmpc.simulate_closed_loop(net, ctrl, label="hold")
    # u = dP_L at every step: the user object was the one run
    np.testing.assert_array_equal(result.u, net.load_profile())
    with pytest.raises(pnsmpc.ControllerConfigError, match="'not_callable' is a int"):
        pnsmpc.make_controller(net, "D", controller="my_ctrl_pkg:not_callable")
    sys.modules.pop("my_ctrl_pkg", None)


README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_example_run_as_written(tmp_path):
    path = _own_mpc_network(tmp_path)
    block = next(b for b in _readme_blocks() if "my_grid.toml" in b and "make_controller" in b)
    code = [ln for ln in block.splitlines() if ln.strip()]
    assert len(code) == 3  # three lines, as promised
    scope: dict = {}
    exec(block.replace('"my_grid.toml"', repr(str(path))), scope)
    sweep = run_experiment(ExperimentSpec(pnsmpc.read_network(path), "D", "diag", builtin=False))
    result, net = scope["result"], scope["net"]
    assert sweep.record["status"] == "ok" and abs(result.eta - sweep.record["eta"]) <= 1e-12
    assert abs(result.phi - sweep.record["phi"]) <= 1e-12
    # what was run is what is saved: the file's horizon and weights, the spec's S and model
    assert result.N == 5 and result.controller == "MPCdiag" and result.scheme == "D"
    np.testing.assert_array_equal(result.setup["Q"], net.Q_matrix())
    np.testing.assert_array_equal(result.setup["R"], 3.0 * np.eye(4))
    np.testing.assert_array_equal(result.setup["A"], pnsmpc.discretize(pnsmpc.continuous_model(net), "D", net.Ts).A)
    np.testing.assert_array_equal(result.setup["S"], sweep.result.setup["S"])
    assert np.any(result.setup["S"])


def test_readme_uses_public_names_only():
    used = set()
    for block in _readme_blocks():
        if "import pnsmpc" in block:
            used |= set(re.findall(r"\bpnsmpc\.([A-Za-z_]\w*)", block))
    assert used and used <= set(pnsmpc.__all__), sorted(used - set(pnsmpc.__all__))
    assert all(hasattr(pnsmpc, name) for name in pnsmpc.__all__)


def test_large_zero_terminal_network_gets_the_sparse_formulation():
    # 12 areas = 48 states: the sparse formulation (choose_formulation); same closed loop as condensed
    from pnsmpc.control.centralized import CentralizedMpc
    from pnsmpc.control.sparse import SparseMpc
    from pnsmpc.factory import formulation
    from pnsmpc.mpc.problem import mpc_problem
    from pnsmpc.network.synthetic import synthetic_network

    net = synthetic_network(12, seed=1, Tsim=40)
    assert formulation(net, "zero") == "sparse" and formulation(net, "diag") == "condensed"
    ctrl = pnsmpc.make_controller(net, "Dss", "zero")
    assert isinstance(ctrl, SparseMpc) and ctrl.spec.N == net.mpc.N
    sparse = pnsmpc.simulate_closed_loop(net, ctrl)
    model = ctrl.spec.model
    dense = pnsmpc.simulate_closed_loop(net, CentralizedMpc(mpc_problem(net, model)), model=model)
    assert sparse.status == dense.status == ["optimal"] * net.Tsim
    np.testing.assert_allclose(sparse.u, dense.u, rtol=0, atol=1e-8)
    assert abs(sparse.eta - dense.eta) <= 1e-10
    with pytest.raises(pnsmpc.ControllerConfigError, match=r"do not apply to the sparse formulation"):
        pnsmpc.make_controller(net, "Dss", "zero", options={"cache_size": 3})


def test_centralized_options_are_the_controllers_keywords():
    import inspect

    from pnsmpc.control.centralized import CentralizedMpc
    from pnsmpc.factory import CENTRALIZED_OPTIONS

    params = inspect.signature(CentralizedMpc.__init__).parameters
    keyword_only = {n for n, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY}
    assert set(CENTRALIZED_OPTIONS) == keyword_only - {"spec"}  # spec: what make_controller built it from
    net = pnsmpc.load_scenario("scenario1")
    ctrl = pnsmpc.make_controller(net, "D", options={"cache_size": 3, "tol": 1e-9})
    assert ctrl.tol_verify == 1e-9
