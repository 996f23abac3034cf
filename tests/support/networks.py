"""Networks built for the tests and benchmarks from the built-in scenarios."""

from __future__ import annotations

import dataclasses

from pnsmpc import load_scenario

__all__ = ["stressed_scenario2", "with_theta_max"]


def with_theta_max(net, theta_max: float):
    """``net`` with every area's angle bound ``theta_max``."""
    return dataclasses.replace(net, areas=tuple(dataclasses.replace(a, theta_max=theta_max) for a in net.areas))


def stressed_scenario2():
    """Scenario 2 with doubled load steps and |dtheta| <= 0.004: angle and input bounds bind,
    the active set changes, and four steps of the closed loop have no feasible point."""
    net = load_scenario(2)
    net = dataclasses.replace(net, load_steps=tuple(dataclasses.replace(s, level=2.0 * s.level)
                                                    for s in net.load_steps))
    return with_theta_max(net, 0.004)
