"""Controllers: the paper's UDE controller and its two baselines, as plugins."""

from udetask.controllers.base import (
    ControlOutput,
    Controller,
    ControllerParams,
    ControlSetup,
    PostureTask,
    available_controllers,
    get_controller,
    register,
    saturate,
)
from udetask.controllers.adaptive_nn import AdaptiveNNController, AdaptiveNNParams
from udetask.controllers.idcsmc import IDCSMCController, IDCSMCParams
from udetask.controllers.ude import UDEController, UDEParams

__all__ = [
    "AdaptiveNNController",
    "AdaptiveNNParams",
    "IDCSMCController",
    "IDCSMCParams",
    "ControlOutput",
    "ControlSetup",
    "Controller",
    "ControllerParams",
    "PostureTask",
    "UDEController",
    "UDEParams",
    "available_controllers",
    "get_controller",
    "register",
    "saturate",
]
