"""Controllers: the paper's UDE controller and its two baselines, as plugins.

One file per controller; :mod:`.base` is the contract, :mod:`.registry` finds one by name,
:mod:`.nsdf` is the output-constraint function the UDE controller uses.
"""

from udetask.controllers.adaptive_nn import AdaptiveNNController, AdaptiveNNParams
from udetask.controllers.base import (
    BarrierBroken,
    Block,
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
