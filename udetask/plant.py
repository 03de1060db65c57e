"""The true robot, which differs from the controller's nominal model.

Eq. (1): (M0 + ΔM0) q̈ + (C0 + ΔC0) q̇ + (G0 + ΔG0) = U(τ) + τ_d.  Two ways to make it differ:

* :class:`ScaledPlant`, the paper's section 4.1: each term scaled, M = s_M M0, C = s_C C0,
  G = s_G G0 (the paper: ΔM0 = -0.1 M0, ΔC0 = -0.2 C0, ΔG0 = -0.1 G0).  It reuses the nominal
  terms the controller already computed for the stage.
* :class:`InertialPlant`, physically consistent: the URDF's link masses and inertias scaled
  (and optionally centres of mass shifted), simulated by Pinocchio's ABA on that model.

Both add the external disturbance τ_d(t), given per joint as expressions of t.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from udetask.kernels import saturate, scaled_plant
from udetask.robot import TaskTerms


class Plant(ABC):
    """Forward dynamics of the true arm, whose actuators saturate at ``torque_limit``."""

    torque_limit: np.ndarray

    @abstractmethod
    def respond(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, U(τ)) for the state of ``terms``: eq. (1) with the commanded torque ``tau``
        saturated by eq. (2) and the external disturbance ``tau_d`` added."""


class ScaledPlant(Plant):
    """True M, C, G = s_M M0, s_C C0, s_G G0 (section 4.1)."""

    def __init__(self, torque_limit: np.ndarray, inertia: float = 0.9, coriolis: float = 0.8,
                 gravity: float = 0.9) -> None:
        self.torque_limit = np.asarray(torque_limit, float)
        self.inertia, self.coriolis, self.gravity = inertia, coriolis, gravity

    def respond(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """q̈ = (s_M M0)⁻¹ (U(τ) + τ_d - s_C C0 q̇ - s_G G0)."""
        return scaled_plant(terms.M_inv, terms.Cv, terms.g, tau, self.torque_limit, tau_d,
                            self.inertia, self.coriolis, self.gravity)


class InertialPlant(Plant):
    """A copy of the nominal model with perturbed inertial parameters, integrated by ABA."""

    def __init__(self, model: pin.Model, torque_limit: np.ndarray,
                 mass_scale: float | Sequence[float] = 1.0,
                 com_shift: Sequence[float] | None = None, mass_spread: float = 0.0,
                 seed: int = 0) -> None:
        self.torque_limit = np.asarray(torque_limit, float)
        true_model = model.copy()
        scales = np.broadcast_to(np.asarray(mass_scale, float), (model.njoints - 1,)).copy()
        if mass_spread > 0:
            rng = np.random.default_rng(seed)
            scales *= rng.uniform(1.0 - mass_spread, 1.0 + mass_spread, scales.shape)
        self.mass_scales = scales
        for j in range(1, model.njoints):
            inertia = true_model.inertias[j]
            lever = np.asarray(inertia.lever).copy()
            if com_shift is not None:
                lever = lever + np.asarray(com_shift, float)
            # scaling mass and rotational inertia about the CoM together keeps it physical
            true_model.inertias[j] = pin.Inertia(
                inertia.mass * scales[j - 1], lever, inertia.inertia * scales[j - 1])
        self.model = true_model
        self.data = true_model.createData()

    def respond(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """q̈ = ABA(q, q̇, U(τ) + τ_d) on the true model."""
        applied = saturate(tau, self.torque_limit)
        a = pin.aba(self.model, self.data, terms.q, terms.v, applied + tau_d)
        return np.array(a, dtype=float).reshape(-1), applied
