"""udetask: task-space tracking control of uncertain robot manipulators under input
saturation and output constraints, on Pinocchio.

The closed loop reads robot -> controller and plant -> integrator -> results::

    from udetask import simulate
    result = simulate("configs/twolink.yaml")
    print(result.metrics().rms_error)
"""

import os as _os

# numba caches compiled kernels next to the sources; where the package folder is read-only
# (a system install), use the user cache instead of recompiling in every process
if "NUMBA_CACHE_DIR" not in _os.environ and not _os.access(_os.path.dirname(__file__),
                                                            _os.W_OK):
    _os.environ["NUMBA_CACHE_DIR"] = _os.path.join(
        _os.environ.get("XDG_CACHE_HOME", _os.path.expanduser("~/.cache")), "udetask", "numba")

from udetask.api import prepare, simulate
from udetask.config import Config, load_config
from udetask.errors import ConfigError, UdetaskError
from udetask.results import RunMetrics, SimResult, load_run
from udetask.robot import Robot, TaskTerms
from udetask.sim import Simulation, SimulationSettings
from udetask.spec import RunSpec, resolve

__all__ = [
    "Config",
    "ConfigError",
    "Robot",
    "RunMetrics",
    "RunSpec",
    "SimResult",
    "Simulation",
    "SimulationSettings",
    "TaskTerms",
    "UdetaskError",
    "load_config",
    "load_run",
    "prepare",
    "resolve",
    "simulate",
]
__version__ = "0.1.0"
