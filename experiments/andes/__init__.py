"""ANDES, the open power-system dynamics simulator, behind the benchmark's controllers.

ANDES (GPL-3.0) is the optional extra ``pnsmpc[andes]``. Modules by concept:

- :mod:`experiments.andes.case`: loading a case quietly, the devices supported, timed events;
- :mod:`experiments.andes.synchronizing`: Kron reduction and synchronizing coefficients;
- :mod:`experiments.andes.governor`: governor-turbine responses and the fitted benchmark cascade;
- :mod:`experiments.andes.reduce`: :func:`~experiments.andes.reduce.reduce_case`, a case as a
  benchmark :class:`~pnsmpc.Network` with its ANDES membership (:class:`~experiments.andes.reduce.Reduction`);
- :mod:`experiments.andes.plant`: :class:`~experiments.andes.plant.AndesPlant`, ANDES's
  time-domain simulation as a :class:`pnsmpc.model.plant.Plant`;
- :mod:`experiments.andes.fidelity`: the reduced model against ANDES after a load step;
- :mod:`experiments.andes.cli`: ``python -m experiments.andes reduce | fidelity | speed``.

Measured figures (fidelity of the bundled cases, speed) are in ``experiments/andes/README.md``.
This ``__init__`` imports nothing, so that the command line can say how to install ANDES
when it is missing.
"""
