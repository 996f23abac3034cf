"""Research findings behind the distributed LMI's gain ladder (benchmarks.diag_distributed_lmi):
on the benchmark's M = 1000 network the plain local LQR gains admit no certified decomposition."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks.diag_distributed_lmi import joint_feasibility, neighbourhood
from lmi import LmiNumericalError
from lmi._distributed_local import local_lmi, local_lqr, validated
from lmi.distributed import RUNG_ROUNDS, design_distributed
from pnsmpc.mpc.distributed_terminal import area_subsystems
from pnsmpc.network.synthetic import synthetic_network


@pytest.fixture(scope="module")
def m1000():
    net = synthetic_network(1000, seed=1)
    subs = area_subsystems(net, np.abs(net.load_profile()).max(axis=0))
    return subs, validated(subs)[1]


def test_plain_local_gains_admit_no_decomposed_certificate_near_area_437(m1000):
    """Why the ladder: the LMIs (2) of the 33 areas within 3 ties of area 437 (the ties to the
    rest left free: a relaxation) are jointly infeasible with the plain local LQR gains, by a
    checked Farkas certificate, and feasible with the gain weight 0.1."""
    from lmi._distributed_local import tie_keys as keys_of
    from lmi.distributed import DEFAULT_EPS, _scale_of

    full, nbrs = m1000
    subs = validated(full)[0]
    keep = neighbourhood(nbrs, 437, 3)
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


def test_the_ladder_certifies_where_the_plain_gains_fail_near_area_437(m1000):
    """The 17 areas within 2 ties of area 437, as a network of their own (each keeps its A_ii, so
    its ties to the rest act as ties to buses at rest): the plain gains find no certified design in
    100 rounds; the ladder's second rung (non-output weights 0.1, R x 0.1) does, and so does the
    rung (0.1, 1) given as a number."""
    full, nbrs = m1000
    keep = neighbourhood(nbrs, 437, 2)
    subs = {a: dataclasses.replace(full[a], coupling={j: C for j, C in full[a].coupling.items() if j in keep})
            for a in sorted(keep)}
    assert len(subs) == 17
    with pytest.raises(LmiNumericalError, match=r"stays infeasible.*gain rungs \(w, r\) tried: \(\(1\.0, 1\.0\),\)"):
        design_distributed(subs, gain_ladder=(1.0,), max_iterations=100)
    d = design_distributed(subs)
    assert (d.gain_weight, d.input_weight) == (0.1, 0.1) and d.iterations > RUNG_ROUNDS  # first rung given up
    old_rung = design_distributed(subs, gain_ladder=(1.0, 0.1))
    assert (old_rung.gain_weight, old_rung.input_weight) == (0.1, 1.0)
    for design in (d, old_rung):
        assert design.certificate.passed and design.certificate.decrease_ok and design.certificate.schur_ok
