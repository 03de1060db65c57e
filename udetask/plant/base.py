"""The true robot, which differs from the controller's nominal model.

Eq. (1): (M0 + ΔM0) q̈ + (C0 + ΔC0) q̇ + (G0 + ΔG0) = U(τ) + τ_d.  A plant owns the saturation
limits U_m of eq. (2) and the external disturbance τ_d(t) (per joint, expressions of t).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from udetask.engine import core, typed
from udetask.errors import ConfigError
from udetask.references import TimeFunctions
from udetask.robot.task_space import TaskTerms
from udetask.vectors import as_vector


@dataclass(frozen=True)
class Friction:
    """Joint friction of the true arm, per joint i:

        τ_f,i = b_i q̇_i + f_c,i tanh(q̇_i / v_s,i),

    viscous ``b``, Coulomb ``f_c`` and the smoothing ``smoothing`` = v_s (rad/s, so the plant
    stays smooth for RK4) per joint; ``smoothing`` may be given as one number for every joint.
    The controller does not know the friction: it is part of the lumped uncertainty."""

    viscous: np.ndarray
    coulomb: np.ndarray
    smoothing: float | np.ndarray = 0.01

    def __post_init__(self) -> None:
        v_s = as_vector(self.smoothing, np.asarray(self.viscous).size,
                        "plant.friction.smoothing", "v_s in rad/s, one per joint")
        if not np.all(v_s > 0):
            raise ConfigError("plant.friction.smoothing", "must be positive (rad/s)")
        object.__setattr__(self, "smoothing", v_s)

    def torque(self, v: np.ndarray) -> np.ndarray:
        """τ_f at the joint velocities ``v``."""
        return self.viscous * v + self.coulomb * np.tanh(v / self.smoothing)


@dataclass(frozen=True)
class Actuator:
    """First-order actuators with an optional torque-rate limit: the torque on the joints,
    τ_a, follows the saturated command with time constant ``time_constant`` T_a,

        τ̇_a = clip((U(τ) - τ_a) / T_a, -R, R),      τ_a(0) = U(τ(0)),

    with R = ``rate_limit`` (N m/s per joint; none when None).  The controller does not know
    it: the lag is part of the lumped uncertainty."""

    time_constant: float
    rate_limit: np.ndarray | None = None


class Plant(ABC):
    """Forward dynamics of the true arm, whose actuators saturate at ``torque_limit``; an
    optional :class:`Friction` opposes the motion."""

    def __init__(self, torque_limit: np.ndarray, disturbance: TimeFunctions | None = None,
                 friction: Friction | None = None) -> None:
        self.torque_limit = np.asarray(torque_limit, float)
        self.disturbance = disturbance
        self.friction = friction
        #: the actuators' dynamics (set by the spec; None: the torque acts at once)
        self.actuator: Actuator | None = None

    def external(self, v: np.ndarray, tau_d: np.ndarray) -> np.ndarray:
        """τ_d - τ_f(q̇): what acts on the joints besides the applied torque."""
        return tau_d if self.friction is None else tau_d - self.friction.torque(v)

    def disturbance_table(self, times: np.ndarray) -> np.ndarray:
        """τ_d at ``times``, shape (len(times), n) (zeros without a disturbance)."""
        if self.disturbance is None:
            return np.zeros((np.asarray(times).size, self.torque_limit.size))
        return np.ascontiguousarray(self.disturbance.evaluate(times)[:, 0, :])

    @abstractmethod
    def respond(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, U(τ)) for the state of ``terms``: eq. (1) with the commanded torque ``tau``
        saturated by eq. (2) and the external disturbance ``tau_d`` added."""


def plant_params(plant: Plant, n: int, kind: str | None, with_actuator: bool = True
                 ) -> tuple[Any, Any]:
    """The engine's ``PlantParams`` of ``plant`` and the true model it integrates (a
    ``pinocchio.Model`` or None): ``kind`` is the compiled plant ("scaled", "inertial",
    "mujoco") or None for a Python plant; friction and (``with_actuator``) the actuators
    included."""
    fields: dict[str, Any] = {"torque_limit": np.asarray(plant.torque_limit, float).ravel()}
    model = None
    PlantKind = core().PlantKind
    if kind is None:
        fields["kind"] = PlantKind.PYTHON
    elif kind == "inertial":
        fields["kind"] = PlantKind.INERTIAL
        model = plant.model  # type: ignore[attr-defined]
    elif kind == "mujoco":
        fields.update(kind=PlantKind.MUJOCO, **plant.compiled_parameters())  # type: ignore
    else:
        fields.update(kind=PlantKind.SCALED, **plant.compiled_parameters())  # type: ignore
    if plant.friction is not None:
        f = plant.friction
        fields.update(friction=True, viscous=np.asarray(f.viscous, float).ravel(),
                      coulomb=np.asarray(f.coulomb, float).ravel(),
                      smoothing=np.broadcast_to(np.asarray(f.smoothing, float), (n,)).copy())
    if with_actuator and plant.actuator is not None:
        fields.update(actuator=True, time_constant=float(plant.actuator.time_constant))
        if plant.actuator.rate_limit is not None:
            fields.update(rate_limited=True, rate_limit=np.broadcast_to(
                np.asarray(plant.actuator.rate_limit, float), (n,)).copy())
    return typed("PlantParams", **fields), model


class CompiledPlant(Plant):
    """A built-in plant: the engine integrates it (src/engine/plants.hpp), and :meth:`respond`
    asks the engine too, so a Python subclass's ``super().respond(...)`` gets the compiled
    plant's answer (friction included, actuators not: they act on the torque given)."""

    #: the engine's plant ("scaled", "inertial", "mujoco")
    compiled_plant: ClassVar[str] = ""

    def respond(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, U(τ)) of eq. (1) with τ saturated by eq. (2), τ_d and friction added."""
        plant = self.__dict__.get("_engine_plant")
        if plant is None:
            n = self.torque_limit.size
            params, model = plant_params(self, n, self.compiled_plant, with_actuator=False)
            plant = core().Plant(params, n, model, self.engine_owner())
            self.__dict__["_engine_plant"] = plant
        a, applied, _ = plant.respond_with(terms, np.asarray(tau, float),
                                           np.asarray(tau_d, float), np.zeros(0))
        return a, applied

    def engine_owner(self) -> Any:
        """What the engine must keep alive while it uses this plant's constants (None: they
        are copied)."""
        return None

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "_engine_plant"}
