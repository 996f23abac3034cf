"""Controllers of the whole network: the protocol every controller implements
(:mod:`~pnsmpc.control.protocol`), the centralized MPC (:mod:`~pnsmpc.control.centralized`),
the sparse formulation for large networks (:mod:`~pnsmpc.control.sparse`, on
:mod:`~pnsmpc.qp.sparse_box`) and the refusals before work (:mod:`~pnsmpc.control.preflight`).
:func:`pnsmpc.make_controller` (:mod:`pnsmpc.factory`) builds every kind."""
