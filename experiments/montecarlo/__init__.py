"""Monte Carlo robustness studies on Dask: random loads, plant mismatch, measurement noise.

``python -m experiments.montecarlo --runs R --scenario 1 2 3 --controller centralized ...
--mismatch F --seed K --out DIR`` runs every controller on the same random draws (paired)
and summarizes eta and Phi per scenario and controller. Modules by concern:

- :mod:`experiments.montecarlo.draws`: the draws of run r of scenario s, from
  ``SeedSequence([K, s, r])`` only (load steps, plant parameters, noise);
- :mod:`experiments.montecarlo.task`: one run, every controller, one row each (the Dask task);
- :mod:`experiments.montecarlo.store`: ``study.json`` and the streamed ``runs.csv``, resume;
- :mod:`experiments.montecarlo.execution`: serial, embedded ``LocalCluster`` or an existing
  Dask cluster; chunks, ``as_completed`` streaming, retries, progress bar;
- :mod:`experiments.montecarlo.summary`, :mod:`experiments.montecarlo.plots`,
  :mod:`experiments.montecarlo.replay`: statistics, plots, worst runs and their replay;
- :mod:`experiments.montecarlo.cli`: the command line;
- :mod:`benchmarks.montecarlo`: throughput and overhead measurements.

This ``__init__`` imports nothing, so that ``python -m experiments.montecarlo`` can make
BLAS single-threaded before numpy is loaded (see :mod:`experiments.montecarlo.__main__`).
"""
