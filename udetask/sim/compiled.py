"""A run in the compiled closed loop (``udetask._engine``, :mod:`udetask.engine`): udetask's
one loop.

The engine (``src/engine``) holds the task-space terms, the built-in control laws (UDE,
adaptive NN, IDCSMC, with the null-space posture and orientation hold), the plants (scaled,
inertial, MuJoCo through its C API) with friction and actuator dynamics, saturation,
continuous and sampled-data control, the step checks, the joint-limit counts, the accuracy
monitor and the log rows.  A controller or plant without a compiled counterpart (a plugin, a
subclass that changes the law) runs inside this loop through a bridge
(:mod:`udetask.sim.plugins`).  Python fills the
engine's typed structs (``LawLayout``, ``UDEParams``, ``Posture``, ``PlantParams``,
``Settings``: src/engine/seam.hpp), hands it the robot's own ``pinocchio.Model``, tabulates the
reference, τ_d and the measurement noise (one block of
:data:`~udetask.sim.settings.TABLE_BLOCK_STEPS` steps at a time, plus the quarter steps of the
accuracy checks), calls the engine once per block, and composes the result with the recorder
and the words of :mod:`udetask.sim.stops`.

The numpy loop the engine replaced lives in ``tests/oracles`` as the readable reference of the
maths; tests pin the two to each other function by function (``tests/test_oracles.py``) and
over whole runs (``tests/test_sim_compiled.py``).
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

import udetask.sim.settings as settings_module
from udetask.controllers.base import BarrierBroken, law_layout
from udetask.engine import core, typed
from udetask.errors import ConfigError, ContractError
from udetask.interrupts import as_flag, interrupted
from udetask.plant.base import plant_params as plant_params_of
from udetask.references import ReferenceSample
from udetask.results.result import SimResult
from udetask.sim.plugins import (
    STOP_FAILED,
    STOP_INTERRUPTED,
    LawBridge,
    PlantBridge,
    failure_words,
)
from udetask.sim.recorder import Recorder
from udetask.sim.sampled import Measurement
from udetask.sim.stops import (
    NON_FINITE,
    TOO_FAST,
    TOO_MUCH_TORQUE,
    damped_warning,
    divergence_reason,
    inaccurate_reason,
    interrupted_reason,
    joint_limit_message,
    outside_box_message,
    singular_matrix_reason,
    singular_reason,
)

_ON_JOINT_LIMIT = {"ignore": 0, "warn": 1, "stop": 2}
#: what the engine's singular task-space inertia says (the run's reason)
NOT_POSITIVE_DEFINITE = ("the task-space inertia J M⁻¹ Jᵀ is not positive definite (singular "
                         "Jacobian)")

#: what a controller class may change of a built-in one and still run its compiled law
_LAW_METHODS = ("compute", "initial_state", "compiled_parameters")
#: what a plant class may change of a built-in one and still run its compiled plant
_PLANT_METHODS = ("respond", "external", "compiled_parameters")


def compiled_law(controller: Any) -> str | None:
    """The engine's law for ``controller``: the compiled law of the class that declares it, if
    no class below changes how the law is computed (a subclass of a built-in that overrides
    nothing runs the built-in law); None for a Python law, which runs through a bridge
    (:mod:`udetask.sim.plugins`)."""
    return _compiled(controller, "compiled_law", _LAW_METHODS)


def _compiled(obj: Any, attribute: str, methods: tuple[str, ...]) -> str | None:
    """The ``attribute`` (a compiled counterpart's name) of the class of ``obj`` that declares
    it, if no class below it overrides one of ``methods``; else None."""
    for base in type(obj).__mro__:
        name = base.__dict__.get(attribute)
        if name is not None:
            changed = any(getattr(type(obj), m) is not getattr(base, m) for m in methods)
            return None if changed else name
        if any(m in base.__dict__ for m in methods):
            return None
    return None


def compiled_plant(plant: Any) -> str | None:
    """The engine's plant for ``plant`` ("scaled", "inertial", "mujoco"; a subclass that
    overrides nothing runs it too), or None for a Python plant (a user's), which runs through
    a bridge."""
    return _compiled(plant, "compiled_plant", _PLANT_METHODS)


def check_loop_parts(robot: Any, plant: Any, controller: Any) -> None:
    """Refuse, as a :class:`ContractError`, a part that changes what the compiled loop
    computes itself (the actuators' composition, the robot's terms, the posture's angles)."""
    from udetask.robot.model import Robot

    for method in ("respond_with", "actuator_state"):
        if method in {name for cls in type(plant).__mro__ for name in cls.__dict__}:
            raise ContractError(f"the plant class {type(plant).__name__} defines {method}, "
                                "which the compiled loop computes itself: override respond "
                                "instead")
    if type(robot).evaluate is not Robot.evaluate:
        raise ContractError(f"the robot class {type(robot).__name__} changes Robot.evaluate, "
                            "which the compiled loop computes itself")
    posture = controller.setup.posture
    if posture is not None and posture.angles != robot.joint_angles:
        raise ContractError("the posture task measures joint angles with its own function; "
                            "the compiled loop measures them on the robot's model")


class Bridged(NamedTuple):
    """The engine's loop and the bridges of its Python law and plant (None where compiled)."""

    loop: Any
    law: LawBridge | None
    plant: PlantBridge | None = None

    @property
    def plugin_message(self) -> str:
        """What the Python law or plant said when it stopped the run."""
        return " ".join(b.stop_message for b in (self.law, self.plant)
                        if b is not None and b.stop_message)


def initial_state(sim: Any, loop: Any, law: LawBridge | None) -> np.ndarray:
    """z(0): the compiled law's, or the Python law's own :meth:`Controller.initial_state`."""
    try:
        if law is None:
            return np.asarray(loop.initial_state(sim.q0, sim.v0), float)
        terms = sim.robot.evaluate(sim.q0, sim.v0)
        row0 = sim.reference.table(np.array([0.0])).values[0]
        try:
            z0 = np.asarray(sim.controller.initial_state(terms, ReferenceSample(row0)), float)
        except (BarrierBroken, np.linalg.LinAlgError, KeyboardInterrupt):
            raise
        except Exception as exc:   # the plugin's own bug: one line naming it, not udetask's
            raise ContractError(failure_words(f"controller {sim.controller.name!r}: "
                                              "initial_state", exc)) from exc
    except ValueError as exc:     # a barrier crossed at the start (a singular matrix is a
        raise np.linalg.LinAlgError(str(exc)) from None     # LinAlgError already)
    size = sim.controller.state_layout.size
    if z0.shape != (size,):
        raise ContractError(f"controller {sim.controller.name!r}: initial_state returned shape "
                            f"{z0.shape}; its state_blocks say ({size},)")
    return z0


def law_arguments(robot: Any, ctrl: Any, in_run: bool = False
                  ) -> tuple[Any, Any, Any, LawBridge | None]:
    """The engine's arguments for the control law of ``ctrl`` on ``robot``: (the compiled
    law's typed parameters, or None for a Python law; its ``LawLayout``; the ``Posture``, or
    None: none, or a Python law, which computes its own posture term; the bridge of a Python
    law or None, ``in_run`` for a simulated run: :mod:`udetask.sim.plugins`).  Shared by the
    closed loop and :mod:`udetask.controller`."""
    law_plugin = None
    if compiled_law(ctrl) is None:
        params = None
        law_plugin = LawBridge(ctrl, robot.n, robot.m, robot.model.nq)
        law_plugin.in_run = in_run
    else:
        params = ctrl.compiled_parameters()
    posture = ctrl.setup.posture
    posture_params = (posture.compiled_parameters()
                      if posture is not None and robot.n > robot.m and law_plugin is None
                      else None)
    return params, law_layout(ctrl), posture_params, law_plugin


def loop_settings(sim: Any) -> Any:
    """The engine's ``Settings`` of a run."""
    opt, ctrl, control = sim.settings, sim.controller, sim.control
    fields: dict[str, Any] = dict(
        dt=opt.dt, max_velocity=opt.max_velocity, max_torque=opt.max_torque,
        singular_threshold=opt.singular_threshold, accuracy_tolerance=opt.accuracy_tolerance,
        steps=opt.steps, log_stride=opt.log_stride, check_every=opt.accuracy_check_every,
        strict=bool(ctrl.needs_feasible_output or opt.on_violation == "stop"),
        on_joint_limit=_ON_JOINT_LIMIT[opt.on_joint_limit])
    if control.sampled:
        period, delay = control.steps(opt.dt)
        fields.update(sampled=True, period=period, delay=delay,
                      noise_q=control.noise.q > 0, noise_dq=control.noise.dq > 0,
                      quantization=float(control.quantization or 0.0))
    return typed("Settings", **fields)


def build_loop(sim: Any, settings: Any = None) -> Bridged:
    """The engine's ClosedLoop for a :class:`~udetask.sim.loop.Simulation`, with the bridges
    of its Python plugins (:mod:`udetask.sim.plugins`); ``settings``: other engine
    ``Settings`` than the run's (:func:`loop_settings`; the benchmarks' baselines)."""
    robot, plant, ctrl = sim.robot, sim.plant, sim.controller
    check_loop_parts(robot, plant, ctrl)
    law_params, layout, posture, law_plugin = law_arguments(robot, ctrl, in_run=True)
    plant_params, plant_model = plant_params_of(plant, robot.n, compiled_plant(plant))
    kinds = core().PlantKind
    plant_plugin = (PlantBridge(plant, robot.n, robot.m, robot.model.nq)
                    if plant_params.kind == kinds.PYTHON else None)
    # a MuJoCo plant's mjModel and mjData belong to the plant object: the loop keeps it alive
    owner = plant.engine_owner() if plant_params.kind == kinds.MUJOCO else plant_plugin
    loop = core().ClosedLoop(
        robot.arm, law_params, layout, posture, plant_params, plant_model,
        loop_settings(sim) if settings is None else settings,
        np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float),
        np.asarray(robot.velocity_limit, float), law_plugin, owner)
    return Bridged(loop, law_plugin, plant_plugin)


def derivative_function(sim: Any) -> tuple[np.ndarray, np.ndarray, Callable[..., Any]]:
    """(z0, τ_a0, f) with f(q, q̇, z, τ_a, reference row, τ_d) = (q̈, ż, τ̇_a) of the compiled
    continuous closed loop (for the step-size check of :mod:`udetask.sim.stability`; τ_a
    empty without actuator dynamics)."""
    bridged = build_loop(sim)
    loop, law = bridged.loop, bridged.law
    bridges = [b for b in (bridged.law, bridged.plant) if b is not None]
    row0 = np.ascontiguousarray(sim.reference.table(np.array([0.0])).values[0])
    z0 = initial_state(sim, loop, law)

    def plugin_failed() -> None:
        """A plugin's failure in a call of the check is the plugin's, not "no derivative
        here": a Ctrl-C is one (KeyboardInterrupt), an exception is a ContractError in its
        words (the check was never skipped silently because a plugin raised)."""
        for bridge in bridges:
            if bridge.last_stop == STOP_INTERRUPTED:
                raise KeyboardInterrupt
            if bridge.last_stop == STOP_FAILED:
                raise ContractError(f"{bridge.stop_message} (in the step-size check at the "
                                    "start)")

    def answered(call: Callable[[], Any]) -> Any:
        for bridge in bridges:
            bridge.last_stop = 0
        try:
            return call()
        except (ValueError, np.linalg.LinAlgError):
            plugin_failed()
            raise

    try:
        p0 = np.asarray(answered(lambda: loop.initial_actuator(sim.q0, sim.v0, z0, row0)), float)
    except ValueError as exc:
        raise np.linalg.LinAlgError(str(exc)) from None

    def f(q: np.ndarray, v: np.ndarray, z: np.ndarray, p: np.ndarray, row: np.ndarray,
          tau_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        try:
            a, zdot, rate = answered(lambda: loop.derivative(
                q, v, np.ascontiguousarray(z), np.ascontiguousarray(p),
                np.ascontiguousarray(row), np.ascontiguousarray(tau_d)))
        except (ValueError, np.linalg.LinAlgError):   # a barrier crossed, or singular:
            # no derivative there
            return (np.full(sim.robot.n, np.nan), np.full(z.size, np.nan),
                    np.full(p.size, np.nan))
        return np.asarray(a), np.asarray(zdot), np.asarray(rate)

    return z0, p0, f


def run_compiled(sim: Any, progress: Callable[[float], None] | None = None) -> SimResult:
    """:meth:`Simulation.run` in the engine: the same result, never raises for a failed run."""
    wall0 = _time.perf_counter()
    robot, plant, ctrl, opt = sim.robot, sim.plant, sim.controller, sim.settings
    h, half, steps, every = opt.dt, 0.5 * opt.dt, opt.steps, opt.accuracy_check_every
    block = settings_module.TABLE_BLOCK_STEPS  # steps per call (and per tabulated block)
    bridged = build_loop(sim)
    loop = bridged.loop
    rec = Recorder(steps // opt.log_stride + 2, robot, ctrl, plant, opt, sim.max_error_after,
                   control=sim.control)
    if loop.width != rec.width:
        raise RuntimeError(f"engine row width {loop.width} != recorder width {rec.width}")
    for i, text in enumerate(sim.warnings):
        rec.warn(f"spec-{i}", text)
    loop.set_state(sim.q0, sim.v0, initial_state(sim, loop, bridged.law))
    sampler = (Measurement(sim.control, h, robot, sim.seed)
               if sim.control.sampled and (sim.control.noise.q > 0 or sim.control.noise.dq > 0)
               else None)
    period = sim.control.steps(h)[0] if sim.control.sampled else 1
    no_noise = np.zeros((1, 2 * robot.n))
    status, reason, k_end = "ok", "", 0
    k = 0
    with np.errstate(all="ignore"), as_flag():
        try:
            while True:
                stop_at = k if interrupted() else -1
                last = k if stop_at >= 0 else min(k + block - 1, steps)
                grid = np.arange(2 * k, 2 * min(k + block, steps) + 1) * half
                ref_half, dist_half = sim.tabulate(grid)
                checks = [j for j in range(k - k % every + (every if k % every else 0),
                                           last + 1, every) if j < steps]
                if checks:
                    times = (grid[2 * (np.asarray(checks) - k)][:, None]
                             + np.arange(5) * (0.25 * h)).ravel()
                else:
                    times = np.zeros(1)
                ref_quarter = sim.reference.table(times).values
                dist_quarter = plant.disturbance_table(times)
                log = np.empty(((last - k) // opt.log_stride + 2, loop.width))
                # the noise of the control instants k..last, in the Python loop's order
                instants = last // period - (k - 1) // period if k else last // period + 1
                noise = no_noise if sampler is None else sampler.noise_rows(instants)
                code, info, rows, k_end, error = loop.advance(
                    k, last, k, ref_half, dist_half, ref_quarter, dist_quarter, noise, log,
                    rec.rows, stop_at)
                rec.record_rows(log[:rows])
                if code == core().Stop.CONTINUE:
                    k = last + 1
                    if progress is not None:
                        progress(k * h)
                    continue
                status, reason = _stop(code, info, sim, bridged, error)
                error = None          # (its words are in the reason: hold no traceback)
                break
        except KeyboardInterrupt:
            status, reason = "interrupted", interrupted_reason(k * h)
        except ConfigError as exc:       # a block beyond what validation checked
            status, reason = "infeasible", str(exc)
            k_end = k          # integrated up to step k, whose rows were not tabulated
    stats = loop.stats()
    _copy_stats(stats, rec, robot)
    if status == "ok" and stats.violation[0] >= 0:
        t, i, y, low, high = stats.violation
        status = "constraint_violated"
        reason = "first violation: " + outside_box_message(int(i), robot.axis_names[int(i)], y,
                                                           low, high, t)
    status, reason = rec.close_joint_limits(status, reason)
    t_end = float(min(k_end, steps) * h)
    result = rec.result(status, reason, t_end, _time.perf_counter() - wall0)
    result.engine = "compiled"
    result.law = "python" if bridged.law is not None else "compiled"
    return result


def _copy_stats(stats: Any, rec: Recorder, robot: Any) -> None:
    """The engine's exact per-step figures (its ``Stats``) and first warnings into the
    recorder."""
    rec.peak_commanded[:] = stats.peak_commanded
    rec.peak_applied[:] = stats.peak_applied
    rec.saturated_steps[:] = stats.saturated_steps
    rec.steps = int(stats.steps)
    rec.limit_worst[:] = stats.limit_worst
    rec.limit_steps[:] = stats.limit_steps
    rec.margin[:] = stats.margin
    rec.max_local_error = float(stats.max_local_error)
    rec.max_local_error_time = float(stats.max_local_error_time)
    t, sigma = stats.damped
    if t >= 0:
        rec.warn("damped", damped_warning(t, sigma, robot.damping_threshold))


def _stop(code: Any, info: list[float], sim: Any, loop: Any,
          error: BaseException | None = None) -> tuple[str, str]:
    """(status, reason) of the engine's stop (its ``Stop`` enum), in the Python loop's
    words; ``error``: a plugin's answer the engine refused (a PLUGIN_FAILED stop)."""
    Stop = core().Stop
    robot, opt = sim.robot, sim.settings
    t = info[0] if info else 0.0
    divergence = {Stop.NON_FINITE: NON_FINITE, Stop.TOO_FAST: TOO_FAST,
                  Stop.TOO_MUCH_TORQUE: TOO_MUCH_TORQUE}
    if code == Stop.FINISHED:
        return "ok", ""
    if code in divergence:
        return "diverged", divergence_reason(divergence[code], int(info[1]), info[2], t,
                                             opt.max_velocity, opt.max_torque)
    if code == Stop.SINGULAR:
        return "singular", singular_reason(info[1], opt.singular_threshold, t)
    if code == Stop.OUTSIDE_BOX:
        i = int(info[1])
        return "constraint_violated", outside_box_message(i, robot.axis_names[i], info[2],
                                                          info[3], info[4], t)
    if code == Stop.JOINT_LIMIT:
        j, position = int(info[1]), bool(info[3])
        return "joint_limit", joint_limit_message(
            robot.model.names[j + 1], position, info[2], robot.position_lower[j],
            robot.position_upper[j], robot.velocity_limit[j], t, robot.joint_unit(j))
    if code == Stop.INACCURATE:
        return "inaccurate", inaccurate_reason(t, info[1], robot.model.names[int(info[2]) + 1],
                                               opt.accuracy_tolerance)
    if code == Stop.BARRIER:
        return "constraint_violated", type(sim.controller).barrier_reason(int(info[1]), info[2],
                                                                          t)
    if code == Stop.LINALG:
        return "singular", singular_matrix_reason(t, NOT_POSITIVE_DEFINITE)
    if code == Stop.PLUGIN_BARRIER:        # the Python law's BarrierBroken, in its words
        return "constraint_violated", loop.plugin_message
    if code == Stop.PLUGIN_LINALG:
        return "singular", singular_matrix_reason(t, loop.plugin_message)
    if code == Stop.INTERRUPTED:
        return "interrupted", interrupted_reason(t)
    if code == Stop.PLUGIN_FAILED:         # a plugin's exception: the prefix is kept
        if error is not None:
            what = (f"controller {sim.controller.name!r}" if loop.law is not None
                    else f"plant {type(sim.plant).__name__}")
            return "plugin_error", failure_words(what, error, t)
        return "plugin_error", loop.plugin_message or f"a Python plugin failed at t={t:.6g}"
    return "diverged", f"the compiled engine stopped with {code} at t={t:.4g}"
