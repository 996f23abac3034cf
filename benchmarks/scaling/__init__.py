"""Scaling study: how model build, per-step centralized MPC time, LMI design time and memory grow with M.

For each size M (default 5 ... 1000 areas; 4 M states), each topology of
:func:`pnsmpc.network.synthetic.synthetic_network` (``ring_chords`` and ``grid``) and each
*case*, one **child process** (:mod:`benchmarks.scaling.child`, address space capped)
builds what the case measures on the ``Dss`` model (whose A has the tie-line sparsity;
``--schemes D`` adds the dense-A ``D`` model) and reports its figures and its own peak
resident set size, so memory is per case.

Cases (``--cases``, :mod:`benchmarks.scaling.cases`):

* ``model:dss``: write the network file, read and validate it, continuous model, ``Dss``;
* ``condensed:<plugin>[+<plugin>...]``: :class:`pnsmpc.control.centralized.CentralizedMpc`
  drives the closed loop (MPCzero, N = 15, exact plant applied by sparse exponentials);
  then the loop's (x, load) are given, in order, to a bare ``casadi.conic`` of each listed
  plugin on the same condensed QP (a QP solved at every step, warm-started;
  :mod:`benchmarks.solvers`);
* ``sparse:schur[+<plugin>...]``: :class:`pnsmpc.control.sparse.SparseMpc` (the Schur
  dual active-set method, a full QP at every step) drives the loop; each listed plugin
  replays it bare on the same sparse QP;
* ``lmi:block``: :func:`lmi.design_terminal` with ``structure="block"``.

Time-boxing: a child is killed after ``--budget`` seconds; a closed loop stops after
``LOOP_BUDGET`` s and a bare plugin after ``BARE_BUDGET`` s of solves (fewer steps
recorded). A killed or failed case is skipped for the larger sizes of the same
topology/scheme instead of hanging. The study is :mod:`benchmarks.scaling.study`; tables
and plots :mod:`benchmarks.scaling.report`; the command line
``python -m benchmarks.scaling`` :mod:`benchmarks.scaling.cli`.
"""

from benchmarks.measure import peak_rss_mb as _peak_rss_mb  # noqa: F401 (benchmarks.model)
from benchmarks.scaling.report import markdown_scaling, plot_scaling, progress_line
from benchmarks.scaling.study import (
                                       BARE_BUDGET,
                                       CASE_KINDS,
                                       CHILD_MEMORY_BYTES,
                                       DEFAULT_BUDGET,
                                       DEFAULT_CASES,
                                       DEFAULT_SIZES,
                                       DEFAULT_TOPOLOGIES,
                                       LOOP_BUDGET,
                                       SCALING_TSIM,
                                       best_at,
                                       case_failed,
                                       case_metric,
                                       check_settings,
                                       fit_exponent,
                                       run_scaling,
)

__all__ = ["BARE_BUDGET", "CASE_KINDS", "CHILD_MEMORY_BYTES", "DEFAULT_BUDGET", "DEFAULT_CASES", "DEFAULT_SIZES",
           "DEFAULT_TOPOLOGIES", "LOOP_BUDGET", "SCALING_TSIM", "best_at", "case_failed", "case_metric",
           "check_settings", "fit_exponent", "markdown_scaling", "plot_scaling", "progress_line", "run_scaling"]
