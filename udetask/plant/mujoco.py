"""MuJoCo as an independent true arm: the same URDF loaded into MuJoCo, whose forward dynamics
(its own rigid-body implementation, not Pinocchio's) give q̈; udetask's RK4 integrates it at
``simulation.dt`` with the same saturation, disturbance and friction, while the controller
keeps its Pinocchio model.

MuJoCo is told to simulate what the Pinocchio plants simulate: contacts and joint limits are
off (the loop reports limits, it does not enforce them), gravity is the Pinocchio model's, and
the URDF's ``<dynamics damping friction>`` that MuJoCo's importer reads are zeroed unless
``urdf_dynamics`` keeps them.  ``armature`` and ``damping`` (per joint) then add what MuJoCo
models and Pinocchio's plants do not: rotor inertia on the joint axis and viscous damping.
Masses and rotational inertias are scaled per body like :class:`InertialPlant`'s.
Optional: ``pip install "udetask[mujoco]"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from udetask.errors import ConfigError
from udetask.plant.base import Friction, Plant
from udetask.references import TimeFunctions
from udetask.robot.task_space import TaskTerms
from udetask.saturation import saturate


class MujocoPlant(Plant):
    """The true arm in MuJoCo (module docstring)."""

    def __init__(self, urdf: str | Path, robot, torque_limit: np.ndarray,
                 mass_scale: float | Sequence[float] = 1.0, armature: Sequence[float] | float = 0,
                 damping: Sequence[float] | float = 0, urdf_dynamics: bool = False,
                 disturbance: TimeFunctions | None = None, friction: Friction | None = None
                 ) -> None:
        super().__init__(torque_limit, disturbance, friction)
        self._args = (str(urdf), robot, np.asarray(torque_limit, float), mass_scale, armature,
                      damping, urdf_dynamics)
        self._build(*self._args)

    def _build(self, urdf: str, robot, torque_limit, mass_scale, armature, damping,
               urdf_dynamics) -> None:
        try:
            import mujoco
        except ImportError:
            raise ConfigError("plant.engine", "'mujoco' needs MuJoCo: pip install "
                              "'udetask[mujoco]'") from None
        self._mj = mujoco
        try:
            model = mujoco.MjModel.from_xml_path(str(urdf))
        except ValueError as exc:
            raise ConfigError("plant.engine", f"MuJoCo cannot load {urdf!r}: "
                              f"{str(exc).splitlines()[0]}") from None
        names = list(robot.model.names[1:])
        self.robot = robot
        self.qpos, self.dofs = [], []
        for name in names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0 or int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                                           int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ConfigError("plant.engine", f"MuJoCo's model of {Path(urdf).name} has no "
                                  f"hinge or slide joint {name!r}")
            self.qpos.append(int(model.jnt_qposadr[jid]))
            self.dofs.append(int(model.jnt_dofadr[jid]))
        if model.nv != len(names):
            raise ConfigError("plant.engine", f"MuJoCo sees {model.nv} joints in "
                              f"{Path(urdf).name} and the arm has {len(names)} (locked joints "
                              "are not supported with plant.engine: mujoco)")
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(
            mujoco.mjtDisableBit.mjDSBL_LIMIT)
        model.opt.gravity[:] = np.asarray(robot.model.gravity.linear, float)
        if not urdf_dynamics:
            model.dof_damping[:] = 0.0
            model.dof_frictionloss[:] = 0.0
        n = len(names)
        model.dof_armature[self.dofs] += np.broadcast_to(np.asarray(armature, float), (n,))
        model.dof_damping[self.dofs] += np.broadcast_to(np.asarray(damping, float), (n,))
        scales = np.broadcast_to(np.asarray(mass_scale, float), (n,))
        for j, name in enumerate(names):
            body = model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]
            model.body_mass[body] *= scales[j]
            model.body_inertia[body] *= scales[j]
        self.model = model
        self.data = mujoco.MjData(model)

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("model", "data", "_mj")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._build(*self._args)

    def respond(self, terms: TaskTerms, tau: np.ndarray, tau_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """q̈ from MuJoCo's forward dynamics at (q, q̇) with U(τ) + τ_d - τ_f applied."""
        applied = saturate(tau, self.torque_limit)
        d = self.data
        d.qpos[self.qpos] = self.robot.joint_angles(terms.q)
        d.qvel[self.dofs] = terms.v
        d.qfrc_applied[self.dofs] = applied + self.external(terms.v, tau_d)
        self._mj.mj_forward(self.model, d)
        return np.array(d.qacc[self.dofs], dtype=float), applied
