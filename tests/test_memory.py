"""What a run needs in memory (pnsmpc.control.preflight.controller_memory), against what it takes.

The estimates count the dominant arrays of each formulation from their shapes; here they are
compared with the peak resident memory of real builds (make_controller and one step), each
measured in a forked child of one fresh process (the peak is reset before the build and read
after it from /proc/self/status: VmHWM - VmRSS at the fork).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

import pnsmpc
from pnsmpc.control import preflight
from pnsmpc.control.preflight import LOCAL_SHAPES, check_memory, controller_memory
from pnsmpc.errors import NetworkError
from pnsmpc.network.synthetic import synthetic_network

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, os, sys
import numpy as np
import pnsmpc
from pnsmpc.network.synthetic import synthetic_network


def status(key):
    return next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith(key))


def build(kind, mpc, M, N):  # in a forked child: a fresh heap; the parent has built nothing (no threads yet)
    net = synthetic_network(M, "grid", 1, None, 30, None, N=N)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        base = status("VmRSS:")
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # reset the peak to the current resident set
        ctrl = pnsmpc.make_controller(net, "Dss", mpc, controller=kind)
        ctrl.step(np.zeros(net.n_states), net.load_profile()[-1])
        os.write(write, str(status("VmHWM:") - base).encode())
        os._exit(0)
    os.close(write)
    return pid, read


cases = json.loads(sys.argv[1])
peaks = []
for k in range(0, len(cases), 3):  # three children at a time
    children = [build(*case) for case in cases[k:k + 3]]
    for pid, read in children:
        os.waitpid(pid, 0)
        peaks.append(int(os.read(read, 64)))
print(json.dumps(peaks))
"""

CASES = [  # (controller, mpc, areas, horizon): three sizes of each formulation, in order of size
    ("centralized", "full", 4, 60), ("centralized", "zero", 60, 40), ("admm", "zero", 4, 60),
    ("centralized", "full", 4, 90), ("centralized", "zero", 10, 400), ("admm", "zero", 7, 80),
    ("centralized", "full", 4, 130), ("centralized", "zero", 100, 40), ("admm", "zero", 4, 120),
]


def test_estimates_are_within_a_factor_2_of_the_measured_peak():
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(CASES)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = []
    for (kind, mpc, M, N), peak in zip(CASES, json.loads(proc.stdout)):
        estimate = controller_memory(synthetic_network(M, "grid", 1, None, 30, None, N=N), kind, "Dss", mpc)
        table.append((kind, mpc, M, N, estimate.path, estimate.build / 2**20, peak / 2**20))
    assert [row[4] for row in table] == ["condensed", "sparse", "local"] * 3
    report = "\n".join(f"{k} MPC{m} M={M} N={N} ({p}): estimate {e:.0f} MB, measured {r:.0f} MB"
                       for k, m, M, N, p, e, r in table)
    assert all(0.5 <= e / r <= 2.0 for *_, e, r in table), report
    for path in range(3):  # the sizes differ enough to test the growth, not a constant
        assert table[6 + path][6] > 1.5 * table[path][6], report


def test_local_shapes_are_the_built_controllers():
    net = dataclasses.replace(pnsmpc.load_scenario("scenario2"), mpc=pnsmpc.MpcSettings(N=12))
    for kind, mpc in (("decentralized", "zero"), ("jacobi", "zero"), ("admm", "zero"), ("pnp-dempc", "diag")):
        ctrl = pnsmpc.make_controller(net, "Dss", mpc, controller=kind)
        built = [(a.solver.condensed.qp.nz, a.solver.condensed.qp.nth)
                 for a in (ctrl.local.values() if kind == "pnp-dempc" else ctrl.areas)]
        assert built == [LOCAL_SHAPES[kind](12, len(net.neighbours(i))) for i in range(net.n_areas)], kind


def _mesh(N: int):
    return synthetic_network(7, "grid", 1, None, 30, None, N=N)


def test_a_7_area_mesh_is_estimated_as_measured_and_refused_naming_the_horizon():
    # measured by a user: N = 300 peaked at 1.29 GB, N = 1000 at 12.9 GB (--mpc diag)
    for N, measured in ((300, 1.29e9), (1000, 12.9e9)):
        assert 0.5 <= controller_memory(_mesh(N), mpc="diag").total / measured <= 2.0
    with pytest.raises(NetworkError, match=r"^mpc\.N: expected a horizon of at most (\d+) for the centralized "
                                           r"controller \(condensed formulation, D, MPCdiag\) of 7 areas") as info:
        check_memory(_mesh(1000), mpc="diag", limit=8 * 2**30)
    largest = int(info.value.detail.split("at most ")[1].split()[0])
    assert controller_memory(_mesh(largest), mpc="diag").total <= 8 * 2**30 < \
        controller_memory(_mesh(largest + 1), mpc="diag").total
    assert 600 < largest < 900  # a horizon of 2316 would need about 70 GB


def test_the_sparse_and_distributed_formulations_are_checked_before_work(monkeypatch):
    two = synthetic_network(2, "grid", 1, None, 30, None, N=100000)
    sparse = controller_memory(two, "centralized", "D", "zero")
    assert sparse.path == "sparse"
    tenth = controller_memory(dataclasses.replace(two, mpc=pnsmpc.MpcSettings(N=10000)), "centralized", "D", "zero")
    assert 9.0 <= sparse.build / (tenth.build - preflight.LIBRARIES) <= 11.0  # linear in the horizon
    monkeypatch.setattr(preflight, "memory_limit", lambda: sparse.total // 2)
    for kind in ("centralized", "admm"):
        with pytest.raises(NetworkError, match=r"^mpc\.N: expected a horizon of at most \d+ for "):
            pnsmpc.make_controller(two, "Dss", "zero", controller=kind)  # refused at once, nothing built
    assert check_memory(two, controller="my_agc:factory") is None  # a user's controller: its author's to know
