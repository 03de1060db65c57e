"""Fixed-step RK4 simulation of the closed loop: robot -> controller -> U(τ) -> plant.

State: the arm's configuration q (nq, on Pinocchio's configuration manifold, so continuous
joints stored as (cos, sin) work), its velocity q̇ (n), and the controller's internal state z.
Each RK4 stage (:func:`udetask.sim.rk4.rk4_step`) makes one :meth:`Robot.evaluate` (shared by
controller and plant), one controller evaluation, one saturation and one plant evaluation.
Stage configurations are ``integrate(q_k, c h k_v)`` with the increments taken in the tangent
space at q_k: for the revolute and prismatic joints of fixed-base arms (commutative groups)
this is classical RK4.

Because the step is fixed, the reference and the disturbance are tabulated on the half-step
grid, one block of :data:`~udetask.sim.settings.TABLE_BLOCK_STEPS` steps at a time; with the
recorder's chunked log this keeps a run's memory flat however long it is.  The log is taken at
the first stage of every ``log_interval`` step.

A run stops early, keeping everything computed so far, when the state becomes non-finite or
explodes (``diverged``), J loses rank (``singular``), the output leaves its constraint box
(``constraint_violated``; for barrier controllers always, otherwise if
``on_violation = stop``), a joint leaves a URDF limit with ``on_joint_limit = stop``
(``joint_limit``), Assumption 2 or 3 fails beyond what validation checked (``infeasible``),
or on Ctrl-C (``interrupted``).  A run that went on beyond a URDF limit ends
``joint_limit_exceeded``.  A step that needed the damped
task-space inverse is recorded as a warning of the run.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import Literal

import numpy as np
import pinocchio as pin

import udetask.sim.settings as settings_module
from udetask.controllers.base import BarrierBroken, Controller, ControlOutput
from udetask.errors import ConfigError
from udetask.interrupts import as_flag, interrupted, request_interrupt
from udetask.plant.base import Plant
from udetask.references import Reference, ReferenceSample
from udetask.results.result import SimResult
from udetask.robot.model import Robot
from udetask.sim.recorder import Recorder
from udetask.sim.rk4 import axpy, rk4_step, tuple_combine
from udetask.sim.sampled import Measurement
from udetask.sim.settings import ControlSettings, SimulationSettings
from udetask.sim.stops import (
    NON_FINITE,
    OUTSIDE_BOX,
    TOO_FAST,
    TOO_MUCH_TORQUE,
    damped_warning,
    divergence_reason,
    inaccurate_reason,
    interrupted_reason,
    joint_limit_excess,
    joint_limit_message,
    outside_box_message,
    singular_matrix_reason,
    singular_reason,
    step_checks,
)

__all__ = ["Simulation", "request_interrupt"]

Status = Literal["ok", "diverged", "singular", "constraint_violated", "joint_limit",
                 "joint_limit_exceeded", "inaccurate", "infeasible", "interrupted"]


class _Stop(Exception):
    def __init__(self, status: Status, reason: str) -> None:
        super().__init__(reason)
        self.status, self.reason = status, reason


class Simulation:
    """One closed-loop run of a resolved, checked set of parts (:mod:`udetask.spec` builds
    them from a config; nothing is validated here)."""

    def __init__(self, robot: Robot, plant: Plant, controller: Controller, reference: Reference,
                 q0: np.ndarray, v0: np.ndarray, settings: SimulationSettings,
                 max_error_after: float = 2.0, warnings: tuple[str, ...] = (),
                 control: ControlSettings | None = None, seed: int = 0,
                 checked_until: float = float("inf")) -> None:
        self.robot, self.plant, self.controller = robot, plant, controller
        self.reference = reference
        self.q0, self.v0 = np.asarray(q0, float), np.asarray(v0, float)
        self.settings = settings
        self.max_error_after = max_error_after
        self.warnings = tuple(warnings)
        self.control = control if control is not None else ControlSettings()
        self.seed = seed
        self.checked_until = checked_until

    def tabulate(self, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reference rows and τ_d on ``grid`` (one block of the run); a block beyond what
        validation checked (:func:`udetask.spec.validated_until`) is checked here, raising
        :class:`~udetask.errors.ConfigError` where Assumption 2 or 3 fails or τ_d is not
        finite."""
        table = self.reference.table(grid)
        dist = self.plant.disturbance_table(grid)
        if grid.size and grid[-1] > self.checked_until:
            self.reference.check_table(table, self.robot.axis_names)
            if self.plant.disturbance is not None:
                self.plant.disturbance.check_finite(grid, dist[:, None, :])
        return table.values, dist

    def engine(self) -> str:
        """The loop that will run: "compiled" or "python" (:mod:`udetask.sim.compiled`)."""
        from udetask.sim.compiled import choose_engine

        return choose_engine(self.settings.engine, self.robot, self.plant, self.controller,
                             self.control)

    def run(self, progress: Callable[[float], None] | None = None) -> SimResult:
        """Integrate from t = 0 to ``duration``; never raises for a failed run."""
        if self.engine() == "compiled":
            from udetask.sim.compiled import run_compiled

            return run_compiled(self, progress)
        return self.run_python(progress)

    def run_python(self, progress: Callable[[float], None] | None = None) -> SimResult:
        """The Python loop (every controller, plugins included)."""
        wall0 = _time.perf_counter()
        opt = self.settings
        robot, model, plant, ctrl = self.robot, self.robot.model, self.plant, self.controller
        h = opt.dt
        half = 0.5 * h
        rec = Recorder(opt.steps // opt.log_stride + 2, robot, ctrl, plant, opt,
                       self.max_error_after, control=self.control)
        for i, text in enumerate(self.warnings):
            rec.warn(f"spec-{i}", text)
        # the reference and τ_d are tabulated on the half-step grid one block of steps at a
        # time, so memory does not grow with the duration
        block = settings_module.TABLE_BLOCK_STEPS
        base = -1

        def tables(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            first = 2 * k
            last = min(2 * (k + block), 2 * opt.steps)
            grid = np.arange(first, last + 1) * half
            return (grid, *self.tabulate(grid))

        integrate = pin.integrate
        evaluate = robot.evaluate
        compute = ctrl.compute
        respond_with = plant.respond_with
        terms = robot.workspace()   # reused by every stage: one set of buffers
        limit = plant.torque_limit

        q = self.q0.copy()
        v = self.v0.copy()
        evaluate(q, v, terms)
        grid, ref_rows, dist = tables(0)
        base = 0
        z = ctrl.initial_state(terms, ReferenceSample(ref_rows[0]))
        # sampled-data control: the measurement channel, the held output and the controller's
        # own workspace (the plant's terms stay the true state's)
        sampler = (Measurement(self.control, h, robot, self.seed) if self.control.sampled
                   else None)
        measured = robot.workspace() if sampler is not None else None
        held: ControlOutput | None = None
        z_next = z
        no_rate = np.zeros_like(z)
        # the plant's own state: the actuators' torque τ_a (empty without actuator dynamics)
        p = (plant.actuator_state(compute(grid[0], terms, ReferenceSample(ref_rows[0]), z,
                                          False).torque)
             if plant.actuator is not None else np.zeros(0))
        strict = ctrl.needs_feasible_output or opt.on_violation == "stop"
        position_limited = bool(np.isfinite(robot.position_lower).any())
        limited = position_limited or bool(np.isfinite(robot.velocity_limit).any())
        no_angles = np.zeros(robot.n)     # (no position limit: the angles are not needed)
        angles_of = robot.joint_angles if position_limited else (lambda q: no_angles)
        names = robot.model.names
        every = opt.accuracy_check_every
        i0 = 0

        def stage(c: int, x: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
            """(q̇, q̈, ż, τ̇_a) at stage time t_k + c h/2 (the closed loop's derivative; with
            sampled control the held torque drives the plant and z does not move)."""
            i = i0 + c
            evaluate(x[0], x[1], terms)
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

        status: Status = "ok"
        reason = ""
        k = 0
        first_violation: str | None = None
        with np.errstate(all="ignore"), as_flag():
            try:
                for k in range(opt.steps + 1):
                    if k - base >= block:
                        grid, ref_rows, dist = tables(k)
                        base = k
                    log = k % opt.log_stride == 0
                    i0 = 2 * (k - base)
                    t = grid[i0]
                    evaluate(q, v, terms)
                    ref = ReferenceSample(ref_rows[i0])
                    if sampler is None:
                        out = compute(t, terms, ref, z, log)
                    else:                          # a control instant, or the held output
                        sampler.push(q, v)
                        if sampler.is_instant(k):
                            evaluate(*sampler.measure(), measured)
                            held = compute(t, measured, ref, z, True)
                            z_next = axpy(z, sampler.period * h, held.state_derivative)
                        out = held
                    a1, applied, p_rate = respond_with(terms, out.torque, dist[i0], p)
                    code, i = step_checks(terms.q, terms.v, out.torque, applied, terms.x,
                                          ref.lower, ref.upper, opt.max_velocity,
                                          opt.max_torque, limit, rec.peak_commanded,
                                          rec.peak_applied, rec.saturated_steps, rec.margin, t)
                    if code == NON_FINITE:     # nothing non-finite is logged, but the start
                        if rec.rows == 0 and np.all(np.isfinite(terms.x)):
                            rec.record(t, terms, ref, out, applied, a1, dist[i0])
                        raise _Stop("diverged", self._divergence(code, i, terms.v, out.torque,
                                                                 t))
                    if code in (TOO_FAST, TOO_MUCH_TORQUE):   # finite: the stop row is kept
                        if not log and sampler is None:
                            out = compute(t, terms, ref, z, True)
                        rec.record(t, terms, ref, out, applied, a1, dist[i0])
                        raise _Stop("diverged", self._divergence(code, i, terms.v, out.torque,
                                                                 t))
                    rec.steps += 1
                    if terms.damped:
                        rec.warn("damped", damped_warning(t, terms.sigma_min,
                                                          robot.damping_threshold))
                    stop = None
                    if limited:
                        stop = self._joint_limits(angles_of(terms.q), terms.v, t, rec)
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
                    if log or stop is not None:   # the state a run stops at is the last row
                        if not log and sampler is None:       # its signals too
                            out = compute(t, terms, ref, z, True)
                        rec.record(t, terms, ref, out, applied, a1, dist[i0])
                    if stop is not None:
                        raise stop
                    if k == opt.steps:
                        break
                    k1 = (v, a1, out.state_derivative if sampler is None else no_rate, p_rate)
                    halves = None
                    if k % every == 0:          # the local-error estimate (Richardson)
                        halves = self._two_half_steps((q, v, z, p), t, k1, advance,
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
        return rec.result(status, reason, t_end, _time.perf_counter() - wall0)

    def _joint_limits(self, angles: np.ndarray, v: np.ndarray, t: float, rec: Recorder
                      ) -> _Stop | None:
        """Count, or stop at, a step beyond the URDF's joint limits (the worst excess of a run
        that goes on is reported when it ends: :meth:`Recorder.close_joint_limits`)."""
        robot, opt = self.robot, self.settings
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

    def _two_half_steps(self, x: tuple[np.ndarray, ...], t: float,
                        k1: tuple[np.ndarray, ...], advance, held: np.ndarray | None = None
                        ) -> tuple[np.ndarray, ...]:
        """The state after two RK4 steps of h/2 from x = (q, q̇, z, τ_a) at t (the reference
        and τ_d at the quarter-step times are evaluated for this alone); ``held``: the torque
        of sampled control, held over the step."""
        h = self.settings.dt
        times = t + np.arange(5) * (0.25 * h)
        rows = self.reference.table(times).values
        dist = self.plant.disturbance_table(times)
        terms = self.robot.workspace()
        base = [0]

        def stage(c: int, x: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
            i = base[0] + c
            self.robot.evaluate(x[0], x[1], terms)
            if held is not None:
                a, _, rate = self.plant.respond_with(terms, held, dist[i], x[3])
                return x[1], a, np.zeros_like(x[2]), rate
            out = self.controller.compute(times[i], terms, ReferenceSample(rows[i]), x[2],
                                          False)
            a, _, rate = self.plant.respond_with(terms, out.torque, dist[i], x[3])
            return x[1], a, out.state_derivative, rate

        mid = rk4_step(stage, x, 0.5 * h, advance, tuple_combine, k1=k1)
        base[0] = 2
        return rk4_step(stage, mid, 0.5 * h, advance, tuple_combine)

    def _divergence(self, code: int, i: int, v: np.ndarray, tau: np.ndarray, t: float) -> str:
        """The reason for a divergence code of :func:`step_checks`."""
        opt = self.settings
        value = v[i] if code == TOO_FAST else tau[i] if code == TOO_MUCH_TORQUE else 0.0
        return divergence_reason(code, i, value, t, opt.max_velocity, opt.max_torque)
