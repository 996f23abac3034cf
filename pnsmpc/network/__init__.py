"""Network descriptions: areas, tie-lines, load steps, events (:mod:`~pnsmpc.network.network`,
:mod:`~pnsmpc.network.events`), the state layout of an area (:mod:`~pnsmpc.network.layout`), the
coupling graph (:mod:`~pnsmpc.network.graph`), the TOML network files (:mod:`~pnsmpc.network.netfile`),
the built-in scenarios (:mod:`~pnsmpc.network.scenarios`), seeded synthetic networks
(:mod:`~pnsmpc.network.synthetic`) and the simulated plant's imperfections
(:mod:`~pnsmpc.network.plant_options`)."""
