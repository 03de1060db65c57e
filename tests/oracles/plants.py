"""The plants in numpy: the scaled nominal model of section 4.1, the inertial (ABA) plant,
the MuJoCo plant through MuJoCo's Python bindings, friction, and first-order actuators with a
rate limit (the old Plant.respond_with)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from .laws import saturate
from .task_space import data_of


def _defined_in_product(cls: type, name: str) -> bool:
    """True when ``cls.name`` comes from udetask's own plant classes (not a plugin's)."""
    for klass in cls.__mro__:
        if name in vars(klass):
            return klass.__module__ in ("udetask.plant.base", "udetask.plant.scaled",
                                        "udetask.plant.inertial", "udetask.plant.mujoco")
    return True


def kind(plant: Any) -> str | None:
    """"scaled", "inertial" or "mujoco" for the product's plants; None for any other (a
    Python plant)."""
    from udetask.plant.inertial import InertialPlant
    from udetask.plant.scaled import ScaledPlant

    if not _defined_in_product(type(plant), "respond"):
        return None
    if isinstance(plant, ScaledPlant):
        return "scaled"
    if isinstance(plant, InertialPlant):
        return "inertial"
    if type(plant).__name__ == "MujocoPlant":
        return "mujoco"
    return None


def friction_torque(friction: Any, v: np.ndarray) -> np.ndarray:
    """τ_f = b q̇ + f_c tanh(q̇ / v_s)."""
    return friction.viscous * v + friction.coulomb * np.tanh(v / friction.smoothing)


def external(plant: Any, v: np.ndarray, tau_d: np.ndarray) -> np.ndarray:
    """τ_d - τ_f(q̇)."""
    return tau_d if plant.friction is None else tau_d - friction_torque(plant.friction, v)


def respond(plant: Any, terms: Any, tau: np.ndarray, tau_d: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """(q̈, U(τ)) of eq. (1) for the state of ``terms``; a Python plant's own respond."""
    which = kind(plant)
    if which is None:
        return plant.respond(terms, tau, tau_d)
    limit = np.asarray(plant.torque_limit, float)
    applied = saturate(tau, limit)
    ext = external(plant, terms.v, tau_d)
    if which == "scaled":
        return (terms.M_inv @ (applied + ext - plant.coriolis * terms.Cv - plant.gravity
                               * terms.g) / plant.inertia, applied)
    if which == "mujoco":
        return mujoco_acceleration(plant, terms, applied + ext), applied
    a = pin.aba(plant.model, data_of(plant.model), terms.q, terms.v, applied + ext)
    return np.array(a, dtype=float).reshape(-1), applied


def actuator_rate(actuator: Any, command: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """τ̇_a = clip((U(τ) - τ_a) / T_a, -R, R)."""
    r = (command - torque) / actuator.time_constant
    return r if actuator.rate_limit is None else np.clip(r, -actuator.rate_limit,
                                                         actuator.rate_limit)


def actuator_state(plant: Any, tau0: np.ndarray) -> np.ndarray:
    """τ_a(0) = U(τ(0)) with actuators, else empty."""
    if plant.actuator is None:
        return np.zeros(0)
    return saturate(tau0, np.asarray(plant.torque_limit, float))


def respond_with(plant: Any, terms: Any, tau: np.ndarray, tau_d: np.ndarray,
                 torque: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q̈, the torque on the joints, τ̇_a): :func:`respond` without actuator dynamics, else
    the arm driven by the actuators' torque ``torque`` = τ_a.  A plant that overrides
    respond_with itself (a plugin) answers with its own."""
    if not _defined_in_product(type(plant), "respond_with"):
        return plant.respond_with(terms, tau, tau_d, torque)
    if plant.actuator is None:
        a, applied = respond(plant, terms, tau, tau_d)
        return a, applied, torque
    command = saturate(tau, np.asarray(plant.torque_limit, float))
    a, applied = respond(plant, terms, torque, tau_d)
    return a, applied, actuator_rate(plant.actuator, command, torque)


def mujoco_acceleration(plant: Any, terms: Any, joint_torque: np.ndarray) -> np.ndarray:
    """q̈ of MuJoCo's mj_forward (Python bindings) at the state of ``terms`` with
    ``joint_torque`` applied, on a copy of the plant's mjData: joint angles from Pinocchio's
    configuration (atan2 of (cos, sin) on continuous joints)."""
    import mujoco

    data = mujoco.MjData(plant.model)
    data.qpos[:] = plant.data.qpos
    robot = plant.robot
    angles = pin.difference(robot.model, pin.neutral(robot.model), terms.q)
    dofs = list(plant.dofs)
    data.qpos[list(plant.qpos)] = angles
    data.qvel[dofs] = terms.v
    data.qfrc_applied[dofs] = joint_torque
    mujoco.mj_forward(plant.model, data)
    return np.array(data.qacc[dofs], dtype=float)
