"""MPC problems: P^N (:mod:`~pnsmpc.mpc.problem`), its condensed QP
(:mod:`~pnsmpc.mpc.condensed`), its verified solve with the exact ellipsoid-terminal SOCP
(:mod:`~pnsmpc.mpc.socp`), the terminal ingredients (:mod:`~pnsmpc.mpc.terminal`, and area by
area :mod:`~pnsmpc.mpc.distributed_terminal`) and tube tightening / robust invariant sets
(:mod:`~pnsmpc.mpc.invariant`)."""
