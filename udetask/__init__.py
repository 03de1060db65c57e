"""udetask: task-space tracking control of uncertain robot manipulators under input
saturation and output constraints, on Pinocchio.

The closed loop reads robot -> controller -> integrator::

    from udetask import load_config, build_scenario
    result = build_scenario(load_config("configs/twolink.yaml")).run()
    print(result.metrics()["rms_error"])
"""

import os as _os

# numba caches compiled kernels next to the sources; where the package folder is read-only
# (a system install), use the user cache instead of recompiling in every process
if "NUMBA_CACHE_DIR" not in _os.environ and not _os.access(_os.path.dirname(__file__),
                                                            _os.W_OK):
    _os.environ["NUMBA_CACHE_DIR"] = _os.path.join(
        _os.environ.get("XDG_CACHE_HOME", _os.path.expanduser("~/.cache")), "udetask", "numba")

from udetask.config import Config, load_config
from udetask.errors import ConfigError, UdetaskError
from udetask.results import SimResult
from udetask.robot import Robot, TaskTerms
from udetask.scenario import Scenario, build_scenario
from udetask.sim import Simulation, SimulationOptions

__all__ = [
    "Config",
    "ConfigError",
    "Robot",
    "Scenario",
    "SimResult",
    "Simulation",
    "SimulationOptions",
    "TaskTerms",
    "UdetaskError",
    "build_scenario",
    "load_config",
]
__version__ = "0.1.0"
