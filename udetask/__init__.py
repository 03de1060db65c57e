"""udetask: task-space tracking control of uncertain robot manipulators under input
saturation and output constraints, on Pinocchio.

The closed loop reads robot -> controller and plant -> integrator -> results::

    from udetask import simulate
    result = simulate("configs/twolink.yaml")
    print(result.metrics().rms_error)

The names below are imported on first use, so ``import udetask`` (and the command line's
``--help``) stays fast and a Ctrl-C during start-up stays a clean exit.
"""

from udetask.version import __version__  # noqa: F401  (the one definition)

_PUBLIC = {
    "Config": "udetask.config", "load_config": "udetask.loading",
    "ConfigError": "udetask.errors", "UdetaskError": "udetask.errors",
    "Robot": "udetask.robot", "TaskTerms": "udetask.robot",
    "RunMetrics": "udetask.results", "SimResult": "udetask.results",
    "load_run": "udetask.results",
    "Simulation": "udetask.sim", "SimulationSettings": "udetask.settings",
    "RunSpec": "udetask.spec", "resolve": "udetask.spec", "resolve_many": "udetask.spec",
    "prepare": "udetask.api", "simulate": "udetask.api",
}
#: public modules, imported on first use too (``udetask.controller``: a law in your own loop)
_SUBMODULES = ("controller",)
__all__ = sorted([*_PUBLIC, *_SUBMODULES])


def __getattr__(name: str):
    if name in _SUBMODULES:
        import importlib

        return importlib.import_module(f"udetask.{name}")
    if name in _PUBLIC:
        import importlib

        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'udetask' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_PUBLIC, *_SUBMODULES})
