"""Benchmark harness: speed figures side by side, and the scaling study, in one run.

::

    python -m benchmarks [--quick] [--out DIR] [--sizes 5 10 20 50 100 ...]
                         [--topologies ring_chords grid] [--cases ...] [--budget S]
                         [--scenarios 1 2 3] [--no-sweep] [--no-scaling] [--docs [DIR]]

Writes into ``--out`` (default ``results/bench``): ``bench.json`` (everything, with the
machine description), ``bench.md`` (the Markdown tables printed on the terminal),
``mpc_times.png`` (per-step times of the controllers per scenario/variant) and
``scaling.png`` (log-log with fitted growth exponents). ``--docs`` also writes the tables and
figures as the documentation's generated page (``docs/performance/harness.md`` with
``mpc_times.png``, ``scaling.png`` and ``bench.json``, :func:`benchmarks.report.write_docs`),
stamped with the command, the commit, the date and the machine. How to run the benchmarks and
where their results go: ``benchmarks/README.md``.

Sections and the module of each concern:

1. **MPC per step** (:mod:`benchmarks.mpc`): for each scenario x discretization
   (D, Dss) x terminal (zero, full, diag), one closed loop (exact D plant, the scenario's
   load profile) driven by :class:`~pnsmpc.control.centralized.CentralizedMpc`; the same
   ``(x, load)`` goes at every step to cvxpy + Clarabel (parameterized, built once) and to
   CasADi ``Opti`` + qpOASES (``to_function``): median/p95/max and the ratios, same loop.
2. **LMI design** (:mod:`benchmarks.lmi_design`) per scenario x discretization x
   structure: compile and solve time separately (the sweep's design,
   :func:`pnsmpc.mpc.terminal.terminal_design`).
3. **Sweep** (:mod:`benchmarks.sweep`): ``python -m experiments.sweep --no-plots
   --quiet`` in a subprocess: wall time and peak resident set size.
4. **Scaling** (:mod:`benchmarks.scaling`) on synthetic networks.

Also here: :mod:`benchmarks.solvers` (which QP plugin on active-set changes),
:mod:`benchmarks.machine` (the machine description), :mod:`benchmarks.measure`
(step statistics and peak RSS, used by every benchmark), :mod:`benchmarks.targets`
and :mod:`benchmarks.report` (tables and plots), :mod:`benchmarks.run` (the
whole run) and :mod:`benchmarks.cli`.

``--quick`` (used by the tests): scenario 1 with D only, 25 steps, MPCzero and MPCdiag,
one LMI design, no sweep, scaling for M = 3, 6 with four cases. Timings are measured,
never asserted.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
"""The repository's root (benchmarks run their children from there)."""
