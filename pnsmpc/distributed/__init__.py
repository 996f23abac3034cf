"""Decentralized and distributed controllers: one local MPC per area that sees its own state,
load and tie-line flow and what its neighbours send it through the neighbour-only
:mod:`~pnsmpc.distributed.mailbox`. Schemes: :mod:`~pnsmpc.distributed.decentralized` (no
communication), :mod:`~pnsmpc.distributed.jacobi` (non-cooperative),
:mod:`~pnsmpc.distributed.admm` (cooperative consensus ADMM on P^N) and
:mod:`~pnsmpc.distributed.pnp_dempc` (plug-and-play tube MPC); built by
:func:`pnsmpc.make_controller`."""
