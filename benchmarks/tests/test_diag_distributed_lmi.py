"""Research finding behind the distributed LMI's gain ladder (benchmarks.diag_distributed_lmi)."""

from __future__ import annotations

import numpy as np

from lmi._distributed_local import local_lmi, local_lqr, validated
from pnsmpc.mpc.distributed_terminal import area_subsystems
from pnsmpc.network.synthetic import synthetic_network


def _margin(net):
    return np.abs(net.load_profile()).max(axis=0)


def test_plain_local_gains_admit_no_decomposed_certificate_near_area_437():
    """Why the ladder: the LMIs (2) of the 33 areas within 3 ties of area 437 (M = 1000 network,
    the ties to the rest left free: a relaxation) are jointly infeasible with the plain local LQR
    gains, by a checked Farkas certificate, and feasible with the gain weight 0.1."""
    from benchmarks.diag_distributed_lmi import joint_feasibility
    from lmi._distributed_local import tie_keys as keys_of
    from lmi.distributed import DEFAULT_EPS, _scale_of

    net = synthetic_network(1000, seed=1)
    subs, nbrs = validated(area_subsystems(net, _margin(net)))
    keep = {437}
    for _ in range(3):
        keep |= {j for a in keep for j in nbrs[a]}
    areas = [a for a in subs if a in keep]
    scale, keys = _scale_of(subs), keys_of(tuple(subs), nbrs)  # as design_distributed does
    out = {}
    for w in (1.0, 0.1):
        locs = {a: local_lmi(a, subs, nbrs, keys, local_lqr(a, subs[a], scale, w), DEFAULT_EPS, scale) for a in areas}
        out[w] = joint_feasibility(locs, areas, 1e-7)
    plain = out[1.0]
    assert len(areas) == 33 and plain["status"] == "PrimalInfeasible"
    assert plain["farkas_b_z"] < -1.0 and plain["farkas_min_rel_eig"] > -1e-9
    assert plain["feasible_needs_norm1_at_least"] > 1e6  # no S_i, Z_e of any sensible size
    assert out[0.1]["status"] == "Solved"
