"""Quadratic programs, not MPC-specific: the parametric QP (:mod:`~pnsmpc.qp.parametric`),
its verified solution (:mod:`~pnsmpc.qp.solution`) and solver (:mod:`~pnsmpc.qp.verified`:
cached active-set laws :mod:`~pnsmpc.qp.active_set`, then DAQP :mod:`~pnsmpc.qp.backend`,
polishing and KKT verification), the exact-penalty soft QP (:mod:`~pnsmpc.qp.soft`: DAQP's
soft rows :mod:`~pnsmpc.qp.soft_daqp`, verified, or Clarabel on its sparse form), the sparse
box-constrained QP on one KKT factorization (:mod:`~pnsmpc.qp.sparse_box`) and Clarabel as
pnsmpc calls it (:mod:`~pnsmpc.qp.clarabel_solver`). Nothing here imports the MPC or control
layers."""
