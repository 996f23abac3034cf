"""Models: one area's dynamics (:mod:`~pnsmpc.model.area`), the network's continuous model
(:mod:`~pnsmpc.model.continuous`), the per-area blocks (:mod:`~pnsmpc.model.partitioned`), the
exact discretizations D/Dss (:mod:`~pnsmpc.model.discretize`), the sampled plant
(:mod:`~pnsmpc.model.plant`) and the plant with imperfections the models leave out
(:mod:`~pnsmpc.model.nonideal`)."""
