"""The paper's section 4.1 plant: each nominal term scaled, M = s_M M0, C = s_C C0, G = s_G G0
(the paper: ΔM0 = -0.1 M0, ΔC0 = -0.2 C0, ΔG0 = -0.1 G0).  It reuses the nominal terms the
controller already computed for the stage."""

from __future__ import annotations

import numpy as np

from udetask.plant.base import CompiledPlant, Friction
from udetask.references import TimeFunctions


class ScaledPlant(CompiledPlant):
    """True M, C, G = s_M M0, s_C C0, s_G G0 (section 4.1)."""

    def __init__(self, torque_limit: np.ndarray, inertia: float = 0.9, coriolis: float = 0.8,
                 gravity: float = 0.9, disturbance: TimeFunctions | None = None,
                 friction: Friction | None = None) -> None:
        super().__init__(torque_limit, disturbance, friction)
        self.inertia, self.coriolis, self.gravity = inertia, coriolis, gravity

    compiled_plant = "scaled"

    def compiled_parameters(self) -> dict[str, float]:
        """The scales for the compiled loop (src/engine/plants.hpp: q̈ = (s_M M0)⁻¹ (U(τ) + τ_d
        - s_C C0 q̇ - s_G G0))."""
        return {"inertia": self.inertia, "coriolis": self.coriolis, "gravity": self.gravity}
