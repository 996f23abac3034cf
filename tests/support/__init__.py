"""Test support: independent reference formulations of P^N used to cross-check the controllers.

:mod:`tests.support.opti_reference` (plain ``casadi.Opti``) and :mod:`tests.support.cvxpy_reference`
(cvxpy + Clarabel, parameterized) are written from the problem statement, independently of
:mod:`pnsmpc.mpc.condensed`. The benchmarks (``benchmarks/``) time the controllers against them.
:mod:`tests.support.networks` builds the stressed variants of the scenarios both use.
"""
