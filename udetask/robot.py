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

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from udetask.errors import RobotError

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
        KnownRobot("ur3", "ur_description/urdf/ur3_robot.urdf", "tool0", (), "Universal Robots UR3"),
        KnownRobot("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0", (), "Universal Robots UR5"),
        KnownRobot("ur10", "ur_description/urdf/ur10_robot.urdf", "tool0", (),
                   "Universal Robots UR10"),
        KnownRobot("z1", "z1_description/urdf/z1.urdf", "link06", (), "Unitree Z1, 6-DoF"),
        KnownRobot("so100", "so_arm_description/urdf/so100.urdf", "Fixed_Jaw", (("Jaw", 0.0),),
                   "SO-ARM100, 5-DoF with gripper"),
        KnownRobot("so101", "so_arm_description/urdf/so101.urdf", "gripper_frame_link",
                   (("gripper", 0.0),), "SO-101, 5-DoF with gripper"),
    )
}


@dataclass
class TaskTerms:
    """Nominal dynamics and task-space terms at one state, shared by plant and controller.

    Arrays: n = model.nv joints, m task axes.
    """

    q: np.ndarray          # (nq,) configuration
    v: np.ndarray          # (n,)  joint velocity q̇
    M: np.ndarray          # (n,n) M0 of eq. (1)
    M_inv: np.ndarray      # (n,n)
    C: np.ndarray          # (n,n) C0 of eq. (1), Ṁ - 2C skew
    Cv: np.ndarray         # (n,)  C0 q̇
    g: np.ndarray          # (n,)  G0
    J: np.ndarray          # (m,n) task Jacobian, eq. (4)
    J_dot: np.ndarray      # (m,n) J̇
    J_dot_v: np.ndarray    # (m,)  J̇ q̇
    x: np.ndarray          # (m,)  task output y = x1
    x_dot: np.ndarray      # (m,)  x2 = J q̇
    task_inertia: np.ndarray        # (m,m) Λ = M_x
    task_inertia_inv: np.ndarray    # (m,m) Λ⁻¹ = J M⁻¹ Jᵀ (+ ρ² I where damped)
    force_map: np.ndarray           # (m,n) J̄ᵀ = Λ J M⁻¹  (J^{+T} when square)
    task_coriolis: np.ndarray       # (m,)  μ = C_x x2
    task_gravity: np.ndarray        # (m,)  G_x
    sigma_min: float                # smallest singular value of J
    damped: bool                    # True where the damped inverse was used

    @property
    def task_momentum(self) -> np.ndarray:
        """p = Λ ẋ (the UDE's filtered quantity)."""
        return self.task_inertia @ self.x_dot

    def task_inertia_rate_times_velocity(self) -> np.ndarray:
        """Λ̇ ẋ from Ṁ = C + Cᵀ (module docstring)."""
        p = self.task_momentum
        u = self.M_inv @ (self.J.T @ p)
        inner = self.J_dot @ u + self.J @ (self.M_inv @ (self.J_dot.T @ p - (self.C + self.C.T) @ u))
        return -self.task_inertia @ inner

    def joint_torque(self, task_force: np.ndarray, posture_torque: np.ndarray | None = None
                     ) -> np.ndarray:
        """τ = Jᵀ F + Nᵀ τ0 with Nᵀ = I - Jᵀ J̄ᵀ (Nᵀ τ0 leaves the task acceleration alone)."""
        tau = self.J.T @ task_force
        if posture_torque is not None:
            tau = tau + posture_torque - self.J.T @ (self.force_map @ posture_torque)
        return tau


class Robot:
    """A fixed-base arm: Pinocchio model and data, end-effector frame, task axes and origin."""

    def __init__(self, model: pin.Model, end_effector: str, axes: Sequence[str],
                 origin: Sequence[float] | None = None, *, visual_model: pin.GeometryModel | None
                 = None, collision_model: pin.GeometryModel | None = None, source: str = "",
                 damping_threshold: float = 1e-2, damping: float = 1e-3,
                 name: str = "") -> None:
        self.model = model
        self.data = model.createData()
        self.visual_model = visual_model
        self.collision_model = collision_model
        self.source = source
        self.name = name or model.name
        if not model.existFrame(end_effector):
            frames = [f.name for f in model.frames if f.name != "universe"]
            raise RobotError("robot.end_effector", f"frame {end_effector!r} is not in "
                             f"{source or model.name}; frames include {', '.join(frames[-6:])}")
        self.frame_name = end_effector
        self.frame_id = model.getFrameId(end_effector)
        bad = [a for a in axes if a not in AXES]
        if bad or not axes or len(set(axes)) != len(axes):
            raise RobotError("task.axes", f"{list(axes)!r} must be distinct names from x, y, z")
        self.axis_names = list(axes)
        self.axes = np.array([AXES[a] for a in axes])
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
        try:
            erd = example_robot_data_dir()
        except RobotError:
            pass
        if erd is not None:
            dirs.append(str(erd.parent.parent))  # .../share, for package://example-robot-data/...
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on bad URDF
            raise RobotError("robot.urdf", f"Pinocchio cannot read {str(path)!r}: "
                             f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                             ) from None
        visual = None
        collision = None
        if load_visuals:
            try:
                visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL, package_dirs=dirs)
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
            if visual is not None:
                model, visual = pin.buildReducedModel(model, visual, ids, q_ref)
            else:
                model = pin.buildReducedModel(model, ids, q_ref)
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
        return pin.difference(self.model, pin.neutral(self.model), q)

    def configuration(self, angles: Sequence[float]) -> np.ndarray:
        """The configuration (nq) with joint angles/positions ``angles`` (n)."""
        angles = np.asarray(angles, float)
        if angles.shape != (self.n,):
            raise RobotError("initial.q", f"needs {self.n} joint values, got {angles.size}")
        return pin.integrate(self.model, pin.neutral(self.model), angles)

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
        """Smallest singular value of J(q)."""
        J = self.task_jacobian(q)
        return float(np.sqrt(max(np.linalg.eigvalsh(J @ J.T)[0], 0.0)))

    # --------------------------------------------------------------- dynamics
    def evaluate(self, q: np.ndarray, v: np.ndarray) -> TaskTerms:
        """All nominal and task-space terms at (q, q̇): one call per Pinocchio quantity."""
        model, data = self.model, self.data
        n = self.n  # eigenpy returns n x 1 matrices as 1-D arrays: reshape every matrix
        M = pin.crba(model, data, q).reshape(n, n)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        C = pin.computeCoriolisMatrix(model, data, q, v).reshape(n, n).copy()
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.updateFramePlacements(model, data)
        rows = self.axes
        J = pin.getFrameJacobian(model, data, self.frame_id,
                                 pin.LOCAL_WORLD_ALIGNED).reshape(6, n)[rows]
        J_dot = pin.getFrameJacobianTimeVariation(model, data, self.frame_id,
                                                  pin.LOCAL_WORLD_ALIGNED).reshape(6, n)[rows]
        x = data.oMf[self.frame_id].translation[rows] - self.origin
        M_inv = np.linalg.inv(M)
        JMinv = J @ M_inv
        A = JMinv @ J.T
        JJt = J @ J.T
        sigma_min = float(np.sqrt(max(np.linalg.eigvalsh(JJt)[0], 0.0)))
        damped = sigma_min < self.damping_threshold
        if damped:
            # variable damping (Nakamura-Maciejewski): zero at the threshold, full at sigma = 0
            rho2 = (1.0 - (sigma_min / self.damping_threshold) ** 2) * self.damping * np.trace(A)
            A = A + rho2 * np.eye(self.m)
            Lam = np.linalg.inv(A)
            if not self._warned_damping:
                warnings.warn(f"near a singularity (sigma_min(J) = {sigma_min:.2e}): using the "
                              "damped task-space inverse", RuntimeWarning, stacklevel=2)
                self._warned_damping = True
        else:
            Lam = np.linalg.inv(A)
        force_map = Lam @ JMinv
        Cv = C @ v
        J_dot_v = J_dot @ v
        return TaskTerms(
            q=q, v=v, M=M, M_inv=M_inv, C=C, Cv=Cv, g=g, J=J, J_dot=J_dot, J_dot_v=J_dot_v,
            x=x, x_dot=J @ v, task_inertia=Lam, task_inertia_inv=A, force_map=force_map,
            task_coriolis=force_map @ Cv - Lam @ J_dot_v, task_gravity=force_map @ g,
            sigma_min=sigma_min, damped=damped)
