"""The robot: a Pinocchio model, an end-effector frame and the task axes.

:meth:`Robot.evaluate` makes one set of Pinocchio calls for a state (q, q̇) and returns a
:class:`TaskTerms` holding everything a controller or the plant reads in one integrator stage:
M, C, G, J, J̇ of the nominal model and the task-space terms of eq. (5).

Task space.  The task output is y = p[axes] - origin, where p is the end-effector frame's world
position and ``axes`` a subset of (x, y, z).  For m task axes and n joints the terms are the
dynamically consistent operational-space ones (Khatib):

    Λ   = (J M⁻¹ Jᵀ)⁻¹                       task inertia        (M_x of eq. 5)
    J̄ᵀ  = Λ J M⁻¹                            maps joint torque to task force (J^{+T} of eq. 5)
    μ   = J̄ᵀ C q̇ - Λ J̇ q̇                      task Coriolis force (C_x x2 of eq. 5)
    g_x = J̄ᵀ G                               task gravity        (G_x of eq. 5)

so that Λ ẍ + μ + g_x = J̄ᵀ (τ + D) for τ = Jᵀ F + Nᵀ τ0, with Nᵀ = I - Jᵀ J̄ᵀ.  When J is
square these are exactly eq. (5)'s J^{-T} M J^{-1}, J^{-T}(C - M J^{-1} J̇) J^{-1} ẋ and J^{-T} G.
The UDE also needs Λ̇ ẋ, computed from Ṁ = C + Cᵀ (Pinocchio's C satisfies Property 2):

    Λ̇ ẋ = -Λ (J̇ u + J M⁻¹ (J̇ᵀ p - (C + Cᵀ) u)),   p = Λ ẋ,  u = M⁻¹ Jᵀ p.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from udetask.errors import RobotError
from udetask.kernels import joint_torque, smallest_singular_value, task_terms

AXES = {"x": 0, "y": 1, "z": 2}


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data wheel (data only, no loader)."""
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise RobotError("robot.name", "example-robot-data is not installed; "
                         "pip install example-robot-data, or give robot.urdf") from None
    for f in dist.files or []:
        parts = Path(str(f)).parts
        if "example-robot-data" in parts and "robots" in parts:
            i = parts.index("robots")
            return Path(str(dist.locate_file(Path(*parts[: i + 1]))))
    raise RobotError("robot.name", "example-robot-data is installed but ships no robots folder")


def find_frame(model: pin.Model, name: str) -> int:
    """Id of the frame ``name``; where a body and a joint share the name, the body's."""
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise RobotError("robot.end_effector", f"no frame {name!r}")
    order = (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT,
             pin.FrameType.JOINT)
    return min(matches, key=lambda i: order.index(model.frames[i].type)
               if model.frames[i].type in order else len(order))


@dataclass(frozen=True)
class KnownRobot:
    """An arm that ships with example-robot-data, by name."""

    name: str
    urdf: str                        # relative to the robots folder
    end_effector: str
    locked_joints: tuple[tuple[str, float], ...] = ()
    description: str = ""


KNOWN_ROBOTS: dict[str, KnownRobot] = {
    r.name: r
    for r in (
        KnownRobot("panda", "panda_description/urdf/panda.urdf", "panda_hand_tcp",
                   (("panda_finger_joint1", 0.0), ("panda_finger_joint2", 0.0)),
                   "Franka Emika Panda, 7-DoF"),
        KnownRobot("ur3", "ur_description/urdf/ur3_robot.urdf", "tool0", (),
                   "Universal Robots UR3"),
        KnownRobot("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0", (),
                   "Universal Robots UR5"),
        KnownRobot("ur10", "ur_description/urdf/ur10_robot.urdf", "tool0", (),
                   "Universal Robots UR10"),
        KnownRobot("z1", "z1_description/urdf/z1.urdf", "gripperStator",
                   (("jointGripper", 0.0),), "Unitree Z1, 6-DoF with gripper"),
        # its jaw joint and the body it moves share the name "gripper", which Pinocchio's
        # model reduction rejects: the jaw stays a joint, held by the null-space posture
        KnownRobot("so100", "so_arm_description/urdf/so100.urdf", "jaw", (),
                   "SO-ARM100, 5-DoF + jaw"),
        KnownRobot("so101", "so_arm_description/urdf/so101.urdf", "gripper_frame_link",
                   (("gripper", 0.0),), "SO-101, 5-DoF with gripper"),
    )
}


class TaskTerms:
    """Nominal dynamics and task-space terms at one state, shared by plant and controller.

    Arrays: n = model.nv joints, m task axes.  The simulation reuses one instance for every
    stage (:meth:`Robot.evaluate` with ``out``), so copy what must outlive the stage.

    Attributes: q (nq), v = q̇ (n); M = M0, M_inv, C = C0 (Ṁ - 2C skew), Cv = C0 q̇, g = G0;
    J (m, n) of eq. (4), J_dot, J_dot_v = J̇ q̇; x = y = x1, x_dot = x2 = J q̇;
    task_inertia Λ = M_x, task_inertia_inv = Λ⁻¹, force_map J̄ᵀ = Λ J M⁻¹ (J^{+T} when
    square), task_coriolis μ = C_x x2, task_gravity G_x, lamdot_xdot = Λ̇ ẋ; sigma_min (of J)
    and damped (the damped inverse was used).
    """

    __slots__ = ("C", "Cv", "J", "J_dot", "J_dot_v", "M", "M_inv", "damped", "force_map", "g",
                 "lamdot_xdot", "q", "sigma_min", "task_coriolis", "task_gravity",
                 "task_inertia", "task_inertia_inv", "v", "vec", "x", "x_dot")

    def __init__(self, n: int, m: int) -> None:
        self.q = np.zeros(0)
        self.v = np.zeros(n)
        self.M = np.zeros((n, n))
        self.M_inv = np.zeros((n, n))
        self.C = np.zeros((n, n))
        self.Cv = np.zeros(n)
        self.g = np.zeros(n)
        self.J = np.zeros((m, n))
        self.J_dot = np.zeros((m, n))
        self.x = np.zeros(m)
        self.task_inertia = np.zeros((m, m))
        self.task_inertia_inv = np.zeros((m, m))
        self.force_map = np.zeros((m, n))
        self.vec = np.zeros((5, m))
        self.J_dot_v, self.x_dot, self.task_coriolis, self.task_gravity, self.lamdot_xdot = (
            self.vec[0], self.vec[1], self.vec[2], self.vec[3], self.vec[4])
        self.sigma_min = 0.0
        self.damped = False

    @property
    def task_momentum(self) -> np.ndarray:
        """p = Λ ẋ (the UDE's filtered quantity)."""
        return self.task_inertia @ self.x_dot

    def task_inertia_rate_times_velocity(self) -> np.ndarray:
        """Λ̇ ẋ from Ṁ = C + Cᵀ (module docstring)."""
        return self.lamdot_xdot

    def joint_torque(self, task_force: np.ndarray, posture_torque: np.ndarray | None = None
                     ) -> np.ndarray:
        """τ = Jᵀ F + Nᵀ τ0 with Nᵀ = I - Jᵀ J̄ᵀ (Nᵀ τ0 leaves the task acceleration alone)."""
        posture = np.zeros(0) if posture_torque is None else np.asarray(posture_torque, float)
        return joint_torque(self.J, self.force_map, np.asarray(task_force, float), posture)


class Robot:
    """A fixed-base arm: Pinocchio model and data, end-effector frame, task axes and origin."""

    def __init__(self, model: pin.Model, end_effector: str, axes: Sequence[str],
                 origin: Sequence[float] | None = None, *, visual_model: pin.GeometryModel | None
                 = None, source: str = "",
                 damping_threshold: float = 1e-2, damping: float = 1e-3,
                 name: str = "") -> None:
        self.model = model
        self.data = model.createData()
        self.q_neutral = pin.neutral(model)
        self.visual_model = visual_model
        self.source = source
        self.name = name or model.name
        if not model.existFrame(end_effector):
            frames = [f.name for f in model.frames if f.name != "universe"]
            raise RobotError("robot.end_effector", f"frame {end_effector!r} is not in "
                             f"{source or model.name}; frames include {', '.join(frames[-6:])}")
        self.frame_name = end_effector
        self.frame_id = find_frame(model, end_effector)
        # views into Pinocchio's data, updated in place by its algorithms: reading them once
        # here saves building a numpy wrapper at every stage
        n = model.nv
        self._placement = self.data.oMf[self.frame_id]
        self._position = self._placement.translation
        self._M_upper = self.data.M.reshape(n, n)
        self._C = self.data.C.reshape(n, n)
        self._g = self.data.g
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
        self._warned_damping = False

    # --------------------------------------------------------------- construction
    @classmethod
    def from_urdf(cls, urdf: str | Path, end_effector: str, axes: Sequence[str],
                  origin: Sequence[float] | None = None, *,
                  package_dirs: Sequence[str | Path] = (),
                  locked_joints: Mapping[str, float] | None = None,
                  load_visuals: bool = True, name: str = "", **kwargs: float) -> Robot:
        """Load ``urdf`` into Pinocchio, lock ``locked_joints`` at their values, pick the frame."""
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
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on bad URDF
            raise RobotError("robot.urdf", f"Pinocchio cannot read {str(path)!r}: "
                             f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                             ) from None
        visual = None
        if load_visuals:
            try:
                visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL,
                                               package_dirs=dirs)
            except Exception as exc:
                raise RobotError("robot.urdf", f"cannot load the visual meshes of {str(path)!r} "
                                 f"({str(exc).splitlines()[0]}); add their folder to "
                                 "robot.package_dirs") from None
        if locked_joints:
            ids = []
            q_ref = pin.neutral(model)
            for jname, value in locked_joints.items():
                if not model.existJointName(jname):
                    names = [n for n in model.names if n != "universe"]
                    raise RobotError(f"robot.locked_joints.{jname}", f"no joint {jname!r} in "
                                     f"{path.name}; joints are {', '.join(names)}")
                jid = model.getJointId(jname)
                joint = model.joints[jid]
                if joint.nq != 1:
                    raise RobotError(f"robot.locked_joints.{jname}",
                                     "only 1-DoF joints can be locked at a value")
                q_ref[joint.idx_q] = float(value)
                ids.append(jid)
            try:
                if visual is not None:
                    model, visual = pin.buildReducedModel(model, visual, ids, q_ref)
                else:
                    model = pin.buildReducedModel(model, ids, q_ref)
            except ValueError as exc:
                raise RobotError("robot.locked_joints", f"Pinocchio cannot lock these joints "
                                 f"of {path.name}: {str(exc).splitlines()[0]}") from None
        return cls(model, end_effector, axes, origin, visual_model=visual, source=str(path),
                   name=name or path.stem, **kwargs)

    # --------------------------------------------------------------- kinematics
    def task_position(self, q: np.ndarray) -> np.ndarray:
        """y(q) = p_frame(q)[axes] - origin (forward kinematics only)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].translation[self.axes] - self.origin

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
        raise RobotError("initial.position", f"inverse kinematics did not reach {target.tolist()}"
                         " from the seed; check it is reachable, or give initial.q")

    def min_singular_value(self, q: np.ndarray) -> float:
        """Smallest singular value of J(q) (the loop's own closed form)."""
        return float(smallest_singular_value(np.ascontiguousarray(self.task_jacobian(q))))

    # --------------------------------------------------------------- dynamics
    def workspace(self) -> TaskTerms:
        """A :class:`TaskTerms` of this robot's sizes, to be filled by :meth:`evaluate`."""
        return TaskTerms(self.n, self.m)

    def evaluate(self, q: np.ndarray, v: np.ndarray, out: TaskTerms | None = None
                 ) -> TaskTerms:
        """All nominal and task-space terms at (q, q̇), written into ``out`` (or a new one).

        Pinocchio: computeAllTerms (M, G, J, J̇ of every joint), computeCoriolisMatrix and the
        frame's Jacobian and its time variation; everything else is one compiled kernel.
        """
        model, data = self.model, self.data
        terms = out if out is not None else TaskTerms(self.n, self.m)
        pin.computeAllTerms(model, data, q, v)           # data.M (upper), data.g, joint J, J̇
        pin.computeCoriolisMatrix(model, data, q, v)     # data.C
        pin.updateFramePlacements(model, data)
        J6 = pin.getFrameJacobian(model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        dJ6 = pin.getFrameJacobianTimeVariation(model, data, self.frame_id,
                                                pin.LOCAL_WORLD_ALIGNED)
        if self.n == 1:  # eigenpy returns n x 1 matrices as 1-D arrays
            J6, dJ6 = J6.reshape(-1, 1), dJ6.reshape(-1, 1)
        terms.sigma_min, terms.damped, ok = task_terms(
            self._M_upper, self._C, self._g, J6, dJ6, self._position, self.origin, self.axes, v,
            self.damping_threshold, self.damping, terms.M, terms.M_inv, terms.C, terms.g,
            terms.J, terms.J_dot, terms.task_inertia, terms.task_inertia_inv, terms.force_map,
            terms.Cv, terms.x, terms.vec)
        if not ok:
            raise np.linalg.LinAlgError("the task-space inertia J M⁻¹ Jᵀ is not positive "
                                        "definite (singular Jacobian)")
        terms.q = q
        terms.v = v
        if terms.damped and not self._warned_damping:
            warnings.warn(f"near a singularity (sigma_min(J) = {terms.sigma_min:.2e}): using "
                          "the damped task-space inverse", RuntimeWarning, stacklevel=2)
            self._warned_damping = True
        return terms
