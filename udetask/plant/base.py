"""The true robot, which differs from the controller's nominal model.

Eq. (1): (M0 + ΔM0) q̈ + (C0 + ΔC0) q̇ + (G0 + ΔG0) = U(τ) + τ_d.  A plant owns the saturation
limits U_m of eq. (2) and the external disturbance τ_d(t) (per joint, expressions of t).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from udetask.references import TimeFunctions
from udetask.robot.task_space import TaskTerms


@dataclass(frozen=True)
class Friction:
    """Joint friction of the true arm: τ_f = b q̇ + f_c tanh(q̇ / v_s), viscous ``b`` and
    Coulomb ``f_c`` per joint, smoothed over ``smoothing`` = v_s (rad/s) so the plant stays
    smooth for RK4.  The controller does not know it: it is part of the lumped uncertainty."""

    viscous: np.ndarray
    coulomb: np.ndarray
    smoothing: float = 0.01

    def torque(self, v: np.ndarray) -> np.ndarray:
        """τ_f at the joint velocities ``v``."""
        return self.viscous * v + self.coulomb * np.tanh(v / self.smoothing)


class Plant(ABC):
    """Forward dynamics of the true arm, whose actuators saturate at ``torque_limit``; an
    optional :class:`Friction` opposes the motion."""

    def __init__(self, torque_limit: np.ndarray, disturbance: TimeFunctions | None = None,
                 friction: Friction | None = None) -> None:
        self.torque_limit = np.asarray(torque_limit, float)
        self.disturbance = disturbance
        self.friction = friction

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
