"""The true robot, which differs from the controller's nominal model.

Eq. (1): (M0 + ΔM0) q̈ + (C0 + ΔC0) q̇ + (G0 + ΔG0) = U(τ) + τ_d.  A plant owns the saturation
limits U_m of eq. (2) and the external disturbance τ_d(t) (per joint, expressions of t).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from udetask.references import TimeFunctions
from udetask.robot.task_space import TaskTerms


class Plant(ABC):
    """Forward dynamics of the true arm, whose actuators saturate at ``torque_limit``."""

    def __init__(self, torque_limit: np.ndarray, disturbance: TimeFunctions | None = None
                 ) -> None:
        self.torque_limit = np.asarray(torque_limit, float)
        self.disturbance = disturbance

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
