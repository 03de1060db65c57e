"""The whole closed-loop run in numpy: the old ``Simulation.run_python`` as a function of a
:class:`udetask.sim.loop.Simulation`, on the oracles' task terms, laws, plants, RK4 and checks,
with the product's Recorder, Measurement and stop messages.

Fixed-step RK4 on (q, q̇, z, τ_a); the reference and τ_d tabulated on the half-step grid one
block at a time; the log at the first stage of every ``log_interval`` step; the same stops, in
the same order, as the product's loop, and the Richardson local-error estimate every
``accuracy_check_every`` steps.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

import udetask.sim.settings as settings_module
from udetask.controllers.base import BarrierBroken, ControlOutput
from udetask.errors import ConfigError
from udetask.interrupts import as_flag, interrupted
from udetask.references import ReferenceSample
from udetask.results.result import SimResult
from udetask.sim.recorder import Recorder
from udetask.sim.sampled import Measurement
from udetask.sim.stops import (
    damped_warning,
    divergence_reason,
    inaccurate_reason,
    interrupted_reason,
    joint_limit_message,
    outside_box_message,
    singular_matrix_reason,
    singular_reason,
)

from . import laws, plants
from .checks import (
    NON_FINITE,
    OUTSIDE_BOX,
    TOO_FAST,
    TOO_MUCH_TORQUE,
    joint_limit_excess,
    step_checks,
)
from .posture import posture_torque
from .rk4 import axpy, rk4_step, tuple_combine
from .task_space import evaluate as oracle_evaluate


class _Stop(Exception):
    def __init__(self, status: str, reason: str) -> None:
        super().__init__(reason)
        self.status, self.reason = status, reason


def _parts(sim: Any) -> tuple[Callable[..., Any], Callable[..., Any], Callable[..., Any]]:
    """The oracle's evaluate, compute (with the posture τ0) and respond_with for ``sim``."""
    robot, ctrl, plant = sim.robot, sim.controller, sim.plant

    def evaluate(q: np.ndarray, v: np.ndarray, terms: Any) -> Any:
        return oracle_evaluate(robot, q, v, terms)

    def compute(t: float, terms: Any, ref: ReferenceSample, z: np.ndarray,
                want: bool) -> ControlOutput:
        posture = posture_torque(ctrl, terms) if laws.builtin_law(ctrl) else None
        return laws.compute(ctrl, t, terms, ref, z, want, posture)

    def respond_with(terms: Any, tau: np.ndarray, tau_d: np.ndarray, torque: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return plants.respond_with(plant, terms, tau, tau_d, torque)

    return evaluate, compute, respond_with


def _workspace(robot: Any) -> Any:
    from udetask.robot.task_space import TaskTerms

    return TaskTerms(robot.n, robot.m)


def run(sim: Any, progress: Callable[[float], None] | None = None) -> SimResult:
    """Integrate ``sim`` from t = 0 to its duration in numpy; never raises for a failed run.
    The result's ``engine`` is "oracle"."""
    wall0 = _time.perf_counter()
    opt = sim.settings
    robot, model, plant, ctrl = sim.robot, sim.robot.model, sim.plant, sim.controller
    h = opt.dt
    half = 0.5 * h
    rec = Recorder(opt.steps // opt.log_stride + 2, robot, ctrl, plant, opt,
                   sim.max_error_after, control=sim.control)
    for i, text in enumerate(sim.warnings):
        rec.warn(f"spec-{i}", text)
    block = settings_module.TABLE_BLOCK_STEPS
    evaluate, compute, respond_with = _parts(sim)

    def tables(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        first = 2 * k
        last = min(2 * (k + block), 2 * opt.steps)
        grid = np.arange(first, last + 1) * half
        return (grid, *sim.tabulate(grid))

    integrate = pin.integrate
    terms = _workspace(robot)
    limit = np.asarray(plant.torque_limit, float)

    q = sim.q0.copy()
    v = sim.v0.copy()
    evaluate(q, v, terms)
    grid, ref_rows, dist = tables(0)
    base = 0
    z = laws.initial_state(ctrl, terms, ReferenceSample(ref_rows[0]))
    sampler = Measurement(sim.control, h, robot, sim.seed) if sim.control.sampled else None
    measured = _workspace(robot) if sampler is not None else None
    state = {"held": None, "i0": 0}
    z_next = z
    no_rate = np.zeros_like(z)
    p = (plants.actuator_state(plant, compute(grid[0], terms, ReferenceSample(ref_rows[0]), z,
                                              False).torque)
         if plant.actuator is not None else np.zeros(0))
    strict = ctrl.needs_feasible_output or opt.on_violation == "stop"
    position_limited = bool(np.isfinite(robot.position_lower).any())
    limited = position_limited or bool(np.isfinite(robot.velocity_limit).any())
    no_angles = np.zeros(robot.n)
    angles_of = robot.joint_angles if position_limited else (lambda q: no_angles)
    names = robot.model.names
    every = opt.accuracy_check_every

    def stage(c: int, x: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        i = state["i0"] + c
        for part in x[:3]:        # a non-finite stage state (q, q̇, z): the run diverged
            if not np.all(np.isfinite(part)):
                raise _Stop("diverged", _divergence(sim, NON_FINITE, 0, terms.v,
                                                    np.zeros(robot.n), state["t"]))
        evaluate(x[0], x[1], terms)
        held = state["held"]
        if held is not None:
            a, _, rate = respond_with(terms, held.torque, dist[i], x[3])
            return x[1], a, no_rate, rate
        out = compute(grid[i], terms, ReferenceSample(ref_rows[i]), x[2], False)
        a, _, rate = respond_with(terms, out.torque, dist[i], x[3])
        return x[1], a, out.state_derivative, rate

    def advance(x: tuple[np.ndarray, ...], k: tuple[np.ndarray, ...], c: float
                ) -> tuple[np.ndarray, ...]:
        return (integrate(model, x[0], k[0] * c), axpy(x[1], c, k[1]), axpy(x[2], c, k[2]),
                axpy(x[3], c, k[3]))

    status, reason = "ok", ""
    k = 0
    first_violation: str | None = None
    with np.errstate(all="ignore"), as_flag():
        try:
            for k in range(opt.steps + 1):
                if k - base >= block:
                    grid, ref_rows, dist = tables(k)
                    base = k
                log = k % opt.log_stride == 0
                i0 = state["i0"] = 2 * (k - base)
                t = state["t"] = grid[i0]
                evaluate(q, v, terms)
                ref = ReferenceSample(ref_rows[i0])
                if sampler is None:
                    out = compute(t, terms, ref, z, log)
                else:                          # a control instant, or the held output
                    sampler.push(q, v)
                    if sampler.is_instant(k):
                        evaluate(*sampler.measure(), measured)
                        state["held"] = compute(t, measured, ref, z, True)
                        z_next = axpy(z, sampler.period * h, state["held"].state_derivative)
                    out = state["held"]
                a1, applied, p_rate = respond_with(terms, out.torque, dist[i0], p)
                code, i = step_checks(terms.q, terms.v, out.torque, applied, terms.x,
                                      ref.lower, ref.upper, opt.max_velocity, opt.max_torque,
                                      limit, rec.peak_commanded, rec.peak_applied,
                                      rec.saturated_steps, rec.margin, t, z)
                if code == NON_FINITE:
                    if rec.rows == 0 and np.all(np.isfinite(terms.x)):
                        rec.record(t, terms, ref, out, applied, a1, dist[i0])
                    raise _Stop("diverged", _divergence(sim, code, i, terms.v, out.torque, t))
                if code in (TOO_FAST, TOO_MUCH_TORQUE):   # finite: the stop row is kept
                    if not log and sampler is None:
                        out = compute(t, terms, ref, z, True)
                    rec.record(t, terms, ref, out, applied, a1, dist[i0])
                    raise _Stop("diverged", _divergence(sim, code, i, terms.v, out.torque, t))
                rec.steps += 1
                if terms.damped:
                    rec.warn("damped", damped_warning(t, terms.sigma_min,
                                                      robot.damping_threshold))
                stop = None
                if limited:
                    stop = _joint_limits(sim, angles_of(terms.q), terms.v, t, rec)
                if stop is None:
                    if terms.sigma_min < opt.singular_threshold:
                        stop = _Stop("singular", singular_reason(
                            terms.sigma_min, opt.singular_threshold, t))
                    elif code == OUTSIDE_BOX:
                        msg = outside_box_message(i, robot.axis_names[i], terms.x[i],
                                                  -ref.lower[i], ref.upper[i], t)
                        if strict:
                            stop = _Stop("constraint_violated", msg)
                        first_violation = first_violation or msg
                if stop is None and interrupted():
                    stop = _Stop("interrupted", interrupted_reason(t))
                if log or stop is not None:
                    if not log and sampler is None:
                        out = compute(t, terms, ref, z, True)
                    rec.record(t, terms, ref, out, applied, a1, dist[i0])
                if stop is not None:
                    raise stop
                if k == opt.steps:
                    break
                k1 = (v, a1, out.state_derivative if sampler is None else no_rate, p_rate)
                halves = None
                if k % every == 0:          # the local-error estimate (Richardson)
                    held = state["held"]
                    halves = _two_half_steps(sim, (q, v, z, p), t, k1, advance,
                                             None if held is None else held.torque)
                q_new, v_new, z_new, p_new = rk4_step(stage, (q, v, z, p), h, advance,
                                                      tuple_combine, k1=k1)
                if halves is not None:
                    dq = pin.difference(model, halves[0], q_new)
                    err = max(float(np.max(np.abs(dq))),
                              h * float(np.max(np.abs(halves[1] - v_new))))
                    if not np.isfinite(err) or err > rec.max_local_error:
                        rec.max_local_error = err if np.isfinite(err) else np.inf
                        rec.max_local_error_time = t
                    if not err <= opt.accuracy_tolerance:
                        j = int(np.argmax(np.abs(dq))) if np.isfinite(dq).all() else 0
                        raise _Stop("inaccurate", inaccurate_reason(
                            t, err, names[j + 1], opt.accuracy_tolerance))
                q, v, z, p = q_new, v_new, (z_new if sampler is None else z_next), p_new
                if progress is not None and k % 500 == 0:
                    progress(t)
        except _Stop as stop:
            status, reason = stop.status, stop.reason
        except BarrierBroken as exc:
            status, reason = "constraint_violated", str(exc)
        except np.linalg.LinAlgError as exc:
            status, reason = "singular", singular_matrix_reason(k * h, str(exc))
        except ConfigError as exc:       # a block beyond what validation checked
            status, reason = "infeasible", str(exc)
        except KeyboardInterrupt:
            status, reason = "interrupted", interrupted_reason(k * h)
    if status == "ok" and first_violation:
        status, reason = "constraint_violated", f"first violation: {first_violation}"
    status, reason = rec.close_joint_limits(status, reason)
    t_end = float(min(k, opt.steps) * h)
    result = rec.result(status, reason, t_end, _time.perf_counter() - wall0)
    if hasattr(result, "engine"):
        result.engine = "oracle"
    if hasattr(result, "law"):
        result.law = "oracle"
    return result


def _joint_limits(sim: Any, angles: np.ndarray, v: np.ndarray, t: float, rec: Recorder
                  ) -> _Stop | None:
    """Count, or stop at, a step beyond the URDF's joint limits."""
    robot, opt = sim.robot, sim.settings
    lower, upper, vlim = robot.position_lower, robot.position_upper, robot.velocity_limit
    pj, vj = joint_limit_excess(angles, v, lower, upper, vlim, rec.limit_worst, t)
    if pj < 0 and vj < 0:
        return None
    rec.limit_steps += (pj >= 0, vj >= 0)
    if opt.on_joint_limit != "stop":
        return None
    position = pj >= 0
    j = pj if position else vj
    return _Stop("joint_limit", joint_limit_message(
        robot.model.names[j + 1], position, angles[j] if position else v[j], lower[j],
        upper[j], vlim[j], t, robot.joint_unit(j)))


def _two_half_steps(sim: Any, x: tuple[np.ndarray, ...], t: float, k1: tuple[np.ndarray, ...],
                    advance: Callable[..., Any], held: np.ndarray | None = None
                    ) -> tuple[np.ndarray, ...]:
    """The state after two RK4 steps of h/2 from x = (q, q̇, z, τ_a) at t (the reference and
    τ_d at the quarter-step times evaluated for this alone); ``held``: sampled control's
    torque, held over the step."""
    h = sim.settings.dt
    times = t + np.arange(5) * (0.25 * h)
    rows = sim.reference.table(times).values
    dist = sim.plant.disturbance_table(times)
    terms = _workspace(sim.robot)
    evaluate, compute, respond_with = _parts(sim)
    base = [0]

    def stage(c: int, x: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        i = base[0] + c
        for part in x[:3]:        # a non-finite stage state: the run diverged (at t)
            if not np.all(np.isfinite(part)):
                raise _Stop("diverged", _divergence(sim, NON_FINITE, 0, x[1],
                                                    np.zeros(sim.robot.n), t))
        evaluate(x[0], x[1], terms)
        if held is not None:
            a, _, rate = respond_with(terms, held, dist[i], x[3])
            return x[1], a, np.zeros_like(x[2]), rate
        out = compute(times[i], terms, ReferenceSample(rows[i]), x[2], False)
        a, _, rate = respond_with(terms, out.torque, dist[i], x[3])
        return x[1], a, out.state_derivative, rate

    mid = rk4_step(stage, x, 0.5 * h, advance, tuple_combine, k1=k1)
    base[0] = 2
    return rk4_step(stage, mid, 0.5 * h, advance, tuple_combine)


def _divergence(sim: Any, code: int, i: int, v: np.ndarray, tau: np.ndarray, t: float) -> str:
    """The reason for a divergence code of :func:`step_checks`."""
    opt = sim.settings
    value = v[i] if code == TOO_FAST else tau[i] if code == TOO_MUCH_TORQUE else 0.0
    return divergence_reason(code, i, value, t, opt.max_velocity, opt.max_torque)
