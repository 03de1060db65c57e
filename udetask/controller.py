"""Controllers in your own loop: a config's control law as an object a driver calls.

    from udetask import controller
    ctl = controller.load("configs/twolink.yaml", overrides=["control.period=0.001"])
    ctl.reset(t0, q0, dq0)
    while running:
        tau = ctl.step(t, q, dq)            # one control instant: the commanded torque

One call of :meth:`SampledController.step` is one instant of the sampled-data mode of
:mod:`udetask.sim.sampled` (``src/engine/control_instant.hpp``, the same code path as the
simulation's control instants): at t_k, from the measured joint angles and velocities,

    τ_k, ż_k = law(t_k, terms(q_k, q̇_k), reference row at t_k, z_k, U_k)
    z_{k+1}  = z_k + period · ż_k                                      (forward Euler)

with the posture torque τ0 computed on the same measured terms, and τ_k held by the caller
until the next instant.  ``U_k`` is the applied torque the laws read: the auxiliary systems'
Δu = U_k - τ_k (eqs. 21 and 36 of the paper; the adaptive NN's Δτ_x) and the UDE's input
F = J^{+T} U_k (eq. 25; ``ude_input: applied``).  Without ``tau_applied`` it is U(τ_k) of
eq. (2) with the config's U_m, as the simulation assumes; ``step(..., tau_applied=a)`` says
that ``a`` was applied over [t_{k}, t_{k+1}) (what the drive measured since the previous
call): z_{k+1} is then recomputed with U_k = a before the instant at t_{k+1}.  IDCSMC reads no
applied torque, so ``tau_applied`` does not change it.  A Python plugin law saturates its own
command, so it refuses ``tau_applied``.

q and q̇ are one number per joint (rad for revolute and continuous joints, m for prismatic),
as in ``timeseries.csv``.  The reference y_d(t), F(t) is tabulated ahead on the grid
t0 + k·period (blocks of :data:`TABLE_BLOCK` instants): a call at a grid time (within
:data:`GRID_TOLERANCE` periods) reads a precomputed row; another time is evaluated on its own
(slower: one vectorised evaluation of the expressions).  The controller is a discrete-time
system at the config's ``control.period``: each call advances its states by one period.

Built-in laws run in the compiled engine with the GIL released and no allocation in the C++
part; a plugin law runs through the engine's bridge into its own Python ``compute``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from udetask.config import Config
from udetask.engine import core
from udetask.errors import ConfigError, ControlLawError, StepInputError
from udetask.loading import load_config
from udetask.references import ReferenceSample
from udetask.sim.compiled import check_loop_parts, law_arguments
from udetask.sim.stops import damped_warning, outside_box_message, singular_reason
from udetask.spec import RunSpec, resolve

__all__ = ["ControllerState", "SampledController", "from_spec", "load"]

#: control instants tabulated per reference block
TABLE_BLOCK = 1024
#: a time within this share of a period of t0 + k·period reads the tabulated row k
GRID_TOLERANCE = 1e-6


def load(config: str | Path | Config, overrides: Sequence[str] = (),
         controller: str | None = None) -> SampledController:
    """The controller of ``config`` (a file or a loaded :class:`Config`; ``overrides`` as
    ``--set``), validated as ``udetask run`` validates it; ``controller`` picks another
    registered controller than the config's."""
    cfg = config if isinstance(config, Config) else load_config(config, list(overrides))
    return from_spec(resolve(cfg, controller))


def from_spec(spec: RunSpec | Config) -> SampledController:
    """The controller of a resolved :class:`~udetask.spec.RunSpec` (``udetask.prepare``) or
    of a :class:`Config` built in Python."""
    if isinstance(spec, Config):
        spec = resolve(spec)
    return SampledController(spec)


@dataclass(frozen=True)
class ControllerState:
    """A checkpoint of a :class:`SampledController` (``ctl.state``; assign it back to resume).

    ``z``: the law's state for the next instant; ``t_last``: the last instant (t0 after
    reset); the last instant's measurement, reference row and state (``q_last``, ``v_last``,
    ``reference_last``, ``z_last``) let a ``tau_applied`` given next recompute ``z``."""

    z: np.ndarray
    t_last: float
    started: bool
    have_last: bool
    z_last: np.ndarray
    q_last: np.ndarray
    v_last: np.ndarray
    reference_last: np.ndarray
    t0: float


class SampledController:
    """A config's control law at a fixed rate, called by the user's loop (module docstring)."""

    def __init__(self, spec: RunSpec) -> None:
        period = spec.control.period
        if period is None:
            raise ConfigError("control.period", "is required for a controller in your own loop "
                              "(its rate: the states advance by one period per step); set it, "
                              "e.g. --set control.period=0.001")
        module = core()
        robot, ctrl = spec.robot, spec.controller
        check_loop_parts(robot, spec.plant, ctrl)
        self.spec = spec
        self.robot, self.law_object = robot, ctrl
        self.name: str = ctrl.name
        self.period = float(period)
        self.n, self.m = robot.n, robot.m
        self.torque_limit = np.asarray(ctrl.setup.torque_limit, float).copy()
        self.joint_names: tuple[str, ...] = tuple(robot.model.names[1:])
        law_params, layout, posture, self._bridge = law_arguments(robot, ctrl)
        self.law = "python" if self._bridge is not None else "compiled"
        self._engine = module.ControlInstant(robot.arm, law_params, layout, posture,
                                             self.period, self._bridge)
        # the stops a simulated run makes at each step, made at each measured state
        self._engine.singular_threshold = float(spec.settings.singular_threshold)
        self._engine.feasible_output = bool(ctrl.needs_feasible_output)
        self._engine.max_velocity = float(spec.settings.max_velocity)
        self._engine.max_torque = float(spec.settings.max_torque)
        self._damped_said = False
        self._codes = module.StepCode
        ignored = [name for name, on in (("control.delay", spec.control.delay > 0),
                                         ("control.noise", spec.control.noise.q > 0
                                          or spec.control.noise.dq > 0),
                                         ("control.quantization",
                                          spec.control.quantization is not None)) if on]
        notes = [f"{', '.join(ignored)}: describe udetask's simulated sensor; your loop gives "
                 "the measurements, so they do not apply here"] if ignored else []
        self.warnings: tuple[str, ...] = (*spec.warnings, *notes)
        self._checked_end = min(spec.settings.duration, spec.checked_until)
        self._tau = np.zeros(self.n)
        self._no_applied = np.zeros(self.n)
        self._t0 = 0.0
        self._base = 0
        self._values = np.zeros((1, 9, self.m))
        self._rate = 1.0 / self.period
        self._tolerance = GRID_TOLERANCE * self.period

    # ------------------------------------------------------------------ the loop's calls
    def initial_measurement(self) -> tuple[np.ndarray, np.ndarray]:
        """(q0, q̇0) of the config's ``initial`` section, as joint angles: where ``udetask
        run`` starts."""
        return self.robot.joint_angles(self.spec.q0), np.array(self.spec.v0, float)

    def reset(self, t0: float, q0: Any, dq0: Any) -> None:
        """Start at ``t0`` from the first measurement: z(t0) is the law's initial state
        there (the UDE's ξ(0) = Λ ẋ(0), so D̂(0) = 0; η = 0)."""
        t0 = float(t0)
        q0, dq0 = self._vector(q0, "q0"), self._vector(dq0, "dq0")
        if not math.isfinite(t0):
            raise StepInputError("t0", f"is {t0}; give a finite time in s")
        self._t0 = t0
        self._tabulate(0)
        if self._bridge is None:
            code = self._engine.reset(t0, q0, dq0)
            if code:
                self._raise(self._codes(code), t0, q0, dq0, None)
        else:
            self._check_finite(q0, dq0)
            try:
                terms = self.robot.evaluate(self.robot.configuration(q0), dq0)
            except np.linalg.LinAlgError as exc:
                raise ControlLawError("singular", f"at the first measurement: {exc}") from None
            z0 = self.law_object.initial_state(terms, ReferenceSample(self._values[0]))
            self._engine.reset_with(t0, np.asarray(z0, float))

    def step(self, t: float, q: Any, dq: Any, tau_applied: Any = None,
             out: np.ndarray | None = None) -> np.ndarray:
        """One control instant at ``t`` from the measured joint angles ``q`` and velocities
        ``dq``: the commanded torque τ (a new array, or written into ``out``); the caller
        holds it until the next instant.  ``tau_applied``: what was applied since the
        previous call, when it is not U(τ) of that call's command (module docstring).  Bad
        input raises :class:`~udetask.errors.StepInputError` naming it; a law undefined at
        the state, :class:`~udetask.errors.ControlLawError`; the state is then unchanged."""
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise StepInputError("t", f"needs a time in s, got {t!r}") from None
        try:
            if np.iscomplexobj(q) or np.iscomplexobj(dq):
                raise TypeError("complex")      # (numpy would drop the imaginary part)
            q = np.ascontiguousarray(q, dtype=float)
            dq = np.ascontiguousarray(dq, dtype=float)
        except (TypeError, ValueError):
            q, dq = self._vector(q, "q"), self._vector(dq, "dq")   # raises, naming which
        if q.shape != (self.n,) or dq.shape != (self.n,):
            q, dq = self._vector(q, "q"), self._vector(dq, "dq")
        if tau_applied is None:
            applied, given = self._no_applied, False
        else:
            if self._bridge is not None:
                raise StepInputError("tau_applied", f"controller {self.name!r} is a Python law "
                                     "that saturates its own command (U(τ) of eq. 2); it "
                                     "cannot use an applied torque: call step without it")
            applied, given = self._vector(tau_applied, "tau_applied"), True
        if out is not None and not (isinstance(out, np.ndarray) and out.dtype == np.float64
                                    and out.shape == (self.n,) and out.flags.c_contiguous
                                    and out.flags.writeable):
            # the binding would otherwise write into a converted copy, leaving ``out`` as it was
            raise StepInputError("out", f"needs a writeable C-contiguous float64 array of "
                                 f"{self.n} numbers, got {np.asarray(out).dtype} "
                                 f"{np.shape(out)}")
        target = self._tau if out is None else out
        if math.isfinite(t):
            values, row = self._row(t)
        else:
            values, row = self._values, 0     # the engine refuses the time
        code = self._engine.step(t, q, dq, values, row, applied, given, target)
        if code:
            code = self._codes(code)
            if code == self._codes.OUT_SIZE and out is not None:
                raise StepInputError("out", f"needs a C-contiguous float64 array of {self.n} "
                                     f"numbers, got {np.asarray(out).dtype} "
                                     f"{np.shape(out)}")
            self._raise(code, t, q, dq, applied if given else None)
        if not self._damped_said and self._engine.damped_t >= 0:
            self._damped_said = True
            self.warnings = (*self.warnings, damped_warning(
                float(self._engine.damped_t), float(self._engine.damped_sigma),
                self.robot.damping_threshold))
        return target.copy() if out is None else out

    # ------------------------------------------------------------------ what it holds
    @property
    def signals(self) -> dict[str, np.ndarray]:
        """The law's signals at the last instant (the UDE: D_hat, eta1, eta2, alpha1, ...),
        as logged by ``udetask run``."""
        return self.law_object.signal_layout.split(np.asarray(self._engine.signals()))

    @property
    def applied(self) -> np.ndarray:
        """U_k the law used at the last instant (U(τ) of eq. 2 unless ``tau_applied`` was
        given since)."""
        return np.asarray(self._engine.applied())

    @property
    def state(self) -> ControllerState:
        """A checkpoint (copies); assign one back to resume from it."""
        s = self._engine.get_state()
        return ControllerState(np.asarray(s["z"]), float(s["t_last"]), bool(s["started"]),
                               bool(s["have_last"]), np.asarray(s["z_last"]),
                               np.asarray(s["q_last"]), np.asarray(s["v_last"]),
                               np.asarray(s["ref_last"]).reshape(9, self.m), self._t0)

    @state.setter
    def state(self, value: ControllerState) -> None:
        nz = self.law_object.state_layout.size
        if not isinstance(value, ControllerState) or np.shape(value.z) != (nz,):
            raise StepInputError("state", f"needs a ControllerState of this controller "
                                 f"({self.name}: {nz} states)")
        self._engine.set_state(np.asarray(value.z, float), np.asarray(value.z_last, float),
                               np.asarray(value.q_last, float), np.asarray(value.v_last, float),
                               np.asarray(value.reference_last, float).ravel().tolist(),
                               value.t_last, value.started, value.have_last)
        if value.t0 != self._t0 or self._values.shape[0] == 1:
            self._t0 = value.t0
            self._tabulate(max(0, int(round((value.t_last - value.t0) * self._rate))))

    # ------------------------------------------------------------------ internals
    def _vector(self, value: Any, name: str) -> np.ndarray:
        """``value`` as a contiguous float64 array of n numbers, or StepInputError."""
        try:
            if np.iscomplexobj(value):
                raise TypeError("complex")      # (numpy would drop the imaginary part)
            array = np.ascontiguousarray(value, dtype=float)
        except (TypeError, ValueError):
            raise StepInputError(name, f"needs {self.n} numbers (one per joint: "
                                 f"{', '.join(self.joint_names)}), got {value!r}") from None
        if array.shape != (self.n,):
            raise StepInputError(name, f"needs {self.n} numbers (one per joint: "
                                 f"{', '.join(self.joint_names)}), got shape {array.shape}")
        return array

    def _check_finite(self, q: np.ndarray, dq: np.ndarray) -> None:
        for name, x in (("q0", q), ("dq0", dq)):
            bad = np.flatnonzero(~np.isfinite(x))
            if bad.size:
                raise StepInputError(f"{name}[{bad[0]}]", f"is {x[bad[0]]}; give finite "
                                     "numbers")

    def _tabulate(self, k: int) -> None:
        """The reference rows of instants k .. k + TABLE_BLOCK - 1, checked (Assumptions 2-3)
        where the run's validation did not reach; a block that reaches past where the
        reference is defined (a data file's end, a box that closes) is halved until it does
        not, so every instant inside is served (an instant beyond: StepInputError)."""
        size = TABLE_BLOCK
        while True:
            times = self._t0 + np.arange(k, k + size) * self.period
            try:
                self._values = self._table(times)
                break
            except StepInputError:
                if size == 1:
                    raise
                size //= 2
        self._base = k

    def _table(self, times: np.ndarray) -> np.ndarray:
        """The reference's rows at ``times``, or StepInputError naming ``t`` where it is not
        defined (beyond a data file, Assumptions 2-3 failing)."""
        try:
            table = self.spec.reference.table(times)
            if times[0] < 0 or times[-1] > self._checked_end:
                self.spec.reference.check_table(table, self.robot.axis_names)
        except ConfigError as exc:
            raise StepInputError("t", f"the reference is not defined there ({exc.field}: "
                                 f"{exc.detail})") from None
        return table.values

    def _row(self, t: float) -> tuple[np.ndarray, int]:
        """The table and row of the reference at t (module docstring)."""
        k = round((t - self._t0) * self._rate)
        if k >= self._base and abs(t - (self._t0 + k * self.period)) <= self._tolerance:
            i = k - self._base
            if i >= self._values.shape[0]:
                self._tabulate(k)
                i = 0
            return self._values, i
        return self._table(np.array([t])), 0

    def _raise(self, code: Any, t: float, q: np.ndarray, dq: np.ndarray,
               applied: np.ndarray | None) -> None:
        """The typed error of an engine answer."""
        C = self._codes
        i = int(self._engine.bad_index)
        joints = f"one per joint: {', '.join(self.joint_names)}"
        if code == C.NOT_RESET:
            raise StepInputError("reset", "call reset(t0, q0, dq0) with the first measurement "
                                 "before step")
        if code == C.TIME_NOT_FINITE:
            raise StepInputError("t", f"is {t}; give the instant's time in s")
        if code == C.TIME_BACKWARDS:
            last = self.state.t_last
            raise StepInputError("t", f"{t!r} is not after the previous instant {last!r} (time "
                                 "must increase; reset() to start again)")
        if code == C.Q_NOT_FINITE:
            raise StepInputError(f"q[{i}]", f"is {q[i]} ({self.joint_names[i]}); give finite "
                                 "joint angles")
        if code == C.DQ_NOT_FINITE:
            raise StepInputError(f"dq[{i}]", f"is {dq[i]} ({self.joint_names[i]}); give finite "
                                 "joint velocities")
        if code == C.APPLIED_NOT_FINITE and applied is not None:
            raise StepInputError(f"tau_applied[{i}]", f"is {applied[i]} "
                                 f"({self.joint_names[i]}); give finite torques")
        if code in (C.Q_SIZE, C.DQ_SIZE, C.APPLIED_SIZE):
            name = {C.Q_SIZE: "q", C.DQ_SIZE: "dq", C.APPLIED_SIZE: "tau_applied"}[code]
            raise StepInputError(name, f"needs {self.n} numbers ({joints})")
        if code == C.SINGULAR:
            raise ControlLawError("singular", f"t={t:.6g}: the task-space inertia J M⁻¹ Jᵀ is "
                                  "not positive definite at the measured state (singular "
                                  "Jacobian)")
        if code == C.BARRIER:
            raise ControlLawError("constraint_violated", type(self.law_object).barrier_reason(
                i, float(self._engine.bad_value), t))
        if code == C.PLUGIN_BARRIER:
            raise ControlLawError("constraint_violated", self._bridge.stop_message)
        if code == C.PLUGIN_LINALG:
            raise ControlLawError("singular", self._bridge.stop_message)
        if code == C.SINGULAR_JACOBIAN:
            raise ControlLawError("singular", singular_reason(
                float(self._engine.bad_value), float(self._engine.singular_threshold), t))
        if code == C.OUTSIDE_BOX:
            values, k = self._row(t)
            row = ReferenceSample(values[k])
            raise ControlLawError("constraint_violated", outside_box_message(
                i, self.robot.axis_names[i], float(self._engine.bad_value), -float(row.lower[i]),
                float(row.upper[i]), t) + f" (controller {self.name!r} is defined inside the "
                "box only)")
        if code == C.TAU_NOT_FINITE:
            raise ControlLawError("diverged", f"t={t:.6g}: the law's torque on joint "
                                  f"{self.joint_names[i]!r} is not finite (the state is "
                                  "unchanged; no torque was returned)")
        if code == C.TOO_FAST:
            raise ControlLawError("diverged", f"t={t:.6g}: the measured speed of joint "
                                  f"{self.joint_names[i]!r}, {abs(dq[i]):.3g}, exceeds "
                                  f"simulation.max_velocity={self._engine.max_velocity:g} "
                                  "(the state is unchanged; no torque was returned)")
        if code == C.TAU_TOO_LARGE:
            raise ControlLawError("diverged", f"t={t:.6g}: the law's torque on joint "
                                  f"{self.joint_names[i]!r}, {abs(self._engine.bad_value):.3g} "
                                  f"N m, exceeds simulation.max_torque="
                                  f"{self._engine.max_torque:g} (the state is unchanged; no "
                                  "torque was returned)")
        if code == C.STATE_NOT_FINITE:
            raise ControlLawError("diverged", f"t={t:.6g}: the law's next state z[{i}] is not "
                                  "finite (the state is unchanged; no torque was returned)")
        raise RuntimeError(f"the engine answered {code} at t={t}")
