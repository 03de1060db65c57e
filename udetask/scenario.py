"""From a validated :class:`Config` to the objects of one closed loop, checked before the run.

Start-up checks (each a one-line error naming the field): the robot and frame exist; vector
lengths match the joints and task axes; Assumptions 2-3 hold on the whole time grid (F_i1,
F_i2 > 0, -F_i1 < y_d < F_i2); the initial output is strictly inside the box; J is not
singular at the start (Assumption 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from udetask.config import Config, as_vector, format_validation_error
from udetask.controllers.base import Controller, ControlSetup, PostureTask, get_controller
from udetask.errors import ConfigError, ControllerError, InfeasibleStartError, RobotError
from udetask.plant import InertialPlant, Plant, ScaledPlant
from udetask.references import Reference, TimeFunctions
from udetask.results import SimResult
from udetask.robot import KNOWN_ROBOTS, Robot, example_robot_data_dir
from udetask.sim import Simulation, SimulationOptions


@dataclass
class Scenario:
    """Everything one run needs."""

    config: Config
    robot: Robot
    plant: Plant
    controller: Controller
    reference: Reference
    disturbance: TimeFunctions | None
    q0: np.ndarray
    v0: np.ndarray
    options: SimulationOptions

    def simulation(self) -> Simulation:
        """The :class:`Simulation` of this scenario."""
        return Simulation(self.robot, self.plant, self.controller, self.reference, self.q0,
                          self.v0, self.options, self.disturbance)

    def run(self, progress: Any = None) -> SimResult:
        """Simulate and return the result (its metrics use ``metrics.max_error_after``)."""
        result = self.simulation().run(progress)
        result.max_error_after = self.config.metrics.max_error_after
        return result


def load_robot(cfg: Config, *, load_visuals: bool = True) -> Robot:
    """The robot of ``cfg.robot`` with the task of ``cfg.task``."""
    rc = cfg.robot
    locked = dict(rc.locked_joints)
    frame = rc.end_effector
    if rc.name is not None:
        known = KNOWN_ROBOTS.get(rc.name)
        if known is None:
            import difflib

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
        from udetask.urdf_check import check_urdf

        check_urdf(urdf, [cfg.resolve(d) for d in rc.package_dirs])
    if frame is None:
        raise RobotError("robot.end_effector", "is required with robot.urdf; name the frame "
                         "whose position is the task output")
    return Robot.from_urdf(urdf, frame, cfg.task.axes, cfg.task.origin,
                           package_dirs=[cfg.resolve(d) for d in rc.package_dirs],
                           locked_joints=locked, load_visuals=load_visuals, name=name,
                           damping_threshold=rc.damping_threshold, damping=rc.damping)


def controller_params(cfg: Config, name: str) -> dict[str, Any]:
    """Parameters of controller ``name``: the ``controller`` section when it names this
    controller, else ``compare.params[name]``, else the controller's defaults (Table II)."""
    if cfg.controller.name == name:
        return dict(cfg.controller.model_extra or {})
    return dict(cfg.compare.params.get(name, {}))


def make_controller(name: str, params: dict[str, Any], setup: ControlSetup,
                    field: str = "controller") -> Controller:
    """Instantiate a registered controller with validated parameters."""
    cls = get_controller(name)
    try:
        p = cls.Params.model_validate(params)
    except ValidationError as exc:
        err = format_validation_error(exc, cls.Params)
        raise ControllerError(f"{field}.{err.field}", str(err).split(": ", 1)[-1]) from None
    return cls(setup, p)


def build_scenario(cfg: Config, controller: str | None = None, *, load_visuals: bool = False
                   ) -> Scenario:
    """Build and check everything for one run of ``controller`` (default ``cfg.controller``)."""
    robot = load_robot(cfg, load_visuals=load_visuals)
    n, m = robot.n, robot.m
    ref_cfg = cfg.reference
    if len(ref_cfg.desired) != m:
        raise ConfigError("reference.desired", f"has {len(ref_cfg.desired)} entries but "
                          f"task.axes has {m}; give one per task axis")
    reference = Reference(ref_cfg.desired, ref_cfg.lower, ref_cfg.upper)

    # saturation limits U_m, eq. (2)
    if cfg.plant.torque_limit is not None:
        limit = as_vector(cfg.plant.torque_limit, n, "plant.torque_limit", "one per joint")
    else:
        limit = np.asarray(robot.model.effortLimit, float).copy()
        if limit.shape != (n,) or np.any(~np.isfinite(limit)) or np.any(limit <= 0):
            raise ConfigError("plant.torque_limit", f"the URDF gives no usable effort limits "
                              f"({limit.tolist()}); set plant.torque_limit")

    disturbance = None
    if cfg.plant.disturbance is not None:
        if len(cfg.plant.disturbance) != n:
            raise ConfigError("plant.disturbance", f"has {len(cfg.plant.disturbance)} entries "
                              f"but the arm has {n} joints; give one per joint")
        disturbance = TimeFunctions(cfg.plant.disturbance, "plant.disturbance", orders=1)

    unc = cfg.plant.uncertainty
    if unc.type == "scaled":
        plant: Plant = ScaledPlant(limit, unc.inertia, unc.coriolis, unc.gravity)
    else:
        scale = unc.mass_scale
        if isinstance(scale, list) and len(scale) != robot.model.njoints - 1:
            raise ConfigError("plant.uncertainty.mass_scale", f"needs 1 or "
                              f"{robot.model.njoints - 1} values (one per moving body)")
        if unc.com_shift is not None and len(unc.com_shift) != 3:
            raise ConfigError("plant.uncertainty.com_shift", "needs 3 values (x, y, z in m)")
        plant = InertialPlant(robot.model, limit, scale, unc.com_shift, unc.mass_spread,
                              cfg.seed)

    # initial state
    ini = cfg.initial
    if ini.q is not None:
        q0 = robot.configuration(as_vector(ini.q, n, "initial.q", "one per joint"))
    else:
        target = as_vector(ini.position, m, "initial.position", "one per task axis")
        seed_angles = np.zeros(n) if ini.seed is None else as_vector(ini.seed, n, "initial.seed",
                                                                   "one per joint")
        q0 = robot.inverse_kinematics(target, robot.configuration(seed_angles))
    v0 = np.zeros(n) if ini.velocity is None else as_vector(ini.velocity, n, "initial.velocity",
                                                          "one per joint")

    sim = cfg.simulation
    options = SimulationOptions(sim.duration, sim.dt, sim.log_interval, sim.on_violation,
                                sim.singular_threshold, sim.max_velocity, sim.max_torque)
    grid = np.arange(2 * options.steps + 1) * (0.5 * options.dt)
    reference.check_assumptions(grid, robot.axis_names)
    if disturbance is not None:
        d = disturbance.evaluate(grid)
        if not np.all(np.isfinite(d)):
            k = int(np.argwhere(~np.isfinite(d))[0][0])
            raise ConfigError("plant.disturbance", f"is not finite at t={grid[k]:.4g}")
    sigma = robot.min_singular_value(q0)
    if sigma < max(options.singular_threshold, 1e-6) * 10:
        raise InfeasibleStartError("initial", f"the start is at a singular configuration "
                                   f"(sigma_min(J) = {sigma:.2e}); choose another initial.q "
                                   "or initial.seed (Assumption 1)")
    y0 = robot.task_position(q0)
    r0 = reference.at(0.0)
    for i in range(m):
        if not (-r0.lower[i] < y0[i] < r0.upper[i]):
            raise InfeasibleStartError(
                f"initial.position[{i}]" if ini.position is not None else "initial.q",
                f"the initial output y_{i + 1} ({robot.axis_names[i]}) = {y0[i]:.4g} is outside "
                f"its constraint box [{-r0.lower[i]:.4g}, {r0.upper[i]:.4g}] at t=0")

    posture = None
    if n > m:
        pc = cfg.task.posture
        ref_q = robot.joint_angles(q0) if pc.q is None else as_vector(pc.q, n, "task.posture.q",
                                                                     "one per joint")
        posture = PostureTask(pc.stiffness, pc.damping, ref_q, robot.joint_angles)
    setup = ControlSetup(n, m, limit, posture)
    name = controller or cfg.controller.name
    ctrl = make_controller(name, controller_params(cfg, name), setup)
    return Scenario(cfg, robot, plant, ctrl, reference, disturbance, q0, v0, options)
