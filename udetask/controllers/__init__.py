"""Controllers: the paper's UDE controller and its two baselines, as plugins."""

from udetask.controllers.adaptive_nn import AdaptiveNNController, AdaptiveNNParams
from udetask.controllers.base import (
    Controller,
    ControllerParams,
    ControlOutput,
    ControlSetup,
    PostureTask,
    available_controllers,
    get_controller,
    register,
)
from udetask.controllers.idcsmc import IDCSMCController, IDCSMCParams
from udetask.controllers.ude import UDEController, UDEParams
from udetask.kernels import saturate

__all__ = [
    "AdaptiveNNController",
    "AdaptiveNNParams",
    "ControlOutput",
    "ControlSetup",
    "Controller",
    "ControllerParams",
    "IDCSMCController",
    "IDCSMCParams",
    "PostureTask",
    "UDEController",
    "UDEParams",
    "available_controllers",
    "get_controller",
    "register",
    "saturate",
]
