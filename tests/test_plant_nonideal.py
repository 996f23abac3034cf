"""The plant with imperfections (:mod:`pnsmpc.model.nonideal`, ``[plant]`` in a network file).

One sample of the plant is replayed by an independent integrator: scipy's DOP853 with its own
event location on a right-hand side written here from the formulas (numpy, not CasADi). The
closed loop with each imperfection is compared with runs without it, with a controller from
``pnsmpc.make_controller``; with every imperfection off the run is the exact plant's, bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

import pnsmpc
from pnsmpc.errors import ModelError, PlantError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.nonideal import GRID_SPACING, NonidealPlant
from pnsmpc.model.plant import EventPlant, ExactPlant, SampledPlant, make_plant
from pnsmpc.network.events import network_at
from pnsmpc.network.netfile import network_from_text, network_to_text
from pnsmpc.network.network import Area, Network
from pnsmpc.network.plant_options import AreaPlantOptions, PlantOptions

REPLAY_TOL = 1e-9


def with_plant(net: Network, **options) -> Network:
    return dataclasses.replace(net, plant=PlantOptions(**options))


def replay(net: Network, x, u, load, *, sine: bool = False, rate=None, dead=None,
           max_step: float = 0.01) -> tuple[np.ndarray, int]:
    """One sample from ``x`` of ``net`` with sine ties, rate limits ``rate`` and deadbands ``dead``
    (per area, in state order; inf and 0 for none), and the number of mode switches, by DOP853.

    Piecewise: in fixed modes (rate limit saturated low / free / high, speed below / inside /
    above the deadband) the field is smooth; a terminal event on the mode's margin stops the
    integration, the mode changes, and it restarts from the event's state.
    """
    M = net.n_areas
    H, R, D, Tt, Tg = (np.array([getattr(a, k) for a in net.areas]) for k in ("H", "R", "D", "Tt", "Tg"))
    r = np.full(M, np.inf) if rate is None else np.asarray(rate, dtype=float)
    d = np.zeros(M) if dead is None else np.asarray(dead, dtype=float)
    r_or_0 = np.where(np.isfinite(r), r, 0.0)
    ties = np.array(net.tie_indices(), dtype=float).reshape(-1, 3)
    i, j, P = ties[:, 0].astype(int), ties[:, 1].astype(int), ties[:, 2]
    tie = np.sin if sine else (lambda a: a)

    def rhs(x, k_rate, k_dead):
        th, om, pm, pv = x.reshape(M, 4).T
        f = P * tie(th[i] - th[j])
        out_flow = np.bincount(i, f, M) - np.bincount(j, f, M)
        s = (pv - pm) / Tt
        dpm = np.where(k_rate == 0, s, k_rate * r_or_0)  # clip(s, -r, r) in the mode
        db = np.where(k_dead == 0, 0.0, om - k_dead * d)  # sign(w) max(|w| - d, 0) in the mode
        return np.column_stack([om, (-out_flow - D * om + pm - load) / (2 * H), dpm, (u - pv - db / R) / Tg]).ravel()

    def band_value(x, kind, a):
        th, om, pm, pv = x.reshape(M, 4).T
        return (pv[a] - pm[a]) / Tt[a] if kind == "rate" else om[a]

    bands = [("rate", a, r[a]) for a in range(M) if np.isfinite(r[a])] + [("dead", a, d[a]) for a in range(M) if d[a] > 0]
    modes = [np.sign(v) if abs(v) > w else 0.0 for v, w in ((band_value(x, k, a), w) for k, a, w in bands)]
    t, switches = 0.0, 0
    while True:
        events, after = [], []
        for b, (kind, a, w) in enumerate(bands):
            k = modes[b]
            margins = [(1.0, 1.0), (-1.0, -1.0)] if k == 0 else [(k, 0.0)]  # (sign of v, mode after)
            for sign, new in margins:
                def event(t, x, kind=kind, a=a, w=w, sign=sign, k=k):
                    v = band_value(x, kind, a)
                    return w - sign * v if k == 0 else k * v - w
                event.terminal, event.direction = True, -1
                events.append(event)
                after.append((b, new))
        k_rate, k_dead = np.zeros(M), np.ones(M)
        for (kind, a, _), k in zip(bands, modes):
            (k_rate if kind == "rate" else k_dead)[a] = k
        sol = solve_ivp(lambda t, x, kr=k_rate, kd=k_dead: rhs(x, kr, kd), (t, net.Ts), x, method="DOP853",
                        rtol=1e-13, atol=1e-15, max_step=max_step, events=events or None)
        assert sol.success, sol.message
        if sol.status == 0:
            return sol.y[:, -1], switches
        n = next(n for n, te in enumerate(sol.t_events) if len(te))
        t, x = sol.t_events[n][0], sol.y_events[n][0]
        modes[after[n][0]] = after[n][1]
        switches += 1


def one_step(net: Network, x, u, load) -> tuple[np.ndarray, int]:
    plant = make_plant(continuous_model(net))
    assert isinstance(plant, NonidealPlant)
    return plant.step(np.asarray(x, dtype=float), np.asarray(u), np.asarray(load)), plant.switches


SCENARIO2 = pnsmpc.load_scenario("scenario2")


def random_point(seed: int, scale: float = 0.01):
    rng = np.random.default_rng(seed)
    return rng.normal(size=20) * scale, rng.normal(size=5) * 0.1, rng.normal(size=5) * 0.1


ANGLES = (np.kron([0.4, -0.3, 0.5, -0.4, 0.2], [1, 0, 0, 0]) + np.kron(np.ones(5), [0, 1e-3, 0.02, 0.03]),
          np.full(5, 0.05), np.full(5, 0.02))

OVERRIDES = (AreaPlantOptions(2, rate_limit=0.05), AreaPlantOptions(4, deadband=0.0), AreaPlantOptions(5, deadband=1e-3))

REPLAYS = [  # the options, the same per area for the replay, a point where they act
    ("coupling", dict(coupling="nonlinear"), dict(sine=True), ANGLES, 0),
    ("rate_limit", dict(rate_limit=0.01), dict(rate=[0.01] * 5), random_point(2), 10),
    ("deadband", dict(deadband=1e-3), dict(dead=[1e-3] * 5), random_point(2), 5),
    ("all", dict(coupling="nonlinear", rate_limit=0.02, deadband=5e-4, areas=OVERRIDES),
     dict(sine=True, rate=[0.02, 0.05, 0.02, 0.02, 0.02], dead=[5e-4, 5e-4, 5e-4, 0.0, 1e-3]), random_point(2), 10),
]


@pytest.mark.parametrize("case, options, same, point, min_switches", REPLAYS, ids=[c[0] for c in REPLAYS])
def test_one_step_agrees_with_an_independent_integrator(case, options, same, point, min_switches):
    net = with_plant(SCENARIO2, **options)
    ours, switches = one_step(net, *point)
    theirs, their_switches = replay(SCENARIO2, *point, **same)
    assert np.max(np.abs(ours - theirs)) <= REPLAY_TOL
    assert switches == their_switches >= min_switches  # the kinks are inside the step, located by both
    linear = ExactPlant(continuous_model(SCENARIO2)).step(*point)
    assert np.max(np.abs(ours - linear)) > 1e-4  # the imperfection acts on this step


def test_a_graze_between_two_output_times_is_located():
    # one area whose speed, with the governor inside its deadband, peaks 3e-8 above the band
    area = Area(id=1, H=1.0, R=0.05, D=1.0, Tt=0.3, Tg=0.1, u_max=0.5)
    x0, zero = np.array([0.0, 0.0, 0.01, 0.0]), np.zeros(1)

    def inside(t, x):  # the field inside the deadband: no droop
        return [x[1], (x[2] - area.D * x[1]) / (2 * area.H), (x[3] - x[2]) / area.Tt, -x[3] / area.Tg]

    sol = solve_ivp(inside, (0, 1), x0, method="DOP853", rtol=1e-13, atol=1e-15, dense_output=True)
    peak = minimize_scalar(lambda t: -sol.sol(t)[1], bounds=(0.6, 0.75), method="bounded", options={"xatol": 1e-12})
    d = -peak.fun - 3e-8
    net = Network(name="one", areas=(area,), plant=PlantOptions(deadband=d))
    out = replay(net, x0, zero, zero, dead=[d], max_step=2e-3)
    exits = [t for t in np.linspace(peak.x - 0.01, peak.x + 0.01, 2001) if sol.sol(t)[1] > d]
    assert np.floor(exits[0] / GRID_SPACING) == np.floor(exits[-1] / GRID_SPACING)  # no output time inside the dip
    ours, switches = one_step(net, x0, zero, zero)
    assert out[1] == switches == 2
    assert np.max(np.abs(ours - out[0])) <= REPLAY_TOL
    missed = replay(net, x0, zero, zero, dead=[-peak.fun + 1e-6])[0]  # a band the speed does not leave
    assert np.max(np.abs(missed - out[0])) > 5 * REPLAY_TOL  # missing the graze would show


def test_options_that_never_bind_give_the_linear_plant():
    net = with_plant(SCENARIO2, rate_limit=10.0)
    x, u, load = random_point(0)
    ours, switches = one_step(net, x, u, load)
    assert switches == 0
    assert np.max(np.abs(ours - ExactPlant(continuous_model(SCENARIO2)).step(x, u, load))) <= 1e-10


def run(net: Network, **kw) -> pnsmpc.SimulationResult:
    return pnsmpc.simulate_closed_loop(net, pnsmpc.make_controller(net, "D", "zero"), **kw)


OFF = """
[plant]
coupling = "linear"
deadband = 0.0
[[plant.area]]
id = 3
deadband = 0.0
"""


def test_every_option_off_is_the_exact_plant_bit_for_bit(tmp_path):
    path = tmp_path / "off.toml"
    path.write_text(network_to_text(SCENARIO2) + OFF)
    off = pnsmpc.read_network(path)
    assert off.plant != PlantOptions() and off.plant.is_linear(off)
    a, b = run(SCENARIO2), run(off)
    assert b.plant == a.plant == "exact"
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u) and a.eta == b.eta and a.phi == b.phi


def test_the_rate_limit_slows_the_turbines(tmp_path):
    s1 = pnsmpc.load_scenario("scenario1")
    net = dataclasses.replace(s1, Tsim=20, load_steps=s1.load_steps[:2])  # steps at t = 5 and 15
    r = 0.05
    free, limited = run(net), run(with_plant(net, rate_limit=r))
    assert limited.plant == "nonideal(rate_limit=0.05)" and limited.failure is None
    steps = np.abs(np.diff(limited.x[:, 2::4], axis=0))
    assert steps.max() <= r * net.Ts * (1 + 1e-9)
    assert np.abs(np.diff(free.x[:, 2::4], axis=0)).max() > 3 * r
    # area 1's load goes to 0.15 at t = 5: its turbine needs at least 0.135 / r s to reach 90 %
    reach = [int(np.argmax(res.x[:, 2] >= 0.135)) for res in (free, limited)]
    assert reach[0] <= 7 and reach[1] >= 5 + 0.135 / r
    assert limited.eta > free.eta
    pnsmpc.save_mat(limited, tmp_path / "dataSim.mat")
    assert pnsmpc.load_mat(tmp_path / "dataSim.mat").plant == limited.plant


def test_the_deadband_leaves_a_frequency_error_of_the_order_of_the_band():
    net = dataclasses.replace(pnsmpc.load_scenario("scenario1"), Tsim=80)
    d = 1e-3
    free, banded = run(net), run(with_plant(net, deadband=d))
    late = slice(60, None)  # the last load step is at t = 40
    assert np.abs(free.x[late, 1::4]).max() < 0.01 * d
    w = np.abs(banded.x[late, 1::4])
    assert 0.2 * d < w.mean() and w.max() < 3 * d  # the governor does not act inside the band
    assert banded.eta > free.eta


TWO_AREAS = """
name = "two"
Tsim = 10
[[area]]
id = 1
H = 12.0
R = 0.05
D = 0.7
Tt = 0.65
Tg = 0.1
theta_max = 2.0
u_max = 0.5
[[area]]
id = 2
H = 10.0
R = 0.0625
D = 0.9
Tt = 0.4
Tg = 0.1
theta_max = 2.0
u_max = 0.65
[[tie]]
between = [1, 2]
P = 4.0
"""


def test_the_sine_coupling_weakens_large_angle_flows():
    net = network_from_text(TWO_AREAS)
    x0 = np.array([0.6, 0.0, 0.0, 0.0, -0.6, 0.0, 0.0, 0.0])  # a 1.2 rad angle gap
    lin, sine = run(net, x0=x0), run(with_plant(net, coupling="nonlinear"), x0=x0)
    assert sine.plant == "nonideal(coupling=nonlinear)"
    # the tie pulls the areas together with P sin(1.2) < 1.2 P: slower speed changes, a gap that closes later
    assert 0.95 * lin.x[1, 1] < sine.x[1, 1] < 0 < sine.x[1, 5] < 0.95 * lin.x[1, 5]
    gap = lambda res: res.x[:, 0] - res.x[:, 4]  # noqa: E731
    assert gap(sine)[1] > gap(lin)[1] > 0
    small = with_plant(SCENARIO2, coupling="nonlinear")  # the benchmark's angles stay below 0.1 rad
    assert 0 < abs(run(small).eta / run(SCENARIO2).eta - 1) < 1e-4


PNP_SMALL = TWO_AREAS.replace("Tsim = 10", "Tsim = 16") + """
[[area]]
id = 3
H = 8.0
R = 0.08
D = 0.9
Tt = 0.3
Tg = 0.1
u_max = 0.65
[[tie]]
between = [2, 3]
P = 2.0
[[load_step]]
time = 2
area = 1
level = 0.1
[[load_step]]
time = 9
area = 3
level = 0.1
[[event]]
time = 8
action = "plug_in"
area = 3
[plant]
rate_limit = 0.05
[[plant.area]]
id = 3
rate_limit = 0.02
"""


def test_networks_with_events_run_on_the_plant_with_imperfections():
    net = network_from_text(PNP_SMALL)
    res, free = (pnsmpc.simulate_closed_loop(n, pnsmpc.make_controller(network_at(n, 0), "D", "zero"))
                 for n in (net, dataclasses.replace(net, plant=PlantOptions())))
    assert res.plant == "nonideal(rate_limit=0.05; area 3: rate_limit=0.02)" and free.plant == "exact"
    assert res.failure is None and [e["accepted"] for e in res.events] == [True]
    steps = np.abs(np.diff(res.x[:, 2::4], axis=0))
    assert np.nanmax(steps[:, :2]) <= 0.05 * (1 + 1e-9) and np.nanmax(steps[8:, 2]) <= 0.02 * (1 + 1e-9)
    assert np.nanmax(np.abs(np.diff(free.x[:, 2::4], axis=0))) > 0.1


def test_a_plant_other_than_the_networks_is_refused_before_any_step():
    net = with_plant(SCENARIO2, deadband=1e-3)
    ctrl = pnsmpc.make_controller(net, "D", "zero")
    with pytest.raises(ModelError, match=r"plant: expected None \(the network's plant\) for network 'scenario2', "
                       r"whose \[plant\] table sets deadband=0\.001, found the linear plant 'cvodes', which would "
                       r"not simulate it"):
        pnsmpc.simulate_closed_loop(net, ctrl, plant="cvodes")
    obj = SampledPlant(ExactPlant(continuous_model(SCENARIO2)), np.zeros(20))
    with pytest.raises(ModelError, match=r"found the plant object 'exact', which would not simulate it"):
        pnsmpc.simulate_closed_loop(net, ctrl, plant=obj)
    with pytest.raises(ModelError, match=r"found the linear plant 'exact', which would not simulate it"):
        EventPlant(net, "exact")


def test_a_plant_error_names_the_time_in_the_run():
    class Failing:
        name, Ts = "failing", 1.0

        def __init__(self):
            self.calls = 0

        def step(self, x, u, load):
            self.calls += 1
            if self.calls == 3:
                raise PlantError(0.25, "diverged")
            return x

    plant = SampledPlant(Failing(), np.zeros(4))
    plant.advance(np.zeros(1), np.zeros(1))
    plant.advance(np.zeros(1), np.zeros(1))
    with pytest.raises(PlantError, match=r"plant stopped at t = 2\.25 s: diverged") as info:
        plant.advance(np.zeros(1), np.zeros(1))
    assert info.value.time == 2.25
