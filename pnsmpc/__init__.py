"""pnsmpc: power network systems and model predictive control on CasADi.

Sub-packages by concept: :mod:`pnsmpc.network` (areas, ties, load steps, events, network
files, scenarios, synthetic networks, the plant's imperfections), :mod:`pnsmpc.model` (area
physics, continuous model, D/Dss, plants), :mod:`pnsmpc.qp` (QP machinery), :mod:`pnsmpc.mpc`
(the MPC problem, condensing, terminal ingredients), :mod:`pnsmpc.control` (the controller
protocol, the centralized condensed and sparse MPC, the AGC baseline, the refusals before
work), :mod:`pnsmpc.distributed` (local controllers), :mod:`pnsmpc.sim` (closed loop, step
checks, metrics, results) and :mod:`pnsmpc.io` (atomic writes). :func:`make_controller`
(:mod:`pnsmpc.factory`) builds every controller.

The usual path from a network file to a result is three lines::

    net = pnsmpc.read_network("my_grid.toml")
    result = pnsmpc.simulate_closed_loop(net, pnsmpc.make_controller(net, "D", "diag"))
"""

from pnsmpc.control.protocol import Controller, ControllerSpec, ControlStep
from pnsmpc.errors import (
    ControllerConfigError,
    DesignError,
    ModelError,
    NetworkError,
    NetworkFileError,
    OutputWriteError,
    PlantError,
    PnsmpcError,
    ResultFileError,
)
from pnsmpc.factory import make_controller
from pnsmpc.model.continuous import ContinuousModel, continuous_model
from pnsmpc.model.discretize import DiscreteModel, discretize, discretize_by_integration
from pnsmpc.network.netfile import read_network, write_network
from pnsmpc.network.network import Area, LoadStep, MpcSettings, Network, TieLine
from pnsmpc.network.scenarios import SCENARIO_NAMES, load_scenario
from pnsmpc.sim.closed_loop import simulate_closed_loop
from pnsmpc.sim.metrics import eta_index, phi_index
from pnsmpc.sim.results import SimulationResult, load_mat, save_mat

__all__ = [
    "Area", "ContinuousModel", "ControlStep", "Controller", "ControllerConfigError", "ControllerSpec", "DesignError",
    "DiscreteModel", "LoadStep", "ModelError", "MpcSettings", "Network", "NetworkError", "NetworkFileError",
    "OutputWriteError", "PlantError", "PnsmpcError", "ResultFileError", "SCENARIO_NAMES", "SimulationResult",
    "TieLine", "continuous_model", "discretize", "discretize_by_integration", "eta_index", "load_mat",
    "load_scenario", "make_controller", "phi_index", "read_network", "save_mat", "simulate_closed_loop",
    "write_network",
]
__version__ = "0.1.0"
