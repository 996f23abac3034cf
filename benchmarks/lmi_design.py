"""Terminal-ingredient designs (lmi): compile and solve times.

``bench_lmi_designs(cases)`` takes the problem data itself (A, B, Q, R, theta_max, u_max
per case). ``python -m benchmarks.lmi_design`` builds the 12 benchmark designs from the
built-in scenarios and prints a table (also with the SDP forced for the full structure,
i.e. without the Riccati shortcut). :func:`design_lmi` is the harness's section 2: the
sweep's own design (:func:`pnsmpc.mpc.terminal.terminal_design`), timed.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from collections.abc import Sequence

import numpy as np

from lmi import LmiError, design_terminal
from pnsmpc.errors import PnsmpcError

__all__ = ["bench_lmi_designs", "design_lmi", "main", "scenario_cases"]


def design_lmi(net, model, structure: str) -> tuple[dict, object | None]:
    """One terminal design of the sweep (``make_controller``'s); returns (record, design or None)."""
    from pnsmpc.mpc.terminal import terminal_design

    rec = {"scenario": net.name, "discretization": model.scheme, "structure": structure,
           "via": "pnsmpc.factory.terminal_design"}
    t = time.perf_counter()
    try:
        d = terminal_design(net, model, structure)
    except (PnsmpcError, LmiError) as exc:
        rec.update(status=f"failed: {type(exc).__name__}: {exc}"[:300], wall_time=time.perf_counter() - t)
        return rec, None
    rec.update(status=str(getattr(d, "status", "")), wall_time=time.perf_counter() - t,
               compile_time=float(d.compile_time), solve_time=float(d.solve_time), level=float(d.level))
    return rec, d


def _one(A, B, Q, R, theta_max, u_max, structure, input_margin, method) -> dict:
    M = B.shape[1]
    state_bound = np.full(4 * M, np.inf)
    state_bound[::4] = theta_max
    kw = {"structure": "full"}
    if structure == "diag":
        kw = {"structure": "block", "partition": (np.full(M, 4), np.ones(M, dtype=int))}
    margin = np.zeros(M) if input_margin is None else np.asarray(input_margin, float)
    tic, cpu = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = design_terminal(A, B, Q, R, state_bound=state_bound,
                            input_bound=np.asarray(u_max, float) - margin, method=method, **kw)
    return {"wall_time": time.perf_counter() - tic, "cpu_time": time.process_time() - cpu,
            "compile_time": d.compile_time, "solve_time": d.solve_time, "status": d.status,
            "method": d.extras["method"], "solves": len(d.extras["attempts"]), "logdet": d.extras["logdet_S"],
            "lyapunov_residual": d.certificate.lyapunov_residual}


def bench_lmi_designs(cases: list[dict], method: str = "auto") -> list[dict]:
    """Run the designs and time them.

    Parameters
    ----------
    cases : list of dict
        Each with keys ``scenario``, ``disc``, ``structure`` ("full" | "diag"), ``A``,
        ``B``, ``Q``, ``R``, ``theta_max``, ``u_max`` and optionally ``input_margin``.
    method : {"auto", "sdp"}
        Passed to :func:`lmi.design_terminal`.

    Returns
    -------
    list of dict
        Per case: scenario, disc, structure, compile_time, solve_time, wall_time,
        cpu_time (process CPU seconds, all threads), status, method, solves, logdet,
        lyapunov_residual (or status "failed: ...").
    """
    rows = []
    for c in cases:
        row = {k: c[k] for k in ("scenario", "disc", "structure")}
        try:
            row.update(_one(c["A"], c["B"], c["Q"], c["R"], c["theta_max"], c["u_max"],
                            c["structure"], c.get("input_margin"), method))
        except LmiError as exc:
            row["status"] = f"failed: {type(exc).__name__}: {exc}"[:200]
        rows.append(row)
    return rows


def scenario_cases() -> list[dict]:
    """The 12 benchmark designs (3 scenarios x D/Dss x full/diag) from the built-in scenarios."""
    from pnsmpc import continuous_model, discretize, load_scenario

    out = []
    for sc in ("scenario1", "scenario2", "scenario3"):
        net = load_scenario(sc)
        cont = continuous_model(net)
        for disc in ("D", "Dss"):
            model = discretize(cont, disc, net.Ts)
            for structure in ("full", "diag"):
                out.append({"scenario": sc, "disc": disc, "structure": structure, "A": model.A, "B": model.B,
                            "Q": net.Q_matrix(), "R": net.R_matrix(), "theta_max": net.theta_max,
                            "u_max": net.u_max, "input_margin": np.abs(net.load_profile()).max(axis=0)})
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Print the 12 designs, then the full ones again with the SDP forced."""
    argparse.ArgumentParser(prog="python -m benchmarks.lmi_design", description="The 12 benchmark terminal designs, timed.").parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    cases = scenario_cases()
    rows = bench_lmi_designs(cases) + bench_lmi_designs([c for c in cases if c["structure"] == "full"], method="sdp")
    print(f"{'scenario':10s} {'disc':4s} {'struct':6s} {'method':8s} {'n':>2s} {'compile':>8s} "
          f"{'solve':>7s} {'wall':>7s} {'cpu':>7s} {'logdet':>12s} {'lyap_res':>9s} status")
    for r in rows:
        if "logdet" not in r:
            print(r["scenario"], r["disc"], r["structure"], r["status"])
            continue
        print(f"{r['scenario']:10s} {r['disc']:4s} {r['structure']:6s} {r['method']:8s} "
              f"{r['solves']:2d} {r['compile_time']:8.3f} {r['solve_time']:7.3f} "
              f"{r['wall_time']:7.3f} {r['cpu_time']:7.3f} {r['logdet']:12.6f} "
              f"{r['lyapunov_residual']:9.1e} {r['status']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
