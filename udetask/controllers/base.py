"""What every controller gives the simulation, and the registry that finds one by name.

A controller is a plugin: a :class:`Controller` subclass with a pydantic ``Params`` model (its
defaults are the paper's Table II), registered under a name.  Third-party packages add one
through the ``udetask.controllers`` entry-point group::

    [project.entry-points."udetask.controllers"]
    my_ctrl = "my_package.module:MyController"
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from typing import Any, ClassVar, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict

from udetask.config import as_vector
from udetask.errors import ConfigError, ControllerError
from udetask.references import ReferenceSample
from udetask.robot import TaskTerms

#: a gain given as one number for every task axis or as one number per axis
Gain = float | list[float]


class ControllerParams(BaseModel):
    """Base of every controller's parameters: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


@dataclass(frozen=True)
class ControlSetup:
    """What a controller knows of the loop besides its parameters."""

    n_joints: int
    n_task: int
    torque_limit: np.ndarray          # U_m of eq. (2), (n,)
    posture: PostureTask | None = None


@dataclass(frozen=True)
class PostureTask:
    """Null-space posture torque τ0 = -K_p (q - q_ref) - K_d q̇, applied through Nᵀ."""

    stiffness: float
    damping: float
    reference: np.ndarray  # (n,) joint angles
    angles: Any            # callable q -> joint angles (n,)

    def torque(self, terms: TaskTerms) -> np.ndarray:
        """τ0 at the state of ``terms``."""
        return -self.stiffness * (self.angles(terms.q) - self.reference) - self.damping * terms.v


class BarrierBroken(Exception):
    """Raised by a controller whose law is undefined at the current state (a barrier crossed).

    The simulation stops with status ``constraint_violated`` and this reason.
    """


class ControlOutput(NamedTuple):
    """A controller's answer for one state: commanded torque and internal-state derivative.

    ``signals`` holds named internal quantities worth logging; it is filled only when asked for.
    """

    torque: np.ndarray
    state_derivative: np.ndarray
    signals: dict[str, np.ndarray] | None = None


def per_axis(value: float | Sequence[float], m: int, field: str) -> np.ndarray:
    """A gain given as one number for every axis, or as one number per axis."""
    try:
        return as_vector(value, m, field, "one per task axis")
    except ConfigError as exc:
        raise ControllerError(exc.field, str(exc).split(": ", 1)[-1]) from None


class Controller(ABC):
    """A task-space tracking controller with an internal state z.

    The simulation integrates z together with the arm's (q, q̇): at every RK4 stage it calls
    :meth:`compute` and applies the saturated torque U(τ) to the plant.
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type[ControllerParams]] = ControllerParams
    #: True when the control law is undefined outside the constraint box (a barrier or NSDF):
    #: the run must stop at a violation whatever ``simulation.on_violation`` says.
    needs_feasible_output: ClassVar[bool] = False

    def __init__(self, setup: ControlSetup, params: ControllerParams | None = None) -> None:
        self.setup = setup
        self.params = params if params is not None else self.Params()
        self.m = setup.n_task
        self.n = setup.n_joints

    @abstractmethod
    def state_size(self) -> int:
        """Length of the internal state z."""

    @abstractmethod
    def initial_state(self, terms: TaskTerms, ref: ReferenceSample) -> np.ndarray:
        """z(0), given the terms and the reference at t = 0."""

    @abstractmethod
    def compute(self, t: float, terms: TaskTerms, ref: ReferenceSample, state: np.ndarray,
                want_signals: bool = False) -> ControlOutput:
        """Commanded torque τ and ż at time t."""

    def signal_names(self) -> dict[str, int]:
        """Names and widths of the signals :meth:`compute` logs."""
        return {}

    def positive_gains(self, *names: str) -> tuple[np.ndarray, ...]:
        """The parameters ``names`` as per-axis arrays (length m), each checked positive."""
        out = []
        for name in names:
            arr = per_axis(getattr(self.params, name), self.m, f"controller.{name}")
            if np.any(arr <= 0):
                raise ControllerError(f"controller.{name}", "must be positive")
            out.append(arr)
        return tuple(out)

    def posture_torque(self, terms: TaskTerms) -> np.ndarray | None:
        """The null-space posture τ0, for arms with more joints than task axes."""
        if self.setup.posture is None or self.n == self.m:
            return None
        return self.setup.posture.torque(terms)

    def posture_for_kernel(self, terms: TaskTerms) -> np.ndarray:
        """τ0 for a compiled kernel: an empty array stands for "no posture term"."""
        posture = self.posture_torque(terms)
        return _NO_POSTURE if posture is None else posture


_NO_POSTURE = np.zeros(0)


_REGISTRY: dict[str, type[Controller]] = {}


def register(cls: type[Controller]) -> type[Controller]:
    """Class decorator: make ``cls`` available under ``cls.name``."""
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a non-empty `name`")
    _REGISTRY[cls.name] = cls
    return cls


def _load_entry_points() -> None:
    for ep in metadata.entry_points(group="udetask.controllers"):
        if ep.name in _REGISTRY:
            continue
        try:
            cls = ep.load()
        except Exception as exc:  # a broken third-party plugin must not break the others
            raise ControllerError("controller.name", f"plugin {ep.name!r} ({ep.value}) failed "
                                  f"to load: {exc}") from None
        _REGISTRY.setdefault(ep.name, cls)


def available_controllers() -> list[str]:
    """Names of every registered controller, built-in and from entry points."""
    _load_entry_points()
    return sorted(_REGISTRY)


def get_controller(name: str) -> type[Controller]:
    """The controller class registered as ``name``."""
    if name not in _REGISTRY:
        _load_entry_points()
    try:
        return _REGISTRY[name]
    except KeyError:
        import difflib

        names = available_controllers()
        close = difflib.get_close_matches(name, names, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ControllerError("controller.name", f"unknown controller {name!r}; {hint}"
                              f"available: {', '.join(names)}") from None
