"""The true robot, which differs from the controller's nominal model.

Eq. (1): (M0 + ΔM0) q̈ + (C0 + ΔC0) q̇ + (G0 + ΔG0) = U(τ) + τ_d.  A plant owns the saturation
limits U_m of eq. (2) and the external disturbance τ_d(t) (per joint, expressions of t).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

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

    def rate(self, command: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """τ̇_a for the saturated command U(τ) and the actuators' torque τ_a."""
        r = (command - torque) / self.time_constant
        return r if self.rate_limit is None else np.clip(r, -self.rate_limit, self.rate_limit)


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

    def actuator_state(self, tau0: np.ndarray) -> np.ndarray:
        """The plant's own state at t = 0: τ_a(0) = U(τ(0)) with actuators, else empty."""
        if self.actuator is None:
            return np.zeros(0)
        return np.minimum(np.maximum(tau0, -self.torque_limit), self.torque_limit)

    def respond_with(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray,
                     torque: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q̈, the torque acting on the joints, τ̇_a): :meth:`respond` when there are no
        actuator dynamics (``torque`` empty), else the arm driven by the actuators' torque
        ``torque`` = τ_a, which follows U(τ) (:class:`Actuator`)."""
        if self.actuator is None:
            a, applied = self.respond(terms, tau, tau_d)
            return a, applied, torque
        command = np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)
        a, applied = self.respond(terms, torque, tau_d)
        return a, applied, self.actuator.rate(command, torque)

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
