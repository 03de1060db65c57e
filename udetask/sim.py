"""Fixed-step RK4 simulation of the closed loop: robot -> controller -> U(τ) -> plant.

State: the arm's configuration q (nq, on Pinocchio's configuration manifold, so continuous
joints stored as (cos, sin) work), its velocity q̇ (n), and the controller's internal state z.
Each RK4 stage makes one :meth:`Robot.evaluate` (shared by controller and plant), one
controller evaluation, one saturation and one plant evaluation.  Stage configurations are
``integrate(q_k, c h k_v)`` with the increments taken in the tangent space at q_k: for the
revolute and prismatic joints of fixed-base arms (commutative groups) this is classical RK4.

Because the step is fixed, the reference and the disturbance are tabulated once on the
half-step grid.  The log is taken at the first stage of every ``log_interval`` step.

A run stops early, keeping everything computed so far, when the state becomes non-finite or
explodes (``diverged``), J loses rank (``singular``), the output leaves its constraint box
(``constraint_violated``; for barrier controllers always, otherwise if
``on_violation = stop``), or on Ctrl-C (``interrupted``).
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from udetask.controllers.base import BarrierBroken, Controller
from udetask.kernels import axpy, rk4_increment, rk4_sum, step_status
from udetask.plant import Plant
from udetask.references import Reference, ReferenceSample, TimeFunctions
from udetask.results import SimResult
from udetask.robot import Robot, TaskTerms

Status = Literal["ok", "diverged", "singular", "constraint_violated", "interrupted"]


@dataclass(frozen=True)
class SimulationOptions:
    """Integrator and stop settings."""

    duration: float = 20.0
    dt: float = 1e-3
    log_interval: float = 0.01
    on_violation: Literal["stop", "continue"] = "stop"
    singular_threshold: float = 1e-4   # smallest singular value of J, m/rad
    max_velocity: float = 1e3          # |q̇| beyond this is divergence, rad/s
    max_torque: float = 1e7            # |τ commanded| beyond this is divergence, N m

    @property
    def steps(self) -> int:
        """Number of RK4 steps."""
        return int(round(self.duration / self.dt))

    @property
    def log_stride(self) -> int:
        """Steps between two log samples."""
        return max(1, int(round(self.log_interval / self.dt)))


_INTERRUPT = [False]   # set by request_interrupt: the loop stops at the next step


def request_interrupt(signum: int | None = None, frame: object = None) -> None:
    """SIGINT handler for runs: ask the loop to stop at the next step (status interrupted).

    Raising KeyboardInterrupt asynchronously is not safe here: the signal may land while
    compiled kernels are calling back into Python, which turns it into a SystemError.
    """
    _INTERRUPT[0] = True


@contextlib.contextmanager
def _interrupt_as_flag():
    """During a run on the main thread, make Ctrl-C set the flag instead of raising."""
    own = (threading.current_thread() is threading.main_thread()
           and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    if own:
        _INTERRUPT[0] = False
        previous = signal.signal(signal.SIGINT, request_interrupt)
    try:
        yield
    finally:
        if own:
            signal.signal(signal.SIGINT, previous)


class _Stop(Exception):
    def __init__(self, status: Status, reason: str) -> None:
        super().__init__(reason)
        self.status, self.reason = status, reason


class Simulation:
    """One closed-loop run."""

    def __init__(self, robot: Robot, plant: Plant, controller: Controller, reference: Reference,
                 q0: np.ndarray, v0: np.ndarray, options: SimulationOptions,
                 disturbance: TimeFunctions | None = None) -> None:
        self.robot, self.plant, self.controller = robot, plant, controller
        self.reference, self.disturbance = reference, disturbance
        self.q0, self.v0 = np.asarray(q0, float), np.asarray(v0, float)
        self.options = options

    # ------------------------------------------------------------------
    def _tables(self) -> tuple[np.ndarray, object, np.ndarray]:
        opt = self.options
        grid = np.arange(2 * opt.steps + 1) * (0.5 * opt.dt)
        ref = self.reference.table(grid)
        if self.disturbance is not None:
            dist = np.ascontiguousarray(self.disturbance.evaluate(grid)[:, 0, :])
        else:
            dist = np.zeros((grid.size, self.robot.n))
        return grid, ref, dist

    def run(self, progress: Callable[[float], None] | None = None) -> SimResult:
        """Integrate from t = 0 to ``duration``; never raises for a failed run."""
        wall0 = _time.perf_counter()
        opt = self.options
        robot, model, plant, ctrl = self.robot, self.robot.model, self.plant, self.controller
        h = opt.dt
        grid, ref_table, dist = self._tables()
        ref_rows = ref_table.values
        n_samples = opt.steps // opt.log_stride + 2   # + the row of an early stop
        result = SimResult.allocate(n_samples, robot, ctrl, plant.torque_limit, opt)
        integrate = pin.integrate
        evaluate = robot.evaluate
        compute = ctrl.compute
        respond = plant.respond
        terms = robot.workspace()   # reused by every stage: one set of buffers

        q = self.q0.copy()
        v = self.v0.copy()
        evaluate(q, v, terms)
        z = ctrl.initial_state(terms, ref_table.sample(0))
        strict = ctrl.needs_feasible_output or opt.on_violation == "stop"

        def f(index: int, q: np.ndarray, v: np.ndarray, z: np.ndarray, log: bool = False):
            evaluate(q, v, terms)
            ref = ReferenceSample(ref_rows[index])
            out = compute(grid[index], terms, ref, z, log)
            a, applied = respond(terms, out.torque, dist[index])
            return a, out, applied, ref

        status: Status = "ok"
        reason = ""
        sample = 0
        k = 0
        first_violation: str | None = None
        hv = 0.5 * h
        h6 = h / 6.0
        with np.errstate(all="ignore"), _interrupt_as_flag():
            try:
                for k in range(opt.steps + 1):
                    if _INTERRUPT[0]:
                        raise KeyboardInterrupt
                    log = k % opt.log_stride == 0
                    i0 = 2 * k
                    a1, out, applied, ref = f(i0, q, v, z, log)
                    zd1 = out.state_derivative
                    code, i = step_status(terms.q, terms.v, out.torque, terms.x, ref.lower,
                                          ref.upper, opt.max_velocity, opt.max_torque)
                    if code in (1, 2, 3):      # nothing non-finite or exploding is logged
                        raise _Stop("diverged", self._divergence(code, i, terms, out.torque,
                                                                 grid[i0]))
                    stop = None
                    if terms.sigma_min < opt.singular_threshold:
                        stop = _Stop("singular", f"Jacobian singular (smallest singular value "
                                     f"{terms.sigma_min:.2e} < {opt.singular_threshold:g}) at "
                                     f"t={grid[i0]:.4g}")
                    elif code == 4:
                        y = terms.x
                        msg = (f"output y_{i + 1} ({robot.axis_names[i]}) = {y[i]:.5g} left "
                               f"[{-ref.lower[i]:.5g}, {ref.upper[i]:.5g}] at t={grid[i0]:.4g}")
                        if strict:
                            stop = _Stop("constraint_violated", msg)
                        first_violation = first_violation or msg
                    if log or stop is not None:   # the state a run stops at is the last row
                        result.record(sample, grid[i0], robot, terms, ref, out, applied, a1,
                                      dist[i0])
                        sample += 1
                    if stop is not None:
                        raise stop
                    if k == opt.steps:
                        break
                    v2 = axpy(v, hv, a1)
                    a2, out, *_ = f(i0 + 1, integrate(model, q, v * hv), v2, axpy(z, hv, zd1))
                    zd2 = out.state_derivative
                    v3 = axpy(v, hv, a2)
                    a3, out, *_ = f(i0 + 1, integrate(model, q, v2 * hv), v3, axpy(z, hv, zd2))
                    zd3 = out.state_derivative
                    v4 = axpy(v, h, a3)
                    a4, out, *_ = f(i0 + 2, integrate(model, q, v3 * h), v4, axpy(z, h, zd3))
                    q = integrate(model, q, rk4_increment(v, v2, v3, v4, h6))
                    v = rk4_sum(v, a1, a2, a3, a4, h6)
                    z = rk4_sum(z, zd1, zd2, zd3, out.state_derivative, h6)
                    if progress is not None and k % 500 == 0:
                        progress(grid[i0])
            except _Stop as stop:
                status, reason = stop.status, stop.reason
            except BarrierBroken as exc:
                status, reason = "constraint_violated", str(exc)
            except np.linalg.LinAlgError as exc:
                status, reason = "singular", f"singular matrix at t={k * h:.4g} ({exc})"
            except KeyboardInterrupt:
                status, reason = "interrupted", f"interrupted by the user at t={k * h:.4g}"
        if status == "ok" and first_violation:
            status, reason = "constraint_violated", f"first violation: {first_violation}"
        t_end = float(min(k, opt.steps) * h)
        result.finish(sample, status, reason, t_end, _time.perf_counter() - wall0)
        return result

    def _divergence(self, code: int, i: int, terms: TaskTerms, tau: np.ndarray, t: float
                    ) -> str:
        """The reason for a :func:`step_status` code 1-3."""
        opt = self.options
        if code == 1:
            return f"non-finite state or torque at t={t:.4g}"
        if code == 2:
            return (f"joint {i + 1} speed {abs(terms.v[i]):.3g} rad/s exceeds "
                    f"simulation.max_velocity={opt.max_velocity:g} at t={t:.4g}")
        return (f"commanded torque {abs(tau[i]):.3g} N m on joint {i + 1} exceeds "
                f"simulation.max_torque={opt.max_torque:g} at t={t:.4g}")
