"""pnsmpc: power network systems and model predictive control on CasADi."""

from pnsmpc.errors import NetworkError, NetworkFileError, PnsmpcError, ResultFileError

__all__ = ["NetworkError", "NetworkFileError", "PnsmpcError", "ResultFileError"]
__version__ = "0.1.0"
