"""From a validated :class:`~udetask.config.Config` to a resolved run specification.

:func:`resolve` is the one place where a run is checked: the robot and frame exist; vector
lengths match the joints and task axes; the controller's gains have one value or one per axis;
Assumptions 2-3 hold on the whole time grid (F_i1, F_i2 > 0, -F_i1 < y_d < F_i2); the initial
output is strictly inside the box; J is not singular at the start (Assumption 1).  Each failure
is one :class:`ConfigError` naming the field.  A :class:`RunSpec` holds typed, checked parts;
:meth:`RunSpec.simulation` builds the loop from them with no further validation, and a spec
pickles, so ``compare`` resolves once in the parent and sends specs to its workers.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from udetask.config import Config
from udetask.controllers.base import Controller, ControlSetup, OrientationHold, PostureTask
from udetask.controllers.registry import get_controller
from udetask.errors import ConfigError, InfeasibleStartError, RobotError
from udetask.plant.base import Actuator, Friction, Plant
from udetask.plant.inertial import InertialPlant
from udetask.plant.scaled import ScaledPlant
from udetask.references import Reference, TimeFunctions
from udetask.results.result import SimResult
from udetask.robot.catalogue import KNOWN_ROBOTS, example_robot_data_dir
from udetask.robot.model import Robot, inertia_is_positive, joint_inertia
from udetask.settings import ControlSettings, SimulationSettings
from udetask.sim.loop import Simulation
from udetask.sim.stability import fastest_mode, max_stable_steps
from udetask.vectors import as_vector


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, resolved and checked."""

    robot: Robot
    plant: Plant
    controller: Controller
    reference: Reference
    q0: np.ndarray
    v0: np.ndarray
    settings: SimulationSettings
    max_error_after: float
    config: dict[str, Any]      # the fully resolved config, for config.yaml
    warnings: tuple[str, ...] = ()   # found while checking; they become the run's warnings
    control: ControlSettings = field(default_factory=ControlSettings)   # sampled-data control
    seed: int = 0                                     # the config's seed (measurement noise)
    checked_until: float = float("inf")   # Assumptions 2-3 and τ_d checked up to this time

    @property
    def controller_name(self) -> str:
        """The registry name of the controller."""
        return self.controller.name

    def simulation(self) -> Simulation:
        """The closed loop of this specification."""
        return Simulation(self.robot, self.plant, self.controller, self.reference, self.q0,
                          self.v0, self.settings, self.max_error_after, self.warnings,
                          self.control, self.seed, self.checked_until)

    def run(self, progress: Any = None) -> SimResult:
        """Simulate and return the result."""
        return self.simulation().run(progress)


def load_robot(cfg: Config, *, load_visuals: bool = True) -> Robot:
    """The robot of ``cfg.robot`` with the task of ``cfg.task``."""
    rc = cfg.robot
    locked = dict(rc.locked_joints)
    frame = rc.end_effector
    if rc.name is not None:
        known = KNOWN_ROBOTS.get(rc.name)
        if known is None:
            close = difflib.get_close_matches(rc.name, list(KNOWN_ROBOTS), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise RobotError("robot.name", f"unknown robot {rc.name!r}; {hint}known: "
                             f"{', '.join(KNOWN_ROBOTS)} (or give robot.urdf)")
        urdf = example_robot_data_dir() / known.urdf
        locked = {**dict(known.locked_joints), **locked}
        frame = frame or known.end_effector
        name = known.name
    else:
        urdf = cfg.resolve(rc.urdf or "")
        name = urdf.stem
        from udetask.robot.urdf_check import check_urdf

        check_urdf(urdf, [cfg.resolve(d) for d in rc.package_dirs])
    if frame is None:
        raise RobotError("robot.end_effector", "is required with robot.urdf; name the frame "
                         "whose position is the task output")
    read = _urdf_sha256(urdf)
    if rc.urdf_sha256 is not None and read != rc.urdf_sha256.lower():
        raise RobotError("robot.urdf_sha256", f"{urdf.name} has sha256 {read[:16]}..., not "
                         f"the {rc.urdf_sha256[:16].lower()}... this config records: the file "
                         "changed since; remove robot.urdf_sha256 to run with it as it is now")
    rc._read_sha256 = read
    base = (rc.base.position, rc.base.rpy) if rc.base is not None else None
    robot = Robot.from_urdf(urdf, frame, cfg.task.axes, cfg.task.origin,
                            package_dirs=[cfg.resolve(d) for d in rc.package_dirs],
                            locked_joints=locked, load_visuals=load_visuals, name=name,
                            damping_threshold=rc.damping_threshold, damping=rc.damping,
                            base=base)
    robot.source_sha256 = read
    return robot


def _urdf_sha256(path: Path) -> str:
    """The sha256 of the URDF's bytes (recorded with a run, checked against a config's)."""
    from udetask.data_reference import file_sha256  # (regular files only, never blocks)

    try:
        return file_sha256(path)
    except OSError as exc:
        raise RobotError("robot.urdf", f"cannot read {str(path)!r}: {exc.strerror or exc}"
                         ) from None


def _torque_limit(cfg: Config, robot: Robot) -> np.ndarray:
    """U_m of eq. (2): the config's, else the URDF's effort limits."""
    n = robot.n
    if cfg.plant.torque_limit is not None:
        return as_vector(cfg.plant.torque_limit, n, "plant.torque_limit", "one per joint")
    limit = np.asarray(robot.model.effortLimit, float).copy()
    if limit.shape != (n,) or np.any(~np.isfinite(limit)) or np.any(limit <= 0):
        raise ConfigError("plant.torque_limit", f"the URDF gives no usable effort limits "
                          f"({limit.tolist()}); set plant.torque_limit")
    return limit


GRID_BLOCK = 1 << 20
#: the half-step grid points that validation checks (Assumptions 2-3, finite τ_d): about
#: 35 min of simulated time at dt = 1e-3, a few seconds of checking; a longer run checks the
#: rest block by block as its loop tabulates it (:class:`~udetask.sim.loop.Simulation`)
VALIDATED_POINTS = 4 * GRID_BLOCK


def grid_blocks(settings: SimulationSettings):
    """The run's half-step grid (every time a stage is evaluated) in bounded blocks, its
    first :data:`VALIDATED_POINTS` points (what validation checks)."""
    total = min(2 * settings.steps + 1, VALIDATED_POINTS)
    for first in range(0, total, GRID_BLOCK):
        yield np.arange(first, min(first + GRID_BLOCK, total)) * (0.5 * settings.dt)


def validated_until(settings: SimulationSettings) -> float:
    """The last time that validation checks (inf when it checks the whole run)."""
    if 2 * settings.steps + 1 <= VALIDATED_POINTS:
        return float("inf")
    return (VALIDATED_POINTS - 1) * 0.5 * settings.dt


def _plant(cfg: Config, robot: Robot, limit: np.ndarray) -> Plant:
    n = robot.n
    disturbance = None
    if cfg.plant.disturbance is not None:
        if len(cfg.plant.disturbance) != n:
            raise ConfigError("plant.disturbance", f"has {len(cfg.plant.disturbance)} entries "
                              f"but the arm has {n} joints; give one per joint")
        disturbance = TimeFunctions(cfg.plant.disturbance, "plant.disturbance", orders=1,
                                    parameters=cfg.parameters)
        for grid in grid_blocks(cfg.simulation):
            disturbance.check_finite(grid)
    plant = _true_arm(cfg, robot, limit, disturbance)
    ac = cfg.plant.actuator
    if ac is not None:
        if cfg.simulation.dt > ac.time_constant:
            # the lag's mode -1/T_a: RK4 would still be stable up to 2.8 T_a, but not accurate
            raise ConfigError("plant.actuator.time_constant", f"{ac.time_constant:g} s is "
                              f"shorter than simulation.dt ({cfg.simulation.dt:g} s); use a "
                              "smaller dt or a slower actuator")
        rate = (None if ac.rate_limit is None else
                as_vector(ac.rate_limit, robot.n, "plant.actuator.rate_limit", "one per joint"))
        plant.actuator = Actuator(ac.time_constant, rate)
    return plant


def _true_arm(cfg: Config, robot: Robot, limit: np.ndarray,
              disturbance: TimeFunctions | None) -> Plant:
    friction = _friction(cfg, robot)
    unc = cfg.plant.uncertainty
    if cfg.plant.engine == "mujoco":
        return _mujoco_plant(cfg, robot, limit, disturbance, friction)
    if unc.type == "scaled":
        return ScaledPlant(limit, unc.inertia, unc.coriolis, unc.gravity, disturbance, friction)
    scale = unc.mass_scale
    bodies = robot.model.njoints - 1
    if isinstance(scale, list) and len(scale) != bodies:
        raise ConfigError("plant.uncertainty.mass_scale", ("needs 1 value" if bodies == 1 else
                          f"needs 1 or {bodies} values") + " (one per moving body)")
    if unc.com_shift is not None and len(unc.com_shift) != 3:
        raise ConfigError("plant.uncertainty.com_shift", "needs 3 values (x, y, z in m)")
    return InertialPlant(robot.model, limit, scale, unc.com_shift, unc.mass_spread, cfg.seed,
                         disturbance, friction)


def _mujoco_plant(cfg: Config, robot: Robot, limit: np.ndarray,
                  disturbance: TimeFunctions | None, friction: Friction | None) -> Plant:
    """The true arm in MuJoCo (:mod:`udetask.plant.mujoco`)."""
    from udetask.plant.mujoco import MujocoPlant

    unc = cfg.plant.uncertainty
    if unc.type != "inertial" or unc.com_shift is not None or unc.mass_spread:
        raise ConfigError("plant.uncertainty", "with plant.engine: mujoco give {type: inertial, "
                          "mass_scale: ...} (MuJoCo computes the true dynamics itself; scaled "
                          "terms, com_shift and mass_spread are Pinocchio plants' options)")
    n = robot.n
    mc = cfg.plant.mujoco
    scale = unc.mass_scale
    if isinstance(scale, list) and len(scale) != n:
        raise ConfigError("plant.uncertainty.mass_scale",
                          "needs 1 value" if n == 1 else f"needs 1 or {n} values")
    return MujocoPlant(robot.source, robot, limit, scale,
                       as_vector(mc.armature, n, "plant.mujoco.armature", "one per joint"),
                       as_vector(mc.damping, n, "plant.mujoco.damping", "one per joint"),
                       mc.urdf_dynamics, disturbance, friction)


def _friction(cfg: Config, robot: Robot) -> Friction | None:
    """plant.friction (plus the URDF's <dynamics damping friction> with from_urdf)."""
    fc = cfg.plant.friction
    if fc is None:
        return None
    n = robot.n
    viscous = as_vector(fc.viscous, n, "plant.friction.viscous", "one per joint")
    coulomb = as_vector(fc.coulomb, n, "plant.friction.coulomb", "one per joint")
    if fc.from_urdf:
        viscous = viscous + np.asarray(robot.model.damping, float)
        coulomb = coulomb + np.asarray(robot.model.friction, float)
    return Friction(viscous, coulomb, fc.smoothing)


def _inertia_is_positive_without(robot: Robot, q: np.ndarray, body: int, size: float
                                 ) -> bool:
    """Whether M(q) is positive definite once the inertia of ``body`` (a joint index) is
    scaled down to ``size``: a copy of the model, the robot's own check."""
    import pinocchio as pin

    model = pin.Model(robot.model)
    inertia = model.inertias[body]
    scale = size / max(inertia.mass, float(np.max(np.abs(inertia.inertia))))
    model.inertias[body] = pin.Inertia(inertia.mass * scale, inertia.lever,
                                       inertia.inertia * scale)
    return inertia_is_positive(joint_inertia(model, model.createData(), q))


def _initial_state(cfg: Config, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    n, m = robot.n, robot.m
    ini = cfg.initial
    if ini.q is not None:
        q0 = robot.configuration(as_vector(ini.q, n, "initial.q", "one per joint", exact=True))
    else:
        target = as_vector(ini.position, m, "initial.position", "one per task axis",
                           exact=True)
        seed_angles = np.zeros(n) if ini.seed is None else as_vector(
            ini.seed, n, "initial.seed", "one per joint", exact=True)
        q0 = robot.inverse_kinematics(target, robot.configuration(seed_angles))
    v0 = np.zeros(n) if ini.velocity is None else as_vector(
        ini.velocity, n, "initial.velocity", "one per joint", exact=True)
    return q0, v0


def _controller(cfg: Config, name: str, robot: Robot, limit: np.ndarray, q0: np.ndarray
                ) -> Controller:
    n, m = robot.n, robot.m
    posture = None
    if n > m:
        pc = cfg.task.posture
        ref_q = robot.joint_angles(q0) if pc.q is None else as_vector(pc.q, n, "task.posture.q",
                                                                     "one per joint")
        outside = np.flatnonzero((ref_q < robot.position_lower)
                                 | (ref_q > robot.position_upper))
        if outside.size:      # (it pulls the arm out of its limits: refused as initial.q is)
            j = int(outside[0])
            raise ConfigError(f"task.posture.q[{j}]", f"puts joint {robot.model.names[j + 1]!r} "
                              f"at {ref_q[j]:.4g} {robot.joint_unit(j)}, outside its URDF "
                              f"limits [{robot.position_lower[j]:.4g}, "
                              f"{robot.position_upper[j]:.4g}]; give a target inside them")
        hold = None
        if cfg.task.orientation == "hold":
            og = cfg.task.orientation_gains
            hold = OrientationHold(robot.frame_rotation(q0), og.stiffness, og.damping)
        posture = PostureTask(pc.stiffness, pc.damping, ref_q, robot.joint_angles,
                              robot.position_lower, robot.position_upper, pc.limit_band,
                              pc.limit_avoidance, hold, robot.continuous)
    elif cfg.task.orientation == "hold":
        raise ConfigError("task.orientation", f"'hold' needs joints beyond the {m} task axes "
                          f"(the arm has {n}); use 'free'")
    field = "controller" if name == cfg.controller.name else f"compare.params.{name}"
    setup = ControlSetup(n, m, limit, posture, field, robot)
    return get_controller(name)(setup, cfg.params_for(name))


@dataclass(frozen=True)
class _Checked:
    robot: Robot
    reference: Reference
    limit: np.ndarray
    plant: Plant
    q0: np.ndarray
    v0: np.ndarray
    warnings: tuple[str, ...]


#: a desired output closer to a bound than this share of the box width is warned about
NEAR_BOUND = 0.01


def _near_bound(reference: Reference, grid: np.ndarray, closest: list) -> None:
    """Track the time, axis and distance where y_d comes closest to a bound, relative to
    the box width (the NSDF's gain grows without bound at the bound)."""
    tab = reference.table(grid).values
    yd, lower, upper = tab[:, 0], tab[:, 3], tab[:, 6]
    width = lower + upper
    for side, dist in (("lower", yd + lower), ("upper", upper - yd)):
        share = dist / width
        k, i = np.unravel_index(np.argmin(share), share.shape)
        if share[k, i] < closest[0]:
            closest[:] = [float(share[k, i]), float(grid[k]), int(i), side, float(dist[k, i])]


def _reference(cfg: Config, robot: Robot) -> tuple[Reference, list[str]]:
    """The reference of ``cfg.reference``: expressions of t, or data read and interpolated
    (:mod:`udetask.data_reference`), whose span is checked against the run's (the warnings of
    ``extrapolate: hold`` returned)."""
    from udetask.data_reference import data_functions

    m = robot.m
    ref_cfg = cfg.reference
    if isinstance(ref_cfg.desired, list) and len(ref_cfg.desired) != m:
        raise ConfigError("reference.desired", f"has {len(ref_cfg.desired)} entries but "
                          f"task.axes has {m}; give one per task axis")
    parts: dict[str, Any] = {name: getattr(ref_cfg, name) for name in ("desired", "lower",
                                                                          "upper")}
    warnings = []
    run_end = cfg.simulation.steps * cfg.simulation.dt
    for name, part in ref_cfg.data_parts().items():
        functions = data_functions(part, f"reference.{name}", cfg.resolve, robot.axis_names)
        part._read_sha256 = functions.sha256     # config.yaml records the data the run read
        warning = functions.check_span(run_end)
        if warning:
            warnings.append(warning)
        parts[name] = functions
    return Reference(parts["desired"], parts["lower"], parts["upper"],
                     parameters=cfg.parameters), warnings


class Parts:
    """What a campaign worker resolves once and reuses for every run that does not change it
    (the robot, and the reference with its checks of Assumptions 2-3 over the run's grid):
    each kept under the exact text of everything it is made of (its config sections as JSON,
    the config's folder, and the size and modification time of every file it reads), so a
    sample that changes any of it resolves it again.  At most :attr:`KEEP` of each kind."""

    KEEP = 8

    def __init__(self) -> None:
        self._robots: dict[str, Robot] = {}
        self._references: dict[str, tuple[Reference, list[str], list, dict[str, Any]]] = {}

    @staticmethod
    def _key(*parts: Any) -> str:
        import json

        return json.dumps(parts, sort_keys=True, default=str)

    @staticmethod
    def _stat(path: Any) -> list[int]:
        import os

        try:
            st = os.stat(path)
        except OSError:
            return [-1, -1]
        return [st.st_size, st.st_mtime_ns]

    def _keep(self, table: dict, key: str, value: Any) -> Any:
        if len(table) >= self.KEEP:
            table.pop(next(iter(table)))
        table[key] = value
        return value

    def robot(self, cfg: Config, load_visuals: bool) -> tuple[Robot, str]:
        """:func:`load_robot` of ``cfg`` and the text it is kept under, reused while its robot
        and task are the same."""
        rc = cfg.robot
        files = [] if rc.urdf is None else [self._stat(cfg.resolve(rc.urdf))]
        key = self._key(rc.model_dump(mode="json"), list(cfg.task.axes),
                        cfg.task.origin, str(cfg.base_dir), load_visuals, files)
        robot = self._robots.get(key)
        if robot is None:
            robot = self._keep(self._robots, key, load_robot(cfg, load_visuals=load_visuals))
        rc._read_sha256 = robot.source_sha256       # config.yaml records the model read
        return robot, key

    def reference(self, cfg: Config, robot: Robot, robot_key: str
                  ) -> tuple[Reference, list[str], list]:
        """The checked reference of ``cfg`` on ``robot`` (:func:`_reference` and the checks of
        Assumptions 2-3), reused while the reference, parameters and time grid are the same."""
        import json
        import re

        files = [self._stat(cfg.resolve(part.file)) for part in
                 cfg.reference.data_parts().values() if getattr(part, "file", None)]
        section = cfg.reference.model_dump(mode="json")
        # the parameters the reference can read: every one whose name appears in its text (a
        # campaign varying a disturbance amplitude keeps the reference)
        text = json.dumps(section, sort_keys=True, default=str, ensure_ascii=False)
        words = set(re.findall(r"\w+", text))             # (Unicode names too: α)
        used = {k: v for k, v in (cfg.parameters or {}).items() if k in words}
        key = self._key(section, used, cfg.simulation.model_dump(mode="json"),
                        str(cfg.base_dir), robot_key, files)
        held = self._references.get(key)
        if held is None:
            reference, warnings = _reference(cfg, robot)
            closest = _check_assumptions(cfg, reference, robot)
            read = {name: part._read_sha256 for name, part in cfg.reference.data_parts().items()
                    if hasattr(part, "_read_sha256")}
            held = self._keep(self._references, key, (reference, warnings, closest, read))
        reference, warnings, closest, read = held
        for name, part in cfg.reference.data_parts().items():   # what config.yaml records
            if name in read:
                part._read_sha256 = read[name]
        return reference, list(warnings), list(closest)


def _check_assumptions(cfg: Config, reference: Reference, robot: Robot) -> list:
    """Assumptions 2-3 over the run's time grid (bounded blocks); the closest approach of
    y_d to a bound (:func:`_near_bound`)."""
    closest: list = [np.inf]
    for grid in grid_blocks(cfg.simulation):
        reference.check_assumptions(grid, robot.axis_names)
        _near_bound(reference, grid, closest)
    return closest


def _check(cfg: Config, load_visuals: bool, parts: Parts | None = None) -> _Checked:
    """Everything of a run but its controller, checked (the expensive part: the whole time
    grid is checked for Assumptions 2-3, in bounded blocks); with ``parts``, what it already
    holds is reused."""
    if parts is None:
        robot = load_robot(cfg, load_visuals=load_visuals)
        reference, data_warnings = _reference(cfg, robot)
        closest = _check_assumptions(cfg, reference, robot)
    else:
        robot, robot_key = parts.robot(cfg, load_visuals)
        reference, data_warnings, closest = parts.reference(cfg, robot, robot_key)
    m = robot.m
    settings = cfg.simulation
    limit = _torque_limit(cfg, robot)
    plant = _plant(cfg, robot, limit)
    q0, v0 = _initial_state(cfg, robot)
    warnings = [*robot.notes, *data_warnings]
    checked = validated_until(settings)
    if np.isfinite(checked):
        warnings.append(f"reference: Assumptions 2-3 were checked before the run up to "
                        f"t={checked:.6g} s of {settings.duration:.6g} s; the run checks the "
                        "rest as it goes and stops 'infeasible' where one fails")
    if closest[0] < NEAR_BOUND:
        share, t, i, side, dist = closest
        warnings.append(f"reference.desired[{i}]: y_d comes within {dist * 1000:.3g} mm of its "
                        f"{side} bound on axis {robot.axis_names[i]} at t={t:.4g} "
                        f"({100 * share:.2g} % of the box; the NSDF's gain grows without "
                        "bound there: widen the box or move the path)")
    sigma = robot.min_singular_value(q0)
    if sigma < max(settings.singular_threshold, 1e-6) * 10:
        raise InfeasibleStartError("initial", f"the start is at a singular configuration "
                                   f"(sigma_min(J) = {sigma:.2e}); choose another initial.q "
                                   "or initial.seed (Assumption 1)")
    if not robot.inertia_is_positive(q0):
        sizes = np.array([max(body.mass, float(np.max(np.abs(body.inertia))))
                          for body in list(robot.model.inertias)[1:]])
        smallest = float(np.min(sizes[sizes > 0])) if np.any(sizes > 0) else 0.0
        big = int(np.argmax(sizes))
        if smallest > 0 and sizes[big] > 1e8 * smallest and \
                _inertia_is_positive_without(robot, q0, big + 1,
                                             float(np.median(np.delete(sizes, big)))):
            # M is positive once that body is as heavy as the others: its size swamps M's
            # rounding (not a missing inertia, nor coaxial joints)
            raise InfeasibleStartError("initial", f"the joint-space inertia M is too ill-"
                                       f"conditioned at the start: the body moved by joint "
                                       f"{robot.model.names[big + 1]!r} has a mass or inertia of "
                                       f"{sizes[big]:.3g}, {sizes[big] / smallest:.2g} times the "
                                       "lightest body's; check the URDF's <inertial> values and "
                                       "their units")
        raise InfeasibleStartError("initial", "the joint-space inertia M is singular at the "
                                   "start (a joint whose links' mass lies on its axis, with no "
                                   "inertia about it); give the links their URDF <inertia>, "
                                   "or choose another initial.q or initial.seed")
    y0 = robot.task_position(q0)
    r0 = reference.at(0.0)
    for i in range(m):
        if not (-r0.lower[i] < y0[i] < r0.upper[i]):
            raise InfeasibleStartError(
                f"initial.position[{i}]" if cfg.initial.position is not None else "initial.q",
                f"the initial output y_{i + 1} ({robot.axis_names[i]}) = {y0[i]:.4g} is outside "
                f"its constraint box [{-r0.lower[i]:.4g}, {r0.upper[i]:.4g}] at t=0")
    angles = robot.joint_angles(q0)
    outside = np.flatnonzero((angles < robot.position_lower) | (angles > robot.position_upper))
    if outside.size:
        j = int(outside[0])
        raise InfeasibleStartError(
            "initial.q" if cfg.initial.q is not None else "initial.seed",
            f"the start puts joint {robot.model.names[j + 1]!r} at {angles[j]:.4g} "
            f"{robot.joint_unit(j)}, outside its URDF limits [{robot.position_lower[j]:.4g}, "
            f"{robot.position_upper[j]:.4g}]")
    fast = np.flatnonzero((np.abs(v0) > robot.velocity_limit)
                          | (np.abs(v0) > settings.max_velocity))
    if fast.size:
        j = int(fast[0])
        bound, what = ((robot.velocity_limit[j], "its URDF velocity limit")
                       if abs(v0[j]) > robot.velocity_limit[j] else
                       (settings.max_velocity, "simulation.max_velocity (divergence)"))
        unit = robot.joint_unit(j, velocity=True)
        raise InfeasibleStartError(
            "initial.velocity", f"the start moves joint {robot.model.names[j + 1]!r} at "
            f"{v0[j]:.4g} {unit}, beyond {what} {bound:.4g} {unit}")
    return _Checked(robot, reference, limit, plant, q0, v0, tuple(warnings))


def resolve(cfg: Config, controller: str | None = None, *, load_visuals: bool = False,
            parts: Parts | None = None) -> RunSpec:
    """Check everything for one run of ``controller`` (default ``cfg.controller.name``);
    ``parts``: what a campaign worker reuses across runs (:class:`Parts`)."""
    return resolve_many(cfg, [controller or cfg.controller.name],
                        load_visuals=load_visuals, parts=parts)[0]


def resolve_many(cfg: Config, controllers: list[str], *, load_visuals: bool = False,
                 parts: Parts | None = None) -> list[RunSpec]:
    """One :class:`RunSpec` per controller, on exactly the same checked robot, plant,
    reference and start (the checks are made once)."""
    c = _check(cfg, load_visuals, parts)
    return [_resolve_controller(cfg, name, c) for name in controllers]


def resolve_each(cfg: Config, controllers: list[str], *, load_visuals: bool = False
                 ) -> dict[str, RunSpec | ConfigError]:
    """:func:`resolve_many` that does not stop at one controller's problem: each controller
    maps to its :class:`RunSpec` or to the :class:`ConfigError` that refuses it (its gains'
    lengths, the step size with it, ...).  A problem of what the controllers share (robot,
    plant, reference, start) is raised, as by :func:`resolve_many`."""
    c = _check(cfg, load_visuals)
    outcome: dict[str, RunSpec | ConfigError] = {}
    for name in controllers:
        try:
            outcome[name] = _resolve_controller(cfg, name, c)
        except ConfigError as exc:
            outcome[name] = exc
    return outcome


def _resolve_controller(cfg: Config, name: str, c: _Checked) -> RunSpec:
    """The run of controller ``name`` on the checked shared parts ``c``."""
    ctrl = _controller(cfg, name, c.robot, c.limit, c.q0)
    spec = RunSpec(c.robot, c.plant, ctrl, c.reference, c.q0, c.v0, cfg.simulation,
                   cfg.metrics.max_error_after, cfg.dump_for(name), c.warnings,
                   cfg.control, cfg.seed, validated_until(cfg.simulation))
    _check_step(cfg, name, c, ctrl, spec)
    return spec


def _plant_damping_step(cfg: Config, c: _Checked) -> tuple[str, float] | None:
    """What of the true arm's own damping could make the step too long, and the largest
    stable RK4 step under it alone: the modes of M⁻¹ D at the start, D per joint the viscous
    friction plus the Coulomb term's steepest slope f_c / v_s (plant.friction) and MuJoCo's
    joint damping (plant.mujoco.damping); None without any."""
    n = c.robot.n
    friction = getattr(c.plant, "friction", None)
    damping = np.zeros(n)
    names = []
    if friction is not None:
        damping += np.asarray(friction.viscous, float) + \
            np.asarray(friction.coulomb, float) / np.asarray(friction.smoothing, float)
        names.append("plant.friction (its viscous term and its Coulomb smoothing)")
    if cfg.plant.engine == "mujoco" and np.any(np.asarray(cfg.plant.mujoco.damping) > 0):
        damping += as_vector(cfg.plant.mujoco.damping, n, "plant.mujoco.damping",
                             "one per joint")
        names.append("plant.mujoco.damping")
    if not np.any(damping > 0):
        return None
    try:
        values = np.linalg.eigvals(np.linalg.solve(c.robot.joint_inertia(c.q0),
                                                   np.diag(damping)))
    except np.linalg.LinAlgError:
        return None
    values = -values[np.isfinite(values) & (values.real > 0)]
    if values.size == 0:
        return None
    return " or ".join(names), float(np.min(max_stable_steps(values)))


def _check_step(cfg: Config, name: str, c: _Checked, ctrl: Controller, spec: RunSpec
                ) -> None:
    """Refuse a ``simulation.dt`` beyond RK4's stability limit for the fastest closed-loop
    mode at the start (:mod:`udetask.sim.stability`), linearising the compiled loop's own
    derivative."""
    dt = cfg.simulation.dt
    if not cfg.simulation.check_step or cfg.control.sampled:
        # with sampled control the controller is not part of the ODE RK4 integrates: the
        # plant under a held torque is, and the accuracy monitor watches it
        return
    from udetask.sim.compiled import derivative_function

    try:
        derivative = derivative_function(spec.simulation())
    except np.linalg.LinAlgError as exc:      # M or J M⁻¹ Jᵀ singular at the start
        raise InfeasibleStartError("initial", f"the closed loop cannot start here: {exc}; "
                                   "choose another initial.q or initial.seed, or check the "
                                   "URDF's joints and inertias") from None
    mode = fastest_mode(c.robot, c.plant, ctrl, c.reference, c.q0, c.v0, derivative)
    if mode is None or dt <= mode.max_stable_dt:
        return
    lam = mode.eigenvalue
    plant_damping = _plant_damping_step(cfg, c)
    if plant_damping is not None and plant_damping[1] < 1.5 * mode.max_stable_dt:
        hint = plant_damping[0]         # the arm's own damping alone is about as fast
    elif "actuator" in mode.dominant_state:
        hint = "plant.actuator.time_constant"
    elif "velocity" in mode.dominant_state and c.robot.n > c.robot.m:
        hint = "task.posture (its damping and stiffness)"
    else:
        hint = f"the gains of {name}"
    raise ConfigError("simulation.dt", f"{dt:g} s is beyond RK4's stability limit with "
                      f"{name}: the fastest closed-loop mode at the start (λ = {lam.real:.4g}"
                      f"{lam.imag:+.4g}j 1/s, mostly the {mode.dominant_state}) needs dt <= "
                      f"{mode.max_stable_dt:.3g} s; use a smaller simulation.dt or soften "
                      f"{hint}")
