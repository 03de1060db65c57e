"""The compiled closed loop: the same RK4 loop as :mod:`udetask.sim.loop`, in C++.

``udetask._engine`` (``src/engine``, built by ``pip install`` through scikit-build-core and
linked against the ``pin`` wheel's Pinocchio) holds the task-space terms, the built-in control
laws (UDE, adaptive NN, IDCSMC, with the null-space posture and orientation hold), both plants,
saturation, the step checks, the joint-limit counts, the accuracy monitor and the log rows.
Python still tabulates the reference and τ_d (one block of
:data:`~udetask.sim.loop.TABLE_BLOCK_STEPS` steps at a time, plus the quarter
steps of the accuracy checks), calls the engine once per block, and composes the result with
the same recorder and the same words (:mod:`udetask.sim.stops`) as the Python loop.

Why both loops exist: the Python loop runs every controller, plugins included, and is the
readable reference of the maths; the compiled one makes the built-in laws 5-10x faster.  Tests
pin the two to each other (``tests/test_sim_compiled.py``).

The engine is chosen per run (``simulation.engine``: auto, compiled, python).  ``auto`` takes
it when the controller and plant classes are the built-in ones (a subclass may change the law,
so it runs in Python) and the extension imports; otherwise the Python loop runs, with one
notice on stderr when the extension is missing.  ``UDETASK_ENGINE=python`` forces Python.
"""

from __future__ import annotations

import importlib
import os
import sys
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from udetask.errors import ConfigError
from udetask.interrupts import as_flag, interrupted
from udetask.results.result import SimResult
from udetask.sim.recorder import Recorder
from udetask.sim.stops import (
    JOINT_LIMIT_HINT,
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

#: the environment variable that forces the Python loop ("python") or requires the engine
ENGINE_VARIABLE = "UDETASK_ENGINE"
ENGINES = ("auto", "compiled", "python")

# the engine's stop codes (src/engine/closed_loop.hpp)
(CONTINUE, FINISHED, E_NON_FINITE, E_TOO_FAST, E_TOO_MUCH_TORQUE, E_SINGULAR, E_OUTSIDE_BOX,
 E_JOINT_LIMIT, E_INACCURATE, E_BARRIER, E_LINALG, E_INTERRUPTED) = range(12)
_DIVERGENCE = {E_NON_FINITE: NON_FINITE, E_TOO_FAST: TOO_FAST,
               E_TOO_MUCH_TORQUE: TOO_MUCH_TORQUE}
_ON_JOINT_LIMIT = {"ignore": 0, "warn": 1, "stop": 2}
#: what the Python loop's LinAlgError says (udetask.robot.model.Robot.evaluate)
NOT_POSITIVE_DEFINITE = ("the task-space inertia J M⁻¹ Jᵀ is not positive definite (singular "
                         "Jacobian)")

_LOADED: list[tuple[Any, str]] = []
_NOTICED = [False]


def engine_module() -> tuple[Any, str]:
    """(udetask._engine, "") or (None, why it cannot be used)."""
    if not _LOADED:
        try:
            _engine = importlib.import_module("udetask._engine")
        except ImportError as exc:
            _LOADED.append((None, f"udetask._engine is not built ({exc})"))
        else:
            built = getattr(_engine, "PINOCCHIO_VERSION", "?")
            if built != pin.__version__:
                _LOADED.append((None, f"it was built for Pinocchio {built} but "
                                f"{pin.__version__} is installed; reinstall udetask"))
            else:
                _LOADED.append((_engine, ""))
    return _LOADED[0]


def requested_engine(setting: str) -> str:
    """The engine asked for by ``simulation.engine`` and ``UDETASK_ENGINE`` (which wins)."""
    env = os.environ.get(ENGINE_VARIABLE, "").strip().lower()
    if env and env not in ENGINES:
        raise ConfigError(ENGINE_VARIABLE, f"is {env!r}; set it to one of {', '.join(ENGINES)} "
                          "or unset it")
    return env or setting


def why_not_compiled(robot: Any, plant: Any, controller: Any, control: Any = None
                     ) -> str | None:
    """None when the engine reproduces this closed loop, else why it cannot."""
    from udetask.robot.model import Robot

    if control is not None and control.sampled:
        return "sampled-data control (the control section) runs in the Python loop"

    if type(controller).__dict__.get("compiled_law") is None:
        return f"controller {controller.name!r} has no compiled law (a Python plugin)"
    if getattr(plant, "actuator", None) is not None:
        return "actuator dynamics (plant.actuator) run in the Python loop"
    if type(plant).__dict__.get("compiled_plant") is None:
        return f"the plant {type(plant).__name__} has no compiled counterpart"
    if type(robot).evaluate is not Robot.evaluate:
        return f"the robot class {type(robot).__name__} changes Robot.evaluate"
    posture = controller.setup.posture
    if posture is not None and posture.angles != robot.joint_angles:
        return "the posture task measures joint angles with its own function"
    return None


def choose_engine(setting: str, robot: Any, plant: Any, controller: Any, control: Any = None
                  ) -> str:
    """"compiled" or "python" for one run (module docstring); raises :class:`ConfigError`
    when the compiled engine is required but cannot serve."""
    wanted = requested_engine(setting)
    if wanted == "python":
        return "python"
    reason = why_not_compiled(robot, plant, controller, control)
    if reason is None:
        module, missing = engine_module()
        if module is not None:
            return "compiled"
        reason = missing
        if wanted == "auto" and not _NOTICED[0]:
            _NOTICED[0] = True
            print(f"udetask: the compiled engine is not available ({reason}); runs use the "
                  "Python loop (same results, slower)", file=sys.stderr)
    if wanted == "compiled":
        raise ConfigError("simulation.engine", f"'compiled' cannot serve this run: {reason}; "
                          "use 'auto' or 'python'")
    return "python"


def _floats(value: Any) -> list[float]:
    return np.atleast_1d(np.asarray(value, dtype=float)).ravel().tolist()


def build_loop(sim: Any) -> Any:
    """The engine's ClosedLoop for a :class:`~udetask.sim.loop.Simulation`."""
    module, _ = engine_module()
    robot, plant, ctrl, opt = sim.robot, sim.plant, sim.controller, sim.settings
    states, signals = ctrl.state_layout, ctrl.signal_layout
    law = {k: _floats(v) for k, v in ctrl.compiled_parameters().items()}
    law.update(state_offsets=_floats(states.offsets), signal_offsets=_floats(signals.offsets),
               state_size=[float(states.size)], signal_size=[float(signals.size)],
               torque_limit=_floats(ctrl.setup.torque_limit))
    posture = ctrl.setup.posture
    posture_params = ({k: _floats(v) for k, v in posture.compiled_parameters().items()}
                      if posture is not None and robot.n > robot.m else {})
    kind = type(plant).__dict__["compiled_plant"]
    plant_params = {k: _floats(v) for k, v in plant.compiled_parameters().items()}
    plant_params["torque_limit"] = _floats(plant.torque_limit)
    if plant.friction is not None:
        plant_params.update(viscous=_floats(plant.friction.viscous),
                            coulomb=_floats(plant.friction.coulomb),
                            smoothing=[float(plant.friction.smoothing)])
    plant_text = plant.model.saveToString() if kind == "inertial" else ""
    settings = {"dt": opt.dt, "max_velocity": opt.max_velocity, "max_torque": opt.max_torque,
                "singular_threshold": opt.singular_threshold,
                "accuracy_tolerance": opt.accuracy_tolerance, "steps": opt.steps,
                "log_stride": opt.log_stride, "check_every": opt.accuracy_check_every,
                "strict": float(ctrl.needs_feasible_output or opt.on_violation == "stop"),
                "on_joint_limit": _ON_JOINT_LIMIT[opt.on_joint_limit]}
    return module.ClosedLoop(
        robot.model.saveToString(), int(robot.frame_id), [int(a) for a in robot.axes],
        np.asarray(robot.origin, float), robot.damping_threshold, robot.damping,
        type(ctrl).__dict__["compiled_law"], law, posture_params, kind, plant_params,
        plant_text, {k: [float(v)] for k, v in settings.items()},
        np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float),
        np.asarray(robot.velocity_limit, float))


def derivative_function(sim: Any) -> tuple[np.ndarray, Callable[..., Any]]:
    """(z0, f) with f(q, q̇, z, reference row, τ_d) = (q̈, ż) of the compiled closed loop (for
    the step-size check of :mod:`udetask.sim.stability`)."""
    loop = build_loop(sim)
    try:
        z0 = np.asarray(loop.initial_state(sim.q0, sim.v0), float)
    except ValueError as exc:
        raise np.linalg.LinAlgError(str(exc)) from None

    def f(q: np.ndarray, v: np.ndarray, z: np.ndarray, row: np.ndarray, tau_d: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
        try:
            a, zdot = loop.derivative(q, v, np.ascontiguousarray(z), np.ascontiguousarray(row),
                                      np.ascontiguousarray(tau_d))
        except ValueError:       # singular or a barrier crossed: no derivative there
            return np.full(sim.robot.n, np.nan), np.full(z.size, np.nan)
        return np.asarray(a), np.asarray(zdot)

    return z0, f


def run_compiled(sim: Any, progress: Callable[[float], None] | None = None) -> SimResult:
    """:meth:`Simulation.run` in the engine: the same result, never raises for a failed run."""
    wall0 = _time.perf_counter()
    robot, plant, ctrl, opt = sim.robot, sim.plant, sim.controller, sim.settings
    h, half, steps, every = opt.dt, 0.5 * opt.dt, opt.steps, opt.accuracy_check_every
    from udetask.sim import loop as python_loop

    block = python_loop.TABLE_BLOCK_STEPS      # steps per call (and per tabulated block)
    loop = build_loop(sim)
    rec = Recorder(steps // opt.log_stride + 2, robot, ctrl, plant, opt, sim.max_error_after,
                   control=sim.control)
    if loop.width != rec.width:
        raise RuntimeError(f"engine row width {loop.width} != recorder width {rec.width}")
    for i, text in enumerate(sim.warnings):
        rec.warn(f"spec-{i}", text)
    try:
        z0 = loop.initial_state(sim.q0, sim.v0)
    except ValueError as exc:     # the Python loop raises LinAlgError here
        raise np.linalg.LinAlgError(str(exc)) from None
    loop.set_state(sim.q0, sim.v0, np.asarray(z0, float))
    status, reason, k_end = "ok", "", 0
    k = 0
    with np.errstate(all="ignore"), as_flag():
        try:
            while True:
                stop_at = k if interrupted() else -1
                last = k if stop_at >= 0 else min(k + block - 1, steps)
                grid = np.arange(2 * k, 2 * min(k + block, steps) + 1) * half
                ref_half = sim.reference.table(grid).values
                dist_half = plant.disturbance_table(grid)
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
                code, info, rows, k_end = loop.advance(
                    k, last, k, ref_half, dist_half, ref_quarter, dist_quarter, log, rec.rows,
                    stop_at)
                rec.record_rows(log[:rows])
                if code == CONTINUE:
                    k = last + 1
                    if progress is not None:
                        progress(k * h)
                    continue
                status, reason = _stop(code, info, sim)
                break
        except KeyboardInterrupt:
            status, reason = "interrupted", interrupted_reason(k * h)
    stats = loop.stats()
    _copy_stats(stats, rec, robot)
    if status == "ok" and stats["violation"][0] >= 0:
        t, i, y, low, high = stats["violation"]
        status = "constraint_violated"
        reason = "first violation: " + outside_box_message(int(i), robot.axis_names[int(i)], y,
                                                           low, high, t)
    t_end = float(min(k_end, steps) * h)
    result = rec.result(status, reason, t_end, _time.perf_counter() - wall0)
    result.engine = "compiled"
    return result


def _copy_stats(stats: dict[str, Any], rec: Recorder, robot: Any) -> None:
    """The engine's exact per-step figures and first warnings into the recorder."""
    rec.peak_commanded[:] = stats["peak_commanded"]
    rec.peak_applied[:] = stats["peak_applied"]
    rec.saturated_steps[:] = stats["saturated_steps"]
    rec.steps = int(stats["steps"])
    rec.limit_worst[:] = stats["limit_worst"]
    rec.limit_steps[:] = stats["limit_steps"]
    rec.max_local_error = float(stats["max_local_error"])
    rec.max_local_error_time = float(stats["max_local_error_time"])
    events = []
    t, sigma = stats["damped"]
    if t >= 0:
        events.append((t, 0, "damped", damped_warning(t, sigma, robot.damping_threshold)))
    for order, kind in ((1, "position"), (2, "velocity")):
        t, j, value = stats[f"{kind}_limit"]
        if t >= 0:
            j = int(j)
            msg = joint_limit_message(robot.model.names[j + 1], kind == "position", value,
                                      robot.position_lower[j], robot.position_upper[j],
                                      robot.velocity_limit[j], t)
            events.append((t, order, f"limit-{kind}", msg + JOINT_LIMIT_HINT))
    for _, _, key, text in sorted(events, key=lambda e: (e[0], e[1])):
        rec.warn(key, text)


def _stop(code: int, info: list[float], sim: Any) -> tuple[str, str]:
    """(status, reason) of an engine stop code, in the Python loop's words."""
    robot, opt = sim.robot, sim.settings
    t = info[0] if info else 0.0
    if code == FINISHED:
        return "ok", ""
    if code in _DIVERGENCE:
        return "diverged", divergence_reason(_DIVERGENCE[code], int(info[1]), info[2], t,
                                             opt.max_velocity, opt.max_torque)
    if code == E_SINGULAR:
        return "singular", singular_reason(info[1], opt.singular_threshold, t)
    if code == E_OUTSIDE_BOX:
        i = int(info[1])
        return "constraint_violated", outside_box_message(i, robot.axis_names[i], info[2],
                                                          info[3], info[4], t)
    if code == E_JOINT_LIMIT:
        j, position = int(info[1]), bool(info[3])
        return "joint_limit", joint_limit_message(
            robot.model.names[j + 1], position, info[2], robot.position_lower[j],
            robot.position_upper[j], robot.velocity_limit[j], t)
    if code == E_INACCURATE:
        return "inaccurate", inaccurate_reason(t, info[1], robot.model.names[int(info[2]) + 1],
                                               opt.accuracy_tolerance)
    if code == E_BARRIER:
        return "constraint_violated", type(sim.controller).barrier_reason(int(info[1]), info[2],
                                                                          t)
    if code == E_LINALG:
        return "singular", singular_matrix_reason(t, NOT_POSITIVE_DEFINITE)
    if code == E_INTERRUPTED:
        return "interrupted", interrupted_reason(t)
    return "diverged", f"the compiled engine stopped with code {code} at t={t:.4g}"
