"""The reduction of ANDES cases to the benchmark model, checked by hand computations and by ANDES itself.

Kundur's two-area system (``kundur/kundur_full.xlsx``: 4 GENROU, 4 TGOV1, 900 MVA
machines on a 100 MVA base) is the reference: its areas are aggregated by hand from the
case's machine-base data, its tie coefficient is recomputed from the lines' data with
plain numpy and a finite-difference linearization (not the Kron formula), and its
inter-area mode is compared with ANDES's own eigenvalue analysis.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import andes
import numpy as np
import pytest
import scipy.signal as sig

from experiments.andes.case import andes_messages, load_case
from experiments.andes.cli import main
from experiments.andes.errors import INSTALL_HINT, AndesCaseError, UnsupportedDeviceError
from experiments.andes.governor import fit_cascade, ieeeg1_response, primary_response, tgov1_response
from experiments.andes.reduce import reduce_case
from experiments.andes.synchronizing import kron_reduce, synchronizing_coefficients, unlinked_share
from pnsmpc import continuous_model, read_network

KUNDUR = "kundur/kundur_full.xlsx"


@pytest.fixture(scope="module")
def kundur():
    return reduce_case(KUNDUR)


@pytest.fixture(scope="module")
def kundur_system():
    return load_case(KUNDUR)


def test_kundur_areas_aggregated_by_hand_from_machine_base_data(kundur, kundur_system):
    ss = kundur_system
    sb = ss.config.mva
    gen, gov = ss.GENROU, ss.TGOV1
    area_of_bus = dict(zip(ss.Bus.idx.v, ss.Bus.area.v))
    for area in kundur.network.areas:
        rows = [i for i in range(gen.n) if area_of_bus[gen.bus.v[i]] == area.id]
        H = sum(gen.M.vin[i] / 2 * gen.Sn.v[i] / sb for i in rows)            # M = 2H on machine base
        gain = sum((gen.Sn.v[i] / sb) / gov.R.vin[list(gov.syn.v).index(gen.idx.v[i])] for i in rows)
        assert area.H == pytest.approx(H, rel=1e-12)
        assert 1 / area.R == pytest.approx(gain, rel=1e-12)
        assert area.D == 0.0                                                   # GENROU D = 0, TGOV1 Dt = 0
    assert [a.H for a in kundur.network.areas] == pytest.approx([117.0, 111.15])
    assert [1 / a.R for a in kundur.network.areas] == pytest.approx([360.0, 360.0])
    assert kundur.network.area_ids == (1, 2) and kundur.frequency == 60.0 and kundur.base_mva == 100.0
    assert all(a.theta_max == pytest.approx(math.pi / 6 / (2 * math.pi * 60)) for a in kundur.network.areas)


def test_kundur_headroom_is_rating_less_dispatch(kundur, kundur_system):
    # VMAX = 33 p.u. (machine base) is no limit here: each 900 MVA unit can add 9 p.u. less its output
    p = kundur_system.StaticGen.get(src="p", idx=[1, 2, 3, 4], attr="v")
    assert [a.u_max for a in kundur.network.areas] == pytest.approx([18 - p[0] - p[1], 18 - p[2] - p[3]], rel=1e-9)


def _bus_admittance(ss) -> np.ndarray:
    """Bus admittance matrix from the Line and Shunt data, pi model with off-nominal taps."""
    pos = {b: k for k, b in enumerate(ss.Bus.idx.v)}
    Y = np.zeros((ss.Bus.n, ss.Bus.n), complex)
    ln = ss.Line
    for i in range(ln.n):
        if not ln.u.v[i]:
            continue
        a, b = pos[ln.bus1.v[i]], pos[ln.bus2.v[i]]
        ys = 1 / complex(ln.r.v[i], ln.x.v[i])
        half = complex(ln.g.v[i], ln.b.v[i]) / 2
        t = ln.tap.v[i] * np.exp(1j * ln.phi.v[i])
        Y[a, a] += (ys + half + complex(ln.g1.v[i], ln.b1.v[i])) / abs(t) ** 2
        Y[b, b] += ys + half + complex(ln.g2.v[i], ln.b2.v[i])
        Y[a, b] -= ys / np.conj(t)
        Y[b, a] -= ys / t
    for i in range(ss.Shunt.n):
        Y[pos[ss.Shunt.bus.v[i]], pos[ss.Shunt.bus.v[i]]] += ss.Shunt.u.v[i] * complex(ss.Shunt.g.v[i], ss.Shunt.b.v[i])
    for i in range(ss.PQ.n):
        k = pos[ss.PQ.bus.v[i]]
        Y[k, k] += complex(ss.PQ.p0.v[i], -ss.PQ.q0.v[i]) / ss.Bus.v.v[k] ** 2
    return Y


def test_kundur_tie_equals_a_finite_difference_of_the_network(kundur, kundur_system):
    """Machines as voltage sources behind x'_d, the network solved for the bus voltages, angles perturbed."""
    ss = kundur_system
    pos = {b: k for k, b in enumerate(ss.Bus.idx.v)}
    Y = _bus_admittance(ss)
    V = ss.Bus.v.v * np.exp(1j * ss.Bus.a.v)
    gen = ss.GENROU
    bus = np.array([pos[b] for b in gen.bus.v])
    y = 1 / (gen.ra.v + 1j * gen.xd1.v)
    S = (ss.StaticGen.get(src="p", idx=list(gen.gen.v), attr="v")
         + 1j * ss.StaticGen.get(src="q", idx=list(gen.gen.v), attr="v"))
    E = V[bus] + np.conj(S / V[bus]) / y
    area = np.array([ss.Bus.area.v[k] for k in bus])
    Yb = Y.copy()
    np.add.at(Yb, (bus, bus), y)

    def power(E):
        source = np.zeros(len(V), complex)
        np.add.at(source, bus, y * E)
        Vb = np.linalg.solve(Yb, source)
        return np.real(E * np.conj(y * (E - Vb[bus])))

    # the machines' power at the power flow, to its tolerance
    assert power(E) == pytest.approx([m.p0 for m in kundur.areas[0].machines + kundur.areas[1].machines], rel=1e-6)
    eps = 1e-6
    for i, j in ((1, 2), (2, 1)):
        shift = np.where(area == j, eps, 0.0)
        dP = (power(E * np.exp(1j * shift)) - power(E * np.exp(-1j * shift))) / (2 * eps)
        S_ij = -dP[area == i].sum()
        assert kundur.area_synchronizing[i - 1, j - 1] == pytest.approx(S_ij, rel=1e-7)
    mean = (kundur.area_synchronizing[0, 1] + kundur.area_synchronizing[1, 0]) / 2
    assert kundur.network.ties[0].P == pytest.approx(2 * math.pi * 60 * mean, rel=1e-12)
    assert kundur.network.ties[0].between == (1, 2) and kundur.dropped_coupling_share == 0.0


def test_kundur_inter_area_mode_matches_andes_eigenvalue_analysis(kundur):
    """ANDES linearizes the full model (GENROU, exciters, constant-impedance loads): its lowest
    electromechanical mode is the inter-area one; the reduced model's tie and inertias give it within 3 %."""
    ss = load_case(KUNDUR)
    with andes_messages():
        ss.TDS.init()
        ss.EIG.run()
    mu = ss.EIG.mu
    hz = mu.imag / (2 * np.pi)
    zeta = -mu.real / np.abs(mu)
    electromechanical = np.sort(hz[(hz > 0.4) & (hz < 2.0) & (zeta < 0.3)])
    assert len(electromechanical) == 3                                        # one inter-area, two local modes
    reduced = np.linalg.eigvals(continuous_model(kundur.network).A)
    oscillatory = reduced[reduced.imag > 0.5 * 2 * np.pi * 0.4].imag / (2 * np.pi)
    assert len(oscillatory) == 1
    assert oscillatory[0] == pytest.approx(electromechanical[0], rel=0.03)


def test_two_machine_kron_reduction_is_the_series_reactance():
    """Two internal nodes behind x1, x2 joined by a line x, no load: K = E1 E2 cos(d12) / (x1 + x + x2)."""
    x1, x, x2 = 0.3, 0.5, 0.2
    Y = np.array([[1, -1], [-1, 1]]) / (1j * x)
    E = np.array([1.05 * np.exp(0.4j), 0.98 * np.exp(-0.1j)])
    K = synchronizing_coefficients(kron_reduce(Y, np.array([0, 1]), 1 / np.array([1j * x1, 1j * x2])), E)
    assert K[0, 1] == pytest.approx(1.05 * 0.98 * np.cos(0.5) / (x1 + x + x2), rel=1e-12)
    assert K[1, 0] == pytest.approx(K[0, 1], rel=1e-12) and K[0, 0] == 0.0


def test_unlinked_share_counts_pairs_without_a_branch():
    s = np.array([[0, 4.0, 1.0], [6.0, 0, 2.0], [1.0, 2.0, 0]])
    assert unlinked_share(s, (1, 2, 3), [(2, 1), (2, 3)]) == pytest.approx(2.0 / (10.0 + 2.0 + 4.0))
    assert unlinked_share(s, (1, 2, 3), [(1, 2), (1, 3), (2, 3)]) == 0.0


def test_series_compensated_boundary_the_tie_sum_is_negative_the_kron_coefficient_positive():
    """WECC (wecc/wecc_full.xlsx): 45 lines of negative reactance, some on area boundaries."""
    red = reduce_case("wecc/wecc_full.xlsx")
    ss = load_case("wecc/wecc_full.xlsx")
    V = dict(zip(ss.Bus.idx.v, ss.Bus.v.v * np.exp(1j * ss.Bus.a.v)))
    ln = ss.Line
    tie_sum = {}
    for b in red.boundary:
        i = ln.idx2uid(b.idx)
        susceptance = -(1 / complex(ln.r.v[i], ln.x.v[i])).imag
        va, vb = V[b.bus1], V[b.bus2]
        pair = tuple(sorted((b.area1, b.area2)))
        tie_sum[pair] = tie_sum.get(pair, 0.0) + abs(va) * abs(vb) * susceptance * np.cos(np.angle(va) - np.angle(vb))
    assert sorted(tie_sum) == [t.between for t in red.network.ties] == [(1, 2), (1, 3), (2, 3)]
    assert all(v < 0 for v in tie_sum.values())
    assert all(t.P > 0 for t in red.network.ties)


def test_primary_response_matches_scipy_on_one_tgov1():
    H, D, gain = 50.0, 2.0, 20.0
    num, den = tgov1_response(0.5, 2.1, 7.0)
    ours = primary_response(H, D, [gain], [(num, den)], horizon=150.0, step=0.05)
    t = 0.05 * np.arange(1, 3001)
    closed = np.polyadd(np.polymul([2 * H, D], den), gain * np.array(num))
    _, theirs = sig.step((-np.array(den), closed), T=np.concatenate([[0.0], t]))
    assert ours == pytest.approx(theirs[1:], abs=1e-9 * np.max(np.abs(theirs)))
    assert ours[-1] == pytest.approx(-1 / (D + gain), rel=1e-3)


def test_ieeeg1_response_has_unit_gain_and_the_stages_first_moment():
    T = {"T1": 1.0, "T2": 2.0, "T3": 0.1, "T4": 0.4, "T5": 10.0, "T6": 0.05, "T7": 0.1}
    K = np.array([0.2, 0.0, 0.3, 0.0, 0.0, 0.2, 0.0, 0.3])
    num, den = ieeeg1_response(T, K)
    assert num[-1] / den[-1] == pytest.approx(1.0)
    moment = den[-2] / den[-1] - num[-2] / num[-1]
    stages = 0.2 * 0.4 + 0.3 * 10.4 + 0.2 * 10.45 + 0.3 * 10.55
    assert moment == pytest.approx(T["T1"] - T["T2"] + T["T3"] + stages)


def test_fitted_cascade_beats_its_first_moment_start_and_reports_its_residual(kundur):
    members = kundur.areas[0]
    args = (sum(m.M for m in members.machines) / 2, 0.0, [g.gain for g in members.governors],
            [g.response for g in members.governors], [g.valve for g in members.governors])
    fit = fit_cascade(*args)
    target = primary_response(*args[:4])

    def residual(Tg, Tt):
        cascade = primary_response(args[0], 0.0, [sum(args[2])], [((1.0,), tuple(np.polymul([Tg, 1], [Tt, 1])))])
        return np.sqrt(np.mean((cascade - target) ** 2)) / np.max(np.abs(target))

    assert fit.start == pytest.approx((0.49, 4.9))                           # TGOV1 T1 and T3 - T2
    assert fit.residual == pytest.approx(residual(fit.Tg, fit.Tt), rel=1e-9)
    assert fit.residual < 0.5 * residual(*fit.start)
    assert (kundur.network.areas[0].Tg, kundur.network.areas[0].Tt) == (fit.Tg, fit.Tt)


def test_ieeeg1_with_two_machines_is_one_governor_of_their_area():
    red = reduce_case("kundur/kundur_ieeeg1.xlsx")
    area2 = red.areas[1]
    assert [g.machines for g in area2.governors] == [(3, 4.0)]
    assert area2.governors[0].rating == 1800.0 and 1 / red.network.areas[1].R == pytest.approx(10 * 18)


# ---- refusals -----------------------------------------------------------------------------------

def test_a_case_that_does_not_load_is_refused(tmp_path):
    with pytest.raises(AndesCaseError, match="neither"):
        reduce_case(tmp_path / "missing.xlsx")
    garbage = tmp_path / "garbage.xlsx"
    garbage.write_text("not a workbook")
    with pytest.raises(AndesCaseError, match="expected a readable ANDES case"):
        reduce_case(garbage)
    with pytest.raises(AndesCaseError, match="dynamic data"):
        reduce_case("kundur/kundur.raw", tmp_path / "missing.dyr")


def _kundur_json_without_areas(tmp_path):
    data = json.loads(Path(andes.get_case("kundur/kundur_full.json")).read_text())
    for bus in data["Bus"]:
        del bus["area"]
    path = tmp_path / "no_areas.json"
    path.write_text(json.dumps(data))
    return path


def test_cases_without_areas_or_with_one_area_are_refused(tmp_path):
    with pytest.raises(AndesCaseError, match=r"expected an area \(Bus.area\) on every bus"):
        reduce_case(_kundur_json_without_areas(tmp_path))
    with pytest.raises(AndesCaseError, match=r"at least two areas \(Bus.area\), found \[1\]"):
        reduce_case("smib/SMIB.xlsx")


@pytest.mark.parametrize("case, model, idx", [("ieee14/ieee14_gast.xlsx", "GAST", "GAST_1"),
                                              ("ieee14/ieee14_plbvfu1.xlsx", "PLBVFU1", "PLBVFU1_1")])
def test_unknown_governor_or_machine_is_refused_by_name(case, model, idx):
    with pytest.raises(UnsupportedDeviceError) as info:
        reduce_case(case)
    assert (info.value.model, info.value.idx) == (model, idx)
    assert f"found {model} " in str(info.value) and repr(idx) in str(info.value)


def test_an_area_without_governor_is_refused():
    with pytest.raises(AndesCaseError, match="area 1: expected at least one governor"):
        reduce_case("kundur/kundur.raw", andes.get_case("kundur/kundur_gencls.dyr"))


# ---- command line -------------------------------------------------------------------------------

def test_cli_writes_the_reduced_network(tmp_path, kundur):
    out = tmp_path / "kundur.toml"
    assert main(["reduce", KUNDUR, "--out", str(out)]) == 0
    assert read_network(out) == kundur.network


@pytest.mark.parametrize("case", ["no/such/case.xlsx", "smib/SMIB.xlsx", "ieee14/ieee14_gast.xlsx"])
def test_cli_refuses_a_bad_case_in_one_line_and_writes_nothing(tmp_path, case, capsys):
    out = tmp_path / "net.toml"
    assert main(["reduce", case, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("python -m experiments.andes reduce: error: ")
    assert list(tmp_path.iterdir()) == []


def test_cli_refuses_an_out_that_cannot_be_written(tmp_path, capsys):
    for out in (tmp_path / "missing" / "net.toml", tmp_path):
        assert main(["reduce", KUNDUR, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--out {out}: expected" in err
    assert list(tmp_path.iterdir()) == []


def test_cli_without_andes_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "andes", None)
    for name in [m for m in sys.modules if m.startswith("experiments.andes.") and m != "experiments.andes.cli"]:
        monkeypatch.delitem(sys.modules, name)
    out = tmp_path / "net.toml"
    assert main(["reduce", KUNDUR, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and INSTALL_HINT in err
    assert not out.exists()


@pytest.mark.parametrize("argv", [["fidelity", KUNDUR, "--tf", "1", "--dt", "0.3"],
                                  ["fidelity", KUNDUR, "--area", "7", "--tf", "1"],
                                  ["speed", KUNDUR, "--samples", "0"],
                                  ["reduce", KUNDUR, "--Ts", "-1", "--out", "net.toml"]])
def test_cli_refuses_bad_settings_in_one_line(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"python -m experiments.andes {argv[0]}: error: ")
    assert list(tmp_path.iterdir()) == []
