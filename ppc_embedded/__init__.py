"""ppc-embedded: distributed prescribed-performance control for vehicle platoons.

The core (this package's ``law``, ``controller`` and ``config`` modules) needs only the standard
library and PyYAML; the simulator (``ppc_embedded.sim``) needs numpy; bus adapters live in
``bridges``.
"""

from ppc_embedded.config import ConfigError, Guards, PlatoonConfig, load_config, parse_config
from ppc_embedded.controller import Funnel, Status, VehicleController, VelocityFunnel

__all__ = [
    "ConfigError",
    "Funnel",
    "Guards",
    "PlatoonConfig",
    "Status",
    "VehicleController",
    "VelocityFunnel",
    "load_config",
    "parse_config",
]
__version__ = "0.2.0"
