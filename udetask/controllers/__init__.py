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
from udetask.controllers.ude import UDEController, UDEParams

__all__ = [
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
