"""The robot: a Pinocchio model, an end-effector frame and the task axes.

:meth:`Robot.evaluate` asks the engine (:attr:`Robot.arm`) for one state (q, q̇) and fills a
:class:`~udetask.robot.task_space.TaskTerms` with everything a controller or the plant reads in
one integrator stage: M, C, G, J, J̇ of the nominal model and the task-space terms of eq. (5)
(:mod:`udetask.robot.task_space`).  A robot pickles by its model (Pinocchio's serialisation),
so a resolved run can be sent to worker processes.
"""

from __future__ import annotations

import contextlib
import difflib
import math
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from udetask.engine import core
from udetask.errors import RobotError
from udetask.robot.catalogue import example_robot_data_dir
from udetask.robot.task_space import TaskTerms
from udetask.robot.urdf_check import with_resolved_meshes

AXES = {"x": 0, "y": 1, "z": 2}


@contextlib.contextmanager
def captured_stderr(lines: list[str]) -> Iterator[None]:
    """Capture what C++ code (Pinocchio's URDF parser) prints on file descriptor 2 into
    ``lines``, so the user sees udetask's one-line message instead."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):   # no real stderr (captured by a test)
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            lines.extend(ln for ln in tmp.read().decode("utf-8", "replace").splitlines()
                         if ln.strip())


def position_limit(model: pin.Model, joint: pin.JointModel) -> tuple[float, float] | None:
    """(lower, upper) of a 1-DoF joint stored in one coordinate when its URDF gives finite
    position limits with lower < upper; None otherwise (continuous joints have none)."""
    if joint.nv != 1 or joint.nq != 1:
        return None
    lo = float(model.lowerPositionLimit[joint.idx_q])
    up = float(model.upperPositionLimit[joint.idx_q])
    if np.isfinite(lo) and np.isfinite(up) and lo < up and max(abs(lo), abs(up)) < 1e30:
        return lo, up
    return None


def _joint_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tangent coordinate: the URDF's position limits (±inf for continuous joints, which
    have none) and velocity limits (inf where the URDF gives none or 0)."""
    n = model.nv
    lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    velocity = np.full(n, np.inf)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nv != 1:
            continue
        limit = position_limit(model, joint)
        if limit is not None:
            lower[joint.idx_v], upper[joint.idx_v] = limit
        vmax = model.velocityLimit[joint.idx_v]
        if np.isfinite(vmax) and 0 < vmax < 1e30:
            velocity[joint.idx_v] = vmax
    return lower, upper, velocity


def check_mimic_joints(path: Path, locked: Mapping[str, float]) -> None:
    """A URDF ``<mimic>`` couples a joint to another; udetask's model has independent joints
    (Pinocchio's URDF reading does not couple them), so a mimic joint is taken only locked,
    with the joint it mimics locked too at values that keep the coupling (the Panda's
    fingers, both at 0); anything else is refused naming the joint (a run that ignored the
    coupling would be wrong, however it ended)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()      # well-formed: udetask.robot.urdf_check read it
    kinds = {j.get("name"): j.get("type", "") for j in root.findall("joint")}
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        if mimic is None or joint.get("type") == "fixed":   # a fixed joint moves with nothing
            continue
        name, leader = joint.get("name", "?"), mimic.get("joint", "")
        if leader not in kinds:
            raise RobotError("robot.urdf", f"{path.name}: joint {name!r} mimics {leader!r}, "
                             "which is not a joint of the URDF")
        if leader == name:
            raise RobotError("robot.urdf", f"{path.name}: joint {name!r} mimics itself; "
                             "remove the <mimic>")
        try:
            k, o = float(mimic.get("multiplier", "1")), float(mimic.get("offset", "0"))
        except ValueError:
            raise RobotError("robot.urdf", f"{path.name}: joint {name!r}: its <mimic> "
                             "multiplier or offset is not a number") from None
        fixed_leader = kinds[leader] == "fixed"      # at 0: the follower is held at o
        if name not in locked or (leader not in locked and not fixed_leader):
            both = f"lock {name!r}" if fixed_leader else "lock both"
            raise RobotError("robot.locked_joints", f"joint {name!r} of {path.name} mimics "
                             f"{leader!r} (<mimic>), a coupling udetask does not simulate; "
                             f"{both} in robot.locked_joints (with {name} = "
                             f"{k:g} * {leader} + {o:g}) or remove the <mimic>")
        coupled = k * (0.0 if fixed_leader else float(locked[leader])) + o
        gap = float(locked[name]) - coupled
        if kinds[name] == "continuous":             # an angle modulo 2π
            gap = math.remainder(gap, 2 * math.pi)
        if abs(gap) > 1e-9 * max(1.0, abs(coupled)):
            raise RobotError(f"robot.locked_joints.{name}", f"{float(locked[name]):g} breaks "
                             f"its <mimic> of {leader!r}: {k:g} * "
                             f"{0.0 if fixed_leader else float(locked[leader]):g} "
                             f"+ {o:g} = {coupled:g}; lock it there")


def check_moving_mass(model: pin.Model, name: str) -> None:
    """Refuse a joint that moves no mass: a prismatic joint whose links (its child and
    everything beyond it) are massless, or a revolute one whose links have neither mass nor
    inertia.  M is singular at every configuration then (its diagonal entry is zero), so no
    run could start."""
    kinds = _joint_kinds(model)[0]
    for j in range(1, model.njoints):
        beyond = [model.inertias[i] for i in model.subtrees[j]]
        mass = sum(float(inertia.mass) for inertia in beyond)
        spin = sum(float(np.abs(inertia.inertia).sum()) for inertia in beyond)
        prismatic = kinds[model.joints[j].idx_v] == "prismatic"
        if mass <= 0.0 and (prismatic or spin <= 0.0):
            raise RobotError("robot.urdf", f"{name}: joint {model.names[j]!r} moves no mass "
                             "(the links it carries have no <inertial> with a mass), so the "
                             "joint-space inertia M is singular; give them their <inertial>, "
                             "or make the joint fixed or lock it in robot.locked_joints")


def _joint_kinds(model: pin.Model) -> tuple[list[str], np.ndarray]:
    """Per tangent coordinate: "prismatic" (m, m/s), "continuous" (an unbounded revolute
    joint stored as (cos, sin): its angle is defined modulo 2π) or "revolute" (rad, rad/s);
    and the mask of the continuous ones."""
    kinds = ["revolute"] * model.nv
    for j in range(1, model.njoints):
        joint = model.joints[j]
        short = joint.shortname()
        if short in ("JointModelPX", "JointModelPY", "JointModelPZ") or "Prismatic" in short:
            kind = "prismatic"
        elif joint.nv == 1 and joint.nq == 2:
            kind = "continuous"
        else:
            kind = "revolute"
        for i in range(joint.idx_v, joint.idx_v + joint.nv):
            kinds[i] = kind
    return kinds, np.array([k == "continuous" for k in kinds], dtype=bool)


def wrap_angle_difference(difference: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """``difference`` of two joint-angle vectors with the continuous joints' entries wrapped
    to (-π, π] (their angles are equal modulo 2π); other joints unchanged."""
    if not continuous.any():
        return difference
    wrapped = difference - 2 * np.pi * np.ceil((difference - np.pi) / (2 * np.pi))
    return np.where(continuous, wrapped, difference)


def place_base(model: pin.Model, visual: pin.GeometryModel | None, position: Sequence[float],
               rpy: Sequence[float]) -> None:
    """Move everything attached to the world (the first joints, fixed frames and visuals of the
    base) by the placement B = (rpy, position): the arm stands where the config says, and
    gravity stays -z of the world."""
    B = pin.SE3(pin.rpy.rpyToMatrix(*[float(a) for a in rpy]),
                np.asarray(position, float).reshape(3))
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = B * model.jointPlacements[j]
    for i, frame in enumerate(model.frames):
        if frame.parentJoint == 0 and frame.name != "universe":
            frame.placement = B * frame.placement
            model.frames[i] = frame
    if visual is not None:
        for obj in visual.geometryObjects:
            if obj.parentJoint == 0:
                obj.placement = B * obj.placement


#: M(q) counts as singular when its smallest eigenvalue is below this share of its largest
INERTIA_CONDITION = 1e-10


def joint_inertia(model: pin.Model, data: Any, q: np.ndarray) -> np.ndarray:
    """M(q) of ``model``, symmetric (Pinocchio's CRBA fills its upper part)."""
    mass = pin.crba(model, data, q)
    return np.triu(mass) + np.triu(mass, 1).T


def inertia_is_positive(mass: np.ndarray) -> bool:
    """Whether the joint-space inertia ``mass`` is finite and positive definite beyond
    rounding: two coaxial joints with a massless link between make M singular, and a
    Cholesky factorisation may still succeed on its rounding errors."""
    if not np.isfinite(mass).all():
        return False
    eigen = np.linalg.eigvalsh(mass)
    return bool(eigen[0] > INERTIA_CONDITION * max(eigen[-1], np.finfo(float).tiny))


def find_frame(model: pin.Model, name: str) -> int:
    """Id of the frame ``name``; where a body and a joint share the name, the body's."""
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise RobotError("robot.end_effector", f"no frame {name!r}")
    order = (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT,
             pin.FrameType.JOINT)
    return min(matches, key=lambda i: order.index(model.frames[i].type)
               if model.frames[i].type in order else len(order))


class Robot:
    """A fixed-base arm: Pinocchio model and data, end-effector frame, task axes and origin."""

    def __init__(self, model: pin.Model, end_effector: str, axes: Sequence[str],
                 origin: Sequence[float] | None = None, *, visual_model: pin.GeometryModel | None
                 = None, source: str = "",
                 damping_threshold: float = 1e-2, damping: float = 1e-3,
                 name: str = "") -> None:
        self.model = model
        self.q_neutral = pin.neutral(model)
        self.visual_model = visual_model
        self.source = source
        #: the sha256 of the URDF it was read from (udetask.spec.load_robot sets it)
        self.source_sha256: str | None = None
        self.name = name or model.name
        if not model.existFrame(end_effector):
            frames = [f.name for f in model.frames if f.name != "universe"]
            close = difflib.get_close_matches(str(end_effector), frames, n=1)
            raise RobotError("robot.end_effector", f"frame {end_effector!r} is not in "
                             f"{source or model.name}; "
                             + (f"did you mean {close[0]!r}? " if close else "")
                             + f"frames include {', '.join(frames[-6:])}")
        self.frame_name = end_effector
        self.frame_id = find_frame(model, end_effector)
        self._bind_data()
        bad = [a for a in axes if a not in AXES]
        if bad or not axes or len(set(axes)) != len(axes):
            raise RobotError("task.axes", f"{list(axes)!r} must be distinct names from x, y, z")
        self.axis_names = list(axes)
        self.axes = np.array([AXES[a] for a in axes], dtype=np.int64)
        self.m = len(axes)
        self.n = model.nv
        if self.m > self.n:
            raise RobotError("task.axes", f"{self.m} task axes but the arm has only {self.n} "
                             "joints; use fewer axes")
        self.origin = np.zeros(self.m) if origin is None else np.asarray(origin, float)
        if self.origin.shape != (self.m,):
            raise RobotError("task.origin", f"needs {self.m} numbers, one per task axis")
        self.damping_threshold = float(damping_threshold)
        self.damping = float(damping)
        self.position_lower, self.position_upper, self.velocity_limit = _joint_limits(model)
        #: what a run says of the arm in its warnings: a URDF velocity limit of 0 (read as
        #: none, as many generated URDFs write it)
        self.notes: tuple[str, ...] = tuple(
            f"robot.urdf: joint {model.names[j]!r} has velocity=\"0\" in its <limit>: read "
            "as no velocity limit (give its largest |q̇| to have it checked)"
            for j in range(1, model.njoints)
            if model.joints[j].nv == 1 and model.velocityLimit[model.joints[j].idx_v] == 0)
        self.joint_kinds, self.continuous = _joint_kinds(model)

    def joint_unit(self, j: int, velocity: bool = False) -> str:
        """The unit of joint ``j``'s position (or velocity): m for prismatic joints, else rad."""
        base = "m" if self.joint_kinds[j] == "prismatic" else "rad"
        return f"{base}/s" if velocity else base

    def __getstate__(self) -> dict:
        """Pickle the models and settings; Pinocchio's data and its views are rebuilt."""
        state = {k: v for k, v in self.__dict__.items()
                 if k not in ("data", "_arm")}
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_data()

    def _bind_data(self) -> None:
        """Pinocchio's data for the Python-side queries (positions, Jacobians, IK)."""
        self.data = self.model.createData()

    # --------------------------------------------------------------- construction
    @classmethod
    def from_urdf(cls, urdf: str | Path, end_effector: str, axes: Sequence[str],
                  origin: Sequence[float] | None = None, *,
                  package_dirs: Sequence[str | Path] = (),
                  locked_joints: Mapping[str, float] | None = None,
                  load_visuals: bool = True, name: str = "",
                  base: tuple[Sequence[float], Sequence[float]] | None = None,
                  **kwargs: float) -> Robot:
        """Load ``urdf`` into Pinocchio, lock ``locked_joints`` at their values (a joint
        angle, a continuous joint's included, or a prismatic joint's position), place the
        base at ``base`` = (position, roll-pitch-yaw) in the world (gravity stays -z), pick
        the frame.  The robot keeps ``locked_joints`` and ``base`` as attributes."""
        path = Path(urdf)
        if not path.is_file():
            raise RobotError("robot.urdf", f"file {str(path)!r} not found; give a path to a "
                             "URDF, or robot.name for a bundled arm")
        dirs = [str(Path(d)) for d in package_dirs] + [str(path.parent)]
        erd = None
        with contextlib.suppress(RobotError):
            erd = example_robot_data_dir()
        if erd is not None:
            dirs.append(str(erd.parent.parent))  # .../share, for package://example-robot-data/...
        said: list[str] = []
        try:
            with captured_stderr(said):
                model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on bad URDF
            first = (str(exc).splitlines() or said or [type(exc).__name__])[0]
            raise RobotError("robot.urdf", f"Pinocchio cannot read {str(path)!r}: {first}"
                             ) from None
        visual = None
        if load_visuals:
            try:
                # the meshes the URDF check found (udetask.robot.urdf_check), by one rule
                text = with_resolved_meshes(path, package_dirs)
                with captured_stderr(said):
                    visual = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL,
                                                         package_dirs=dirs)
            except Exception as exc:
                raise RobotError("robot.urdf", f"cannot load the visual meshes of {str(path)!r} "
                                 f"({str(exc).splitlines()[0]}); add their folder to "
                                 "robot.package_dirs") from None
        if locked_joints:
            ids = []
            # q_ref = neutral ⊕ a: a revolute or prismatic joint at a, a continuous one at
            # (cos a, sin a) (it is one degree of freedom with nq = 2)
            locked_angles = np.zeros(model.nv)
            for jname, value in locked_joints.items():
                if not model.existJointName(jname):
                    names = [n for n in model.names if n != "universe"]
                    close = difflib.get_close_matches(str(jname), names, n=1)
                    raise RobotError(f"robot.locked_joints.{jname}", f"no joint {jname!r} in "
                                     f"{path.name}; "
                                     + (f"did you mean {close[0]!r}? " if close else "")
                                     + f"joints are {', '.join(names)}")
                jid = model.getJointId(jname)
                joint = model.joints[jid]
                if joint.nv != 1:
                    raise RobotError(f"robot.locked_joints.{jname}",
                                     "only 1-DoF joints can be locked at a value")
                limit = position_limit(model, joint)
                if limit is not None and not limit[0] <= float(value) <= limit[1]:
                    kind = _joint_kinds(model)[0][joint.idx_v]
                    unit = "m" if kind == "prismatic" else "rad"
                    raise RobotError(f"robot.locked_joints.{jname}", f"{float(value):g} {unit} "
                                     f"is outside the joint's URDF position limits "
                                     f"[{limit[0]:g}, {limit[1]:g}] {unit}; lock it within "
                                     "them")
                locked_angles[joint.idx_v] = float(value)
                ids.append(jid)
            q_ref = pin.integrate(model, pin.neutral(model), locked_angles)
            # Pinocchio's reduction refuses a joint whose child body has the same name (the
            # SO-100's jaw "gripper"): the body frame is renamed <name>_body first
            for i, frame in enumerate(model.frames):
                if frame.type == pin.FrameType.BODY and frame.name in locked_joints:
                    frame.name = f"{frame.name}_body"
                    model.frames[i] = frame
            try:
                if visual is not None:
                    model, visual = pin.buildReducedModel(model, visual, ids, q_ref)
                else:
                    model = pin.buildReducedModel(model, ids, q_ref)
            except ValueError as exc:
                raise RobotError("robot.locked_joints", f"Pinocchio cannot lock these joints "
                                 f"of {path.name}: {str(exc).splitlines()[0]}") from None
        check_mimic_joints(path, locked_joints or {})     # (after the locked names' checks)
        check_moving_mass(model, path.name)
        if base is not None:
            place_base(model, visual, base[0], base[1])
        robot = cls(model, end_effector, axes, origin, visual_model=visual, source=str(path),
                    name=name or path.stem, **kwargs)
        # how the model was made from ``source``, for a second engine reading the same file
        robot.locked_joints = {k: float(v) for k, v in (locked_joints or {}).items()}
        robot.base = (None if base is None else
                      ([float(x) for x in base[0]], [float(a) for a in base[1]]))
        return robot

    # --------------------------------------------------------------- kinematics
    def task_position(self, q: np.ndarray) -> np.ndarray:
        """y(q) = p_frame(q)[axes] - origin (forward kinematics only)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].translation[self.axes] - self.origin

    def frame_rotation(self, q: np.ndarray) -> np.ndarray:
        """The end-effector frame's orientation in the world at q."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].rotation.copy()

    def task_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q): rows ``axes`` of the frame's LOCAL_WORLD_ALIGNED linear Jacobian."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        J6 = pin.getFrameJacobian(self.model, self.data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        return J6.reshape(6, self.n)[self.axes]

    def joint_angles(self, q: np.ndarray) -> np.ndarray:
        """q as n angles/positions: the tangent vector from the neutral configuration."""
        return pin.difference(self.model, self.q_neutral, q)

    def configuration(self, angles: Sequence[float]) -> np.ndarray:
        """The configuration (nq) with joint angles/positions ``angles`` (n)."""
        angles = np.asarray(angles, float)
        if angles.shape != (self.n,):
            raise RobotError("initial.q", f"needs {self.n} joint values, got {angles.size}")
        return pin.integrate(self.model, self.q_neutral, angles)

    def inverse_kinematics(self, target: np.ndarray, seed: np.ndarray, *, tol: float = 1e-12,
                           iterations: int = 200) -> np.ndarray:
        """Configuration with y(q) = target, by damped Newton steps from ``seed`` (nq).

        The seed picks the branch (e.g. the elbow sign of a two-link arm).  For n > m the
        minimum-norm step keeps the solution close to the seed.
        """
        q = seed.copy()
        limited = np.isfinite(self.position_lower)
        margin = 0.02 * np.where(limited, self.position_upper - self.position_lower, 0.0)
        low, high = self.position_lower + margin, self.position_upper - margin
        for _ in range(iterations):
            err = target - self.task_position(q)
            if np.linalg.norm(err) < tol:
                return q
            J = self.task_jacobian(q)
            step = J.T @ np.linalg.solve(J @ J.T + 1e-10 * np.eye(self.m), err)
            norm = np.linalg.norm(step)
            if norm > 0.2:
                step *= 0.2 / norm
            q = pin.integrate(self.model, q, step)
            if limited.any():       # stay inside the URDF's position limits (projected Newton)
                angles = self.joint_angles(q)
                clipped = np.where(limited, np.clip(angles, low, high), angles)
                if np.any(clipped != angles):
                    q = self.configuration(clipped)
        raise RobotError("initial.position", f"inverse kinematics did not reach {target.tolist()}"
                         " from the seed; check it is reachable, or give initial.q")

    def min_singular_value(self, q: np.ndarray) -> float:
        """Smallest singular value of J(q) (by LAPACK: the start check needs no kernel)."""
        return float(np.linalg.svd(self.task_jacobian(q), compute_uv=False)[-1])

    def joint_inertia(self, q: np.ndarray) -> np.ndarray:
        """The joint-space inertia M(q), symmetric (Pinocchio's CRBA fills its upper part)."""
        return joint_inertia(self.model, self.data, q)

    def inertia_is_positive(self, q: np.ndarray) -> bool:
        """Whether the joint-space inertia M(q) is positive definite beyond rounding (the
        start check; :func:`inertia_is_positive`)."""
        return inertia_is_positive(self.joint_inertia(q))

    # --------------------------------------------------------------- dynamics
    def workspace(self) -> TaskTerms:
        """A :class:`TaskTerms` of this robot's sizes, to be filled by :meth:`evaluate`."""
        return TaskTerms(self.n, self.m, self.model.nq)

    @property
    def arm(self) -> Any:
        """This robot as the engine holds it (``udetask._engine.Arm``: a copy of its
        ``pinocchio.Model`` with the frame, axes, origin and damping); built again when any of
        those changed since, the model compared in full (Pinocchio's ``==``, about 1 µs), so a
        model changed in place is seen too."""
        key = (int(self.frame_id), tuple(int(a) for a in self.axes),
               np.asarray(self.origin, float).tobytes(), self.damping_threshold, self.damping)
        held = self.__dict__.get("_arm")
        if held is None or held[0] != key or held[1] != self.model:
            arm = core().Arm(self.model, int(self.frame_id), [int(a) for a in self.axes],
                             np.asarray(self.origin, float), self.damping_threshold,
                             self.damping)
            held = (key, self.model.copy(), arm)
            self.__dict__["_arm"] = held
        return held[2]

    def evaluate(self, q: np.ndarray, v: np.ndarray, out: TaskTerms | None = None
                 ) -> TaskTerms:
        """All nominal and task-space terms at (q, q̇), written into ``out`` (or a new one) by
        the engine (src/engine/terms.hpp: CRBA, gravity, the Coriolis matrix, the frame's
        Jacobian and its time variation, then the operational-space terms); a
        :class:`numpy.linalg.LinAlgError` where M or J M⁻¹ Jᵀ is not positive definite."""
        terms = out if out is not None else self.workspace()
        self.arm.evaluate(np.asarray(q, float), np.asarray(v, float), terms)
        return terms
