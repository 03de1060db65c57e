"""The paper's section 4.1 plant: each nominal term scaled, M = s_M M0, C = s_C C0, G = s_G G0
(the paper: ΔM0 = -0.1 M0, ΔC0 = -0.2 C0, ΔG0 = -0.1 G0).  It reuses the nominal terms the
controller already computed for the stage."""

from __future__ import annotations

import numpy as np

from udetask.jit import njit
from udetask.linalg import mv
from udetask.plant.base import Friction, Plant
from udetask.references import TimeFunctions
from udetask.robot.task_space import TaskTerms
from udetask.saturation import saturate


class ScaledPlant(Plant):
    """True M, C, G = s_M M0, s_C C0, s_G G0 (section 4.1)."""

    def __init__(self, torque_limit: np.ndarray, inertia: float = 0.9, coriolis: float = 0.8,
                 gravity: float = 0.9, disturbance: TimeFunctions | None = None,
                 friction: Friction | None = None) -> None:
        super().__init__(torque_limit, disturbance, friction)
        self.inertia, self.coriolis, self.gravity = inertia, coriolis, gravity

    compiled_plant = "scaled"

    def compiled_parameters(self) -> dict[str, float]:
        """The scales for the compiled loop (src/engine/plants.hpp)."""
        return {"inertia": self.inertia, "coriolis": self.coriolis, "gravity": self.gravity}

    def respond(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """q̈ = (s_M M0)⁻¹ (U(τ) + τ_d - s_C C0 q̇ - s_G G0)."""
        return scaled_plant(terms.M_inv, terms.Cv, terms.g, tau, self.torque_limit,
                            self.external(terms.v, tau_d), self.inertia, self.coriolis,
                            self.gravity)


@njit(cache=True)
def scaled_plant(M_inv, Cv, g, tau, limit, tau_d, s_inertia, s_coriolis, s_gravity):
    """(q̈, U(τ)) with q̈ = (s_M M0)⁻¹ (U(τ) + τ_d - s_C C0 q̇ - s_G G0) (section 4.1)."""
    applied = saturate(tau, limit)
    return mv(M_inv, applied + tau_d - s_coriolis * Cv - s_gravity * g) / s_inertia, applied
