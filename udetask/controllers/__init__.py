"""Controllers: the paper's UDE controller and its two baselines, as plugins.

One file per controller; :mod:`.base` is the contract, :mod:`.registry` finds one by name.
The built-in laws themselves are the compiled engine's (``src/engine/controllers``, the NSDF of
the output constraints in ``nsdf.hpp``): each class here declares its parameters, state and
signals and hands the engine its constants (:class:`~udetask.controllers.base.CompiledController`).
"""

from udetask.controllers.adaptive_nn import AdaptiveNNController, AdaptiveNNParams
from udetask.controllers.base import (
    BarrierBroken,
    Block,
    CompiledController,
    Controller,
    ControllerParams,
    ControlOutput,
    ControlSetup,
    Gain,
    Layout,
    PostureTask,
)
from udetask.controllers.idcsmc import IDCSMCController, IDCSMCParams
from udetask.controllers.registry import (
    available_controllers,
    broken_plugins,
    get_controller,
    register,
)
from udetask.controllers.ude import UDEController, UDEParams

__all__ = [
    "AdaptiveNNController",
    "AdaptiveNNParams",
    "BarrierBroken",
    "Block",
    "CompiledController",
    "ControlOutput",
    "ControlSetup",
    "Controller",
    "ControllerParams",
    "Gain",
    "IDCSMCController",
    "IDCSMCParams",
    "Layout",
    "PostureTask",
    "UDEController",
    "UDEParams",
    "available_controllers",
    "broken_plugins",
    "get_controller",
    "register",
]
