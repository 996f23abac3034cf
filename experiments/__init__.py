"""experiments: the HYCON2 PNS benchmark sweep (18 experiments) and its reports.

``python -m experiments.sweep`` runs the benchmark's 18 control experiments (3
scenarios x discretizations D/Dss x MPCfull/MPCdiag/MPCzero) and prints the paper's two
tables (eta, Phi) with our values beside the paper's. Modules:

- :mod:`experiments.paper`: the paper's printed table values;
- :mod:`experiments.runner`: one experiment -> JSON-ready record + ``SimulationResult``;
- :mod:`experiments.report`: ``results.json``, ``results.csv``, ``tables.md``;
- :mod:`experiments.plots`: PNG plots per scenario and discretization;
- :mod:`experiments.sweep`: the command line.
"""
