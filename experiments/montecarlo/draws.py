"""The random draws of one Monte Carlo run: load steps, plant mismatch, measurement noise.

Run ``r`` of scenario ``s`` in a study of seed ``K`` draws everything from one generator,
``numpy.random.default_rng(numpy.random.SeedSequence([K, s, r]))`` (a scenario given by name,
``"pnp"`` or a network file's, enters as :func:`scenario_entropy`), and from nothing else, so
a run's numbers do not depend on the number of workers, the scheduler or the order in which
runs complete. The draws are taken in a fixed order, and each is a fixed transformation of
standard variates, so the same ``(K, s, r)`` gives the same *shape* of draw whatever the
study's mismatch ``F``, load range or noise level (runs pair up across studies too):

1. mismatch: one ``v ~ U[-1, 1]`` per area and parameter (``H, R, D, Tt, Tg``, in state
   order), then one per tie-line (``P_ij``, in tie order); the plant's value is the
   nominal one times ``1 + F v``, so every factor lies in ``[1 - F, 1 + F]``;
2. load steps, in the benchmark's ranges (its three scenarios, Tables 3-5 of the paper):
   a count in ``[M, 2M]`` (the scenarios have 5, 8 and 6 steps for 4, 5 and 4 areas),
   then for each step a sample in ``[5, 40]`` (their first and last step times), an area,
   and a level ``L w`` with ``w ~ U[-1, 1]``; ``L`` defaults to the scenario's largest
   ``|level|`` (0.28, 0.22, 0.2). Levels are absolute, as in the network files; a step
   drawn at the sample and area of a later one is dropped (the later level holds, as it
   would: the load profile is that of every draw), so a network has one step per sample
   and area;
3. measurement noise ``sigma * N(0, 1)`` on every state at every sample (drawn only when
   ``sigma > 0``, after the rest, so it does not change the loads or the plant).
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np

from pnsmpc.network.network import LoadStep, Network

__all__ = ["AREA_PARAMETERS", "STEP_TIMES", "RunDraw", "default_load_max", "draw_run", "run_networks",
           "scenario_entropy"]

AREA_PARAMETERS = ("H", "R", "D", "Tt", "Tg")
"""Area parameters that deviate in the plant, in draw order."""

STEP_TIMES = (5, 40)
"""First and last sample of a drawn load step (inclusive): the benchmark scenarios' range."""


@dataclass(frozen=True)
class RunDraw:
    """Everything random about one run.

    Attributes
    ----------
    seed, run : int
    scenario : int or str
        The generator's entropy is ``SeedSequence([seed, scenario_entropy(scenario), run])``.
    area_factors : ndarray, shape (M, 5)
        Plant / nominal ratio of ``H, R, D, Tt, Tg`` of each area (state order).
    tie_factors : ndarray, shape (n_ties,)
        Plant / nominal ratio of each tie's ``P_ij`` (tie order).
    load_steps : tuple of LoadStep
        The run's load steps (area ids, absolute levels), in draw order.
    noise : ndarray, shape (Tsim, n), or None
        Measurement noise added to x(k) before the controller sees it.
    """

    seed: int
    scenario: int | str
    run: int
    area_factors: np.ndarray
    tie_factors: np.ndarray
    load_steps: tuple[LoadStep, ...]
    noise: np.ndarray | None

    @property
    def mismatch(self) -> float:
        """Root mean square of the relative parameter deviations ``factor - 1``."""
        dev = np.concatenate((self.area_factors.ravel(), self.tie_factors)) - 1.0
        return float(np.sqrt(np.mean(dev**2)))


def scenario_entropy(scenario: int | str) -> int:
    """The scenario's entry in ``SeedSequence([K, s, r])``: its number (1, 2, 3), or for a name the
    first 8 bytes of its SHA-256 as an integer (the same in every process and on every machine)."""
    if isinstance(scenario, str):
        return int.from_bytes(hashlib.sha256(scenario.encode("utf-8")).digest()[:8], "big")
    return int(scenario)


def default_load_max(network: Network) -> float:
    """The largest ``|level|`` of the network's own load steps (0.0 when it has none)."""
    return max((abs(s.level) for s in network.load_steps), default=0.0)


def draw_run(network: Network, seed: int, scenario: int | str, run: int, *, mismatch: float,
             load_max: float, noise: float = 0.0) -> RunDraw:
    """Draw run ``run`` of ``scenario`` from ``SeedSequence([seed, scenario_entropy(scenario), run])``.

    Parameters
    ----------
    network : Network
        The nominal network (areas, ties, ``Tsim``).
    seed, run : int
        Non-negative integers.
    scenario : int or str
        A scenario number or a network's name (:func:`scenario_entropy`); with ``seed`` and
        ``run`` the only source of randomness.
    mismatch : float
        ``F`` in ``[0, 1)``: each plant parameter is the nominal one times a factor in
        ``[1 - F, 1 + F]``.
    load_max : float
        Largest ``|level|`` of a drawn load step.
    noise : float
        Standard deviation of the measurement noise on x (0: none).

    Returns
    -------
    RunDraw
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), scenario_entropy(scenario), int(run)]))
    M = network.n_areas
    area_factors = 1.0 + mismatch * rng.uniform(-1.0, 1.0, size=(M, len(AREA_PARAMETERS)))
    tie_factors = 1.0 + mismatch * rng.uniform(-1.0, 1.0, size=len(network.ties))
    count = int(rng.integers(M, 2 * M, endpoint=True))
    times = rng.integers(STEP_TIMES[0], STEP_TIMES[1], size=count, endpoint=True)
    areas = rng.integers(0, M, size=count)
    levels = load_max * rng.uniform(-1.0, 1.0, size=count)
    ids = network.area_ids
    drawn = [LoadStep(time=int(t), area=ids[int(a)], level=float(v)) for t, a, v in zip(times, areas, levels)]
    last = {(s.time, s.area): k for k, s in enumerate(drawn)}  # a later draw at the same (time, area) wins
    steps = tuple(s for k, s in enumerate(drawn) if last[(s.time, s.area)] == k)
    x_noise = noise * rng.standard_normal((network.Tsim, network.n_states)) if noise > 0 else None
    return RunDraw(seed=int(seed), scenario=scenario, run=int(run), area_factors=area_factors,
                   tie_factors=tie_factors, load_steps=steps, noise=x_noise)


def run_networks(network: Network, draw: RunDraw) -> tuple[Network, Network]:
    """The run's network (nominal parameters, drawn loads) and its plant (drawn parameters too).

    Parameters
    ----------
    network : Network
        The nominal network.
    draw : RunDraw

    Returns
    -------
    run_network, plant_network : Network
        ``run_network`` is what the controller was designed for, with the run's loads
        (its loads, weights and bounds define eta and Phi); ``plant_network`` is the plant.
    """
    run_net = dataclasses.replace(network, load_steps=draw.load_steps)
    areas = tuple(dataclasses.replace(a, **{p: getattr(a, p) * float(f) for p, f in zip(AREA_PARAMETERS, row)})
                  for a, row in zip(network.areas, draw.area_factors))
    ties = tuple(dataclasses.replace(t, P=t.P * float(f)) for t, f in zip(network.ties, draw.tie_factors))
    plant = dataclasses.replace(run_net, name=f"{network.name}-plant", areas=areas, ties=ties)
    return run_net, plant
