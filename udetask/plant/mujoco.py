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

The engine calls MuJoCo through its C API (``mj_forward`` of the wheel's ``libmujoco``, on this
plant's ``mjModel`` and ``mjData``: src/engine/plants.hpp), so a MuJoCo run never enters Python
during the loop; :meth:`MujocoPlant.respond` asks the engine too.

MuJoCo reads the URDF as :func:`dynamics_urdf` rewrites it, the arm Pinocchio's model
describes and nothing else: no ``<visual>`` or ``<collision>`` (the dynamics need no mesh, so
``package://`` paths MuJoCo cannot open do not matter), each of ``robot.locked_joints`` turned
into a fixed joint whose origin is the joint's motion at its locked value (what Pinocchio's
``buildReducedModel`` does), the base placement B of ``robot.base`` composed into the joints
on the root link (what :func:`~udetask.robot.model.place_base` does), and a ``<mujoco>``
compiler element of udetask's own (replacing the file's): inertias only from the
``<inertial>`` elements, bodies on fixed joints fused into their parent (both as Pinocchio).
Optional: ``pip install "udetask[mujoco]"``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from udetask.engine import typed
from udetask.errors import ConfigError, RobotError
from udetask.plant.base import CompiledPlant, Friction
from udetask.references import TimeFunctions

#: what MuJoCo's compiler is told: inertia from <inertial> only, fixed-joint bodies fused
COMPILER = {"inertiafromgeom": "false", "fusestatic": "true", "balanceinertia": "false",
            "boundmass": "0", "boundinertia": "0", "discardvisual": "false"}


def _vector(text: str | None, default: str) -> np.ndarray:
    return np.array([float(x) for x in (text or default).split()], dtype=float)


def _placement(joint: ET.Element) -> pin.SE3:
    """The joint's ``<origin>`` as a placement (parent link to joint frame)."""
    origin = joint.find("origin")
    xyz = _vector(None if origin is None else origin.get("xyz"), "0 0 0")
    rpy = _vector(None if origin is None else origin.get("rpy"), "0 0 0")
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


def _set_placement(joint: ET.Element, placement: pin.SE3) -> None:
    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    origin.set("xyz", " ".join(repr(float(x)) for x in placement.translation))
    origin.set("rpy", " ".join(repr(float(x))
                               for x in pin.rpy.matrixToRpy(placement.rotation)))


def _motion(joint: ET.Element, value: float) -> pin.SE3:
    """The joint's own motion at ``value``: exp([ω] a) about the unit axis ω of a revolute
    or continuous joint, a translation a ω along a prismatic one's."""
    axis_el = joint.find("axis")
    axis = _vector(None if axis_el is None else axis_el.get("xyz"), "1 0 0")
    axis /= np.linalg.norm(axis)
    if joint.get("type") == "prismatic":
        return pin.SE3(np.eye(3), axis * value)
    return pin.SE3(pin.exp3(axis * value), np.zeros(3))


def dynamics_urdf(text: str | bytes, locked_joints: Mapping[str, float] | None = None,
                  base: tuple[Sequence[float], Sequence[float]] | None = None) -> str:
    """The URDF ``text`` as MuJoCo should read it (module docstring): the same inertials,
    joints, limits and dynamics, no geometry, locked joints fixed, the base placed.

    A joint locked at a has origin T_o; fixed, its origin is T_o · X(a), X(a) the joint's
    motion (:func:`_motion`).  A base B = (position, rpy) turns the origin T_o of every
    joint on the root link into B · T_o.
    """
    root = ET.fromstring(text)
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    for element in root.findall("mujoco"):
        root.remove(element)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name, value in (locked_joints or {}).items():
        joint = joints.get(name)
        if joint is None or joint.get("type") not in ("revolute", "continuous", "prismatic"):
            raise RobotError(f"robot.locked_joints.{name}", "is not a revolute, continuous or "
                             "prismatic joint of the URDF")
        _set_placement(joint, _placement(joint) * _motion(joint, float(value)))
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
            for element in joint.findall(tag):
                joint.remove(element)
    if base is not None:
        placement = pin.SE3(pin.rpy.rpyToMatrix(*[float(a) for a in base[1]]),
                            np.asarray(base[0], float).reshape(3))
        children = {j.find("child").get("link") for j in joints.values()
                    if j.find("child") is not None}
        roots = {link.get("name") for link in root.findall("link")} - children
        for joint in joints.values():
            parent = joint.find("parent")
            if parent is not None and parent.get("link") in roots:
                _set_placement(joint, placement * _placement(joint))
    mujoco_element = ET.Element("mujoco")
    ET.SubElement(mujoco_element, "compiler", COMPILER)
    root.insert(0, mujoco_element)
    return ET.tostring(root, encoding="unicode")


class MujocoPlant(CompiledPlant):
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
        text = dynamics_urdf(Path(urdf).read_bytes(), getattr(robot, "locked_joints", None),
                             getattr(robot, "base", None))
        try:
            model = mujoco.MjModel.from_xml_string(text)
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
                              f"{Path(urdf).name} and the arm has {len(names)}")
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
        # Pinocchio's body j is everything joint j moves up to the next joint: a MuJoCo body
        # without a joint of its own (fusestatic merges them; one it kept) takes the scale of
        # its nearest ancestor with a joint
        scale_of_body = {int(model.jnt_bodyid[mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_JOINT, name)]): scales[j] for j, name in enumerate(names)}
        for body in range(1, model.nbody):
            ancestor = body
            while ancestor and ancestor not in scale_of_body:
                ancestor = int(model.body_parentid[ancestor])
            if ancestor:
                model.body_mass[body] *= scale_of_body[ancestor]
                model.body_inertia[body] *= scale_of_body[ancestor]
        self.model = model
        self.data = mujoco.MjData(model)
        # q (Pinocchio's configuration) -> joint angles, as Robot.joint_angles, without a
        # Pinocchio call per stage: plain coordinates, and atan2 for continuous joints
        jm = robot.model
        plain_v, plain_q, turn_v, turn_q = [], [], [], []
        for j in range(1, jm.njoints):
            joint = jm.joints[j]
            if joint.nq == joint.nv == 1:
                plain_v.append(joint.idx_v)
                plain_q.append(joint.idx_q)
            else:                             # continuous: (cos, sin)
                turn_v.append(joint.idx_v)
                turn_q.append(joint.idx_q)
        self._angle_q = [0] * n
        self._continuous = [0] * n
        for v_index, q_index in zip(plain_v, plain_q):
            self._angle_q[v_index] = q_index
        for v_index, q_index in zip(turn_v, turn_q):
            self._angle_q[v_index], self._continuous[v_index] = q_index, 1

    compiled_plant = "mujoco"

    def compiled_parameters(self) -> dict:
        """The engine's ``MujocoHandles``: mj_forward of the loaded libmujoco, this plant's
        mjModel and mjData and the addresses of the mjData arrays the engine writes (qpos,
        qvel, qfrc_applied) and reads (qacc), with the joints' indices."""
        d, model = self.data, self.model
        return {"mujoco": typed(
            "MujocoHandles", forward=_mj_forward_address(self._mj), model=self.model._address,
            data=d._address, qpos=d.qpos.ctypes.data, qvel=d.qvel.ctypes.data,
            qacc=d.qacc.ctypes.data, qfrc_applied=d.qfrc_applied.ctypes.data,
            angle_q=self._angle_q, continuous=self._continuous, qposadr=list(self.qpos),
            dofadr=list(self.dofs), mujoco_nq=int(model.nq), mujoco_nv=int(model.nv),
            config_nq=int(self.robot.model.nq))}

    def engine_owner(self) -> Any:
        """MuJoCo's model and data, whose memory the engine writes and reads by address."""
        return (self.model, self.data)

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items()
                if k not in ("model", "data", "_mj", "_engine_plant")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._build(*self._args)


def _mj_forward_address(mujoco) -> int:
    """The address of ``mj_forward`` in the libmujoco the ``mujoco`` module loaded (the same
    library file, so the same code and the same structs as the Python bindings use)."""
    import ctypes

    folder = Path(mujoco.__file__).parent
    library = next(iter(sorted(folder.glob("libmujoco.so*"))), None)
    if library is None:
        raise ConfigError("plant.engine", f"no libmujoco in {folder}: reinstall mujoco")
    return int(ctypes.cast(ctypes.CDLL(str(library)).mj_forward, ctypes.c_void_p).value)
