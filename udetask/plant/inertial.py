"""A physically consistent plant: the URDF's link masses and inertias scaled (and optionally
centres of mass shifted), integrated by Pinocchio's ABA on that perturbed model."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from udetask.plant.base import CompiledPlant, Friction
from udetask.references import TimeFunctions


class InertialPlant(CompiledPlant):
    """A copy of the nominal model with perturbed inertial parameters, integrated by ABA.

    ``mass_scale`` (one number or one per moving body) multiplies each body's mass and
    rotational inertia about its CoM together, which keeps it physical; ``mass_spread`` > 0
    multiplies each body's scale by a factor drawn uniformly from [1 - spread, 1 + spread]
    with ``seed``.
    """

    def __init__(self, model: pin.Model, torque_limit: np.ndarray,
                 mass_scale: float | Sequence[float] = 1.0,
                 com_shift: Sequence[float] | None = None, mass_spread: float = 0.0,
                 seed: int = 0, disturbance: TimeFunctions | None = None,
                 friction: Friction | None = None) -> None:
        super().__init__(torque_limit, disturbance, friction)
        true_model = model.copy()
        scales = np.broadcast_to(np.asarray(mass_scale, float), (model.njoints - 1,)).copy()
        if mass_spread > 0:
            rng = np.random.default_rng(seed)
            scales *= rng.uniform(1.0 - mass_spread, 1.0 + mass_spread, scales.shape)
        for j in range(1, model.njoints):
            inertia = true_model.inertias[j]
            lever = np.asarray(inertia.lever).copy()
            if com_shift is not None:
                lever = lever + np.asarray(com_shift, float)
            true_model.inertias[j] = pin.Inertia(
                inertia.mass * scales[j - 1], lever, inertia.inertia * scales[j - 1])
        self.model = true_model

    compiled_plant = "inertial"

    def compiled_parameters(self) -> dict[str, float]:
        """Nothing but the model (:attr:`model`, which the engine copies as a pinocchio.Model
        and integrates by ABA: q̈ = ABA(q, q̇, U(τ) + τ_d))."""
        return {}
