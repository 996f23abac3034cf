"""Controllers: the protocol every controller implements (:mod:`~pnsmpc.control.protocol`), the
one factory from a network to a controller (:mod:`~pnsmpc.control.factory`), the centralized MPC
(:mod:`~pnsmpc.control.centralized`), the sparse formulation for large networks
(:mod:`~pnsmpc.control.sparse`, :mod:`~pnsmpc.qp.sparse_box`) and reference formulations
(:mod:`~pnsmpc.control.opti_reference`, :mod:`~pnsmpc.control.cvxpy_reference`)."""
