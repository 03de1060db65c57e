"""The true arm: the paper's scaled terms or perturbed URDF inertias, saturation, τ_d."""

from udetask.plant.base import Actuator, Friction, Plant
from udetask.plant.inertial import InertialPlant
from udetask.plant.scaled import ScaledPlant

__all__ = ["Actuator", "Friction", "InertialPlant", "Plant", "ScaledPlant"]
