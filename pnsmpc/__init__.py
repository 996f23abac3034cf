"""pnsmpc: power network systems and model predictive control on CasADi.

Topic modules: :mod:`pnsmpc.area` and :mod:`pnsmpc.model` (physics),
:mod:`pnsmpc.network`, :mod:`pnsmpc.netfile`, :mod:`pnsmpc.scenarios` (network
descriptions), :mod:`pnsmpc.discretize` (exact D/Dss), :mod:`pnsmpc.plant` and
:mod:`pnsmpc.simulate` (closed loop), :mod:`pnsmpc.metrics` (eta, Phi),
:mod:`pnsmpc.results` (result data and ``dataSim.mat`` files).
"""

from pnsmpc.discretize import DiscreteModel, discretize, discretize_by_integration
from pnsmpc.errors import NetworkError, NetworkFileError, PnsmpcError, ResultFileError
from pnsmpc.metrics import eta_index, phi_index
from pnsmpc.model import ContinuousModel, continuous_model
from pnsmpc.netfile import read_network, write_network
from pnsmpc.network import Area, LoadStep, MpcSettings, Network, TieLine
from pnsmpc.results import SimulationResult, load_mat, save_mat
from pnsmpc.scenarios import SCENARIO_NAMES, load_scenario
from pnsmpc.simulate import simulate_closed_loop

__all__ = [
    "Area", "ContinuousModel", "DiscreteModel", "LoadStep", "MpcSettings", "Network", "NetworkError",
    "NetworkFileError", "PnsmpcError", "ResultFileError", "SCENARIO_NAMES", "SimulationResult", "TieLine",
    "continuous_model", "discretize", "discretize_by_integration", "eta_index", "load_mat", "load_scenario",
    "phi_index", "read_network", "save_mat", "simulate_closed_loop", "write_network",
]
__version__ = "0.1.0"
