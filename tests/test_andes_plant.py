"""The ANDES plant: its measurements against ANDES's own variables, its inputs, its loads, and its fidelity.

Kundur (TGOV1) carries most checks; IEEEG1 (``kundur/kundur_ieeeg1.xlsx``) and TGOV1N
(IEEE 39) are checked where their auxiliary input differs from TGOV1's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.andes.fidelity import fidelity, load_step
from experiments.andes.plant import AndesPlant
from experiments.andes.reduce import reduce_case
from pnsmpc import continuous_model, discretize
from pnsmpc.errors import ModelError, PlantError
from pnsmpc.model.plant import Plant


@pytest.fixture(scope="module")
def kundur():
    return reduce_case("kundur/kundur_full.xlsx")


@pytest.fixture(scope="module")
def stepped(kundur):
    """Kundur after 20 s of a 1 % load step in area 1, u = 0, and the linear model beside it."""
    plant = AndesPlant(kundur)
    ss = plant._ss
    start = {"delta": ss.GENROU.delta.v.copy(), "flow": ss.Line.a1.e[_boundary(ss, kundur)].copy()}
    model = discretize(continuous_model(kundur.network), "D", 1.0)
    load = np.array([load_step(kundur, 1), 0.0])
    x = np.zeros(8)
    first = None
    for k in range(20):
        plant.advance(np.zeros(2), load)
        x = model.step(x, np.zeros(2), load)
        if k == 1:
            first = (plant.measure(), x.copy())
    return plant, load, first, (plant.measure(), x), start


def _boundary(ss, red) -> list[int]:
    return [ss.Line.idx2uid(b.idx) for b in red.boundary]


def test_the_plant_is_a_plant_that_starts_at_rest(kundur):
    plant = AndesPlant(kundur)
    assert isinstance(plant, Plant) and plant.name == "andes:kundur_full" and plant.time == 0.0
    assert plant.measure() == pytest.approx(np.zeros(8), abs=1e-9)
    out = plant.outputs()
    assert out.frequency == pytest.approx(np.zeros(2), abs=1e-9) and out.tie_flow == pytest.approx([0.0], abs=1e-9)


def test_measure_is_the_areas_centre_of_inertia_from_andes_variables(kundur, stepped):
    plant, start = stepped[0], stepped[-1]
    ss = plant._ss
    gen, gov = ss.GENROU, ss.TGOV1
    area_of_bus = dict(zip(ss.Bus.idx.v, ss.Bus.area.v))
    x = plant.measure().reshape(2, 4)
    for k, area in enumerate((1, 2)):
        rows = [i for i in range(gen.n) if area_of_bus[gen.bus.v[i]] == area]
        M = gen.M.v[rows]
        coi_angle = M @ (gen.delta.v[rows] - start["delta"][rows]) / M.sum()
        assert x[k, 0] == pytest.approx(coi_angle / (2 * math.pi * 60), rel=1e-9)
        assert x[k, 1] == pytest.approx(M @ gen.omega.v[rows] / M.sum() - 1, rel=1e-9)
        assert x[k, 2] == pytest.approx(np.sum(gen.tm.v[rows] - gen.tm0.v[rows]), rel=1e-9)
        g = [list(gov.syn.v).index(gen.idx.v[i]) for i in rows]
        assert x[k, 3] == pytest.approx(np.sum(gov.LAG_y.v[g] - gov.tm0.v[g]), rel=1e-9)


def test_a_load_step_moves_frequency_the_way_the_linear_model_says(kundur, stepped):
    _, load, (early, early_lin), (late, late_lin), _ = stepped
    beta = sum(1 / a.R + a.D for a in kundur.network.areas)
    for x, lin in ((early, early_lin), (late, late_lin)):
        omega, omega_lin = x[1::4], lin[1::4]
        assert np.all(omega < 0) and np.all(omega_lin < 0)
        assert np.all((omega / omega_lin > 0.5) & (omega / omega_lin < 2.0))
    # primary control: after 20 s the frequency has settled near -dP / (1/R + D) of the whole system
    assert late[1::4] == pytest.approx(-load.sum() / beta, rel=0.1)
    # the governors have taken the load up: their power sums to the step (and the change in losses)
    assert late[2::4].sum() == pytest.approx(load.sum(), rel=0.1)


def test_tie_flow_is_measured_on_the_boundary_lines_as_andes_computes_them(kundur, stepped):
    plant, start = stepped[0], stepped[-1]
    ss = plant._ss
    assert len(kundur.boundary) == 3 and all((b.area1, b.area2) == (1, 2) for b in kundur.boundary)
    out = plant.outputs()
    # ANDES's own line equations (Line.a1.e: power from bus1 into the line), up to its 1e-8 series offset
    assert out.tie_flow[0] == pytest.approx(np.sum(ss.Line.a1.e[_boundary(ss, kundur)] - start["flow"]), abs=1e-6)
    assert out.tie_flow[0] < 0                                                 # area 1 imports part of its step
    assert out.interchange[0] == pytest.approx(out.tie_flow[0])
    assert out.interchange[1] == pytest.approx(-out.tie_flow[0], rel=0.05)     # the other end, less the losses
    assert out.frequency == pytest.approx(plant.measure()[1::4] * 60)
    assert out.ace == pytest.approx(out.interchange + plant.bias * plant.measure()[1::4])


def test_input_is_split_by_rating_and_scaled_by_each_governors_paux_convention(kundur):
    plant = AndesPlant(kundur)
    plant.advance(np.array([0.2, 0.0]), np.zeros(2))
    gov = plant._ss.TGOV1
    R = gov.R.v
    # TGOV1 adds paux before its gain 1/R: each 900 MVA unit of area 1 gets 0.1 p.u. as R * 0.1
    assert gov.paux0.v == pytest.approx([0.1 * R[0], 0.1 * R[1], 0.0, 0.0], rel=1e-12)


def test_ieeeg1_input_is_power_and_reaches_the_linear_models_steady_state():
    red = reduce_case("kundur/kundur_ieeeg1.xlsx")
    plant = AndesPlant(red, step=1 / 16)
    u = np.array([0.0, 0.3])
    for _ in range(40):
        plant.advance(u, np.zeros(2))
    gov = plant._ss.IEEEG1
    assert gov.paux0.v == pytest.approx([0.0, 0.0, 0.3])                     # one governor, both machines of area 2
    beta = sum(1 / a.R + a.D for a in red.network.areas)
    x = plant.measure()
    assert x[1::4] == pytest.approx(u.sum() / beta, rel=0.1)                 # the frequency rises by u / beta
    assert x[3] + x[7] == pytest.approx(0.0, abs=0.05 * u.sum())            # valves: +u less the droops' share


def test_tgov1n_input_is_power_one_second_after_a_step():
    red = reduce_case("ieee39/ieee39_full.xlsx")
    plant = AndesPlant(red)
    u = np.array([1.0, 0.0])
    plant.advance(u, np.zeros(2))
    lin = discretize(continuous_model(red.network), "D", 1.0).step(np.zeros(8), u, np.zeros(2))
    pv, pv_lin = plant.measure()[3::4], lin[3::4]
    assert plant._ss.TGOV1N.paux0.v.sum() == pytest.approx(1.0)              # added after the gain: no R
    assert pv[0] == pytest.approx(pv_lin[0], rel=0.2) and pv[0] > 0.5


def test_advance_refuses_bad_shapes_and_a_run_past_tf_max(kundur):
    plant = AndesPlant(kundur, tf_max=1.0)
    with pytest.raises(ModelError, match=r"expected u of shape \(2,\)"):
        plant.advance(np.zeros(3), np.zeros(2))
    with pytest.raises(ModelError, match="expected load of shape"):
        plant.advance(np.zeros(2), np.array([np.nan, 0.0]))
    plant.advance(np.zeros(2), np.zeros(2))
    with pytest.raises(PlantError, match="tf_max"):
        plant.advance(np.zeros(2), np.zeros(2))
    with pytest.raises(ModelError, match="multiple of the step"):
        AndesPlant(kundur, Ts=0.1)


def test_a_simulation_that_cannot_go_on_raises_andes_message(kundur):
    plant = AndesPlant(kundur)
    with pytest.raises(PlantError) as info:
        for _ in range(5):
            plant.advance(np.zeros(2), np.array([40.0, 0.0]))                 # 4000 MW more in area 1
    assert info.value.time <= 5.0 and info.value.detail == plant._ss.TDS.err_msg


def test_fidelity_on_kundur_is_what_the_benchmark_structure_allows(kundur):
    """The 10 % target is not met on Kundur (README of experiments.andes): its reheat TGOV1 (a share
    T2/T3 = 0.3 of the turbine's response is immediate) is not a cascade of two lags, whose best fit
    leaves 14.5 % on the isolated area; the whole system's centre of inertia shows just that error, and
    the areas' own frequencies add the undamped inter-area mode of the benchmark structure."""
    result = fidelity(kundur, 1, tf=30.0)
    residual = max(m.cascade.residual for m in kundur.areas)
    assert result.step == pytest.approx(0.01 * 11.59)
    assert result.time[-1] == 30.0 and result.andes.shape == (240, 2)
    H = np.array([a.H for a in kundur.network.areas])
    coi = result.andes @ H / H.sum(), result.linear @ H / H.sum()
    assert result.system_rms == pytest.approx(np.sqrt(np.mean((coi[1] - coi[0]) ** 2)) / np.max(np.abs(coi[0])))
    assert result.system_rms == pytest.approx(residual, abs=0.02)
    assert result.rms == pytest.approx(np.sqrt(np.mean((result.linear - result.andes) ** 2, axis=0))
                                       / np.max(np.abs(result.andes), axis=0))
    assert result.worst < 0.20


def test_fidelity_on_ieee39_meets_the_target_for_a_step_in_area_1():
    red = reduce_case("ieee39/ieee39_full.xlsx")
    result = fidelity(red, 1, tf=30.0)
    assert result.worst <= 0.10
