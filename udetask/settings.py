"""The schema of a run's ``simulation:`` and ``control:`` sections: the integrator, stop and
sampled-data settings, one definition below both the config and the integrator (the config
validates them, the loop reads them)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import ConfigDict, Field, field_validator, model_validator

from udetask.strict_numbers import NumbersAreNumbers

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


#: the most RK4 steps one run may take (about 3 h of the compiled engine on the paper's arm):
#: a duration beyond it is a typo, not a simulation
MAX_STEPS = 10**9


class SimulationSettings(NumbersAreNumbers):
    """Fixed-step RK4 settings (the config's ``simulation`` section)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    duration: PositiveFloat = Field(20.0, description="simulated time, s")
    dt: PositiveFloat = Field(1e-3, description="RK4 step, s")
    log_interval: PositiveFloat = Field(0.01, description="time between logged samples, s "
                                        "(a whole multiple of dt)")
    on_violation: Literal["stop", "continue"] = Field(
        "stop", description="what a run does when the output leaves its box (controllers "
        "whose law needs a feasible output always stop)")
    on_joint_limit: Literal["stop", "warn", "ignore"] = Field(
        "warn", description="what a run does when a joint leaves its URDF position or "
        "velocity limit: stop (status joint_limit), warn (a warning of the run) or ignore; "
        "every excess is counted in the metrics either way")
    accuracy_tolerance: PositiveFloat = Field(
        1e-5, description="largest local error of one RK4 step (rad, on q and on dt·q̇), "
        "estimated every accuracy_check_every steps by comparing the step with two half steps; "
        "beyond it the run ends 'inaccurate'")
    accuracy_check_every: Annotated[int, Field(ge=1)] = Field(
        100, description="steps between two local-error estimates")
    engine: Literal["auto", "compiled"] = Field(
        "compiled", description="the loop that integrates the run: udetask has one, the "
        "compiled engine (every controller and plant; Python plugins run inside it); 'auto' "
        "is accepted and means the same")
    check_step: bool = Field(True, description="refuse a dt beyond RK4's stability limit for "
                             "the fastest closed-loop mode at the start")
    singular_threshold: PositiveFloat = Field(1e-4, description="smallest singular value of "
                                              "J below which the run stops, m/rad")
    max_velocity: PositiveFloat = Field(1e3, description="|q̇| beyond this is divergence, rad/s")
    max_torque: PositiveFloat = Field(1e7, description="|τ commanded| beyond this is "
                                      "divergence, N m")

    @field_validator("engine", mode="before")
    @classmethod
    def _one_engine(cls, value: object) -> object:
        if value == "python":
            raise ValueError("the Python loop left udetask (its numpy version is a test "
                             "oracle now); remove the key or set 'compiled'")
        return value

    @model_validator(mode="after")
    def _grid(self) -> SimulationSettings:
        ratio = self.log_interval / self.dt
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ValueError(f"simulation.log_interval ({self.log_interval:g}) must be a whole "
                             f"multiple of simulation.dt ({self.dt:g})")
        if self.dt > self.duration:
            raise ValueError("simulation.dt is longer than simulation.duration")
        if self.log_interval > self.duration:
            raise ValueError(f"simulation.log_interval ({self.log_interval:g} s) is longer "
                             f"than simulation.duration ({self.duration:g} s): the run would "
                             "log only its first sample; give a log_interval <= the duration")
        if self.duration / self.dt > MAX_STEPS:
            raise ValueError(f"simulation.duration ({self.duration:g} s) at simulation.dt "
                             f"({self.dt:g} s) is {self.duration / self.dt:.3g} steps, more than "
                             f"{MAX_STEPS:.0e}; shorten the duration or split the run")
        return self

    @property
    def steps(self) -> int:
        """Number of RK4 steps."""
        return int(round(self.duration / self.dt))

    @property
    def log_stride(self) -> int:
        """Steps between two log samples."""
        return max(1, int(round(self.log_interval / self.dt)))


class NoiseSettings(NumbersAreNumbers):
    """Standard deviations of the measurement noise on the joint angles q (rad or m) and on
    q̇ (rad/s or m/s)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    q: NonNegative = 0.0
    dq: NonNegative = 0.0


class ControlSettings(NumbersAreNumbers):
    """Sampled-data control (the config's ``control`` section).

    Without any option the controller is evaluated at every RK4 stage on the exact state (the
    paper's continuous law).  With ``period`` it runs every ``period`` seconds; ``delay`` is
    the measurement-to-torque latency; both are whole multiples of ``simulation.dt``.  The
    measurement is the state ``delay`` old, plus Gaussian ``noise`` (seeded by the config's
    ``seed``) and rounded to the encoder ``quantization``.  The torque is held between
    instants (zero-order hold) and the controller's own states advance by forward Euler at
    the control rate, z⁺ = z + period ż.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    period: PositiveFloat | None = Field(None, description="control period, s (default: "
                                         "continuous, every RK4 stage)")
    delay: NonNegative = Field(0.0, description="measurement-to-torque latency, s")
    noise: NoiseSettings = Field(default_factory=NoiseSettings)
    quantization: PositiveFloat | None = Field(None, description="encoder resolution, rad")

    @property
    def sampled(self) -> bool:
        """True when the controller runs at a fixed rate (any option set)."""
        return (self.period is not None or self.delay > 0 or self.noise.q > 0
                or self.noise.dq > 0 or self.quantization is not None)

    def steps(self, dt: float) -> tuple[int, int]:
        """(period, delay) in plant steps of ``dt`` (period 1 when only noise or delay is
        set: the controller then runs every plant step)."""
        period = 1 if self.period is None else int(round(self.period / dt))
        return max(period, 1), int(round(self.delay / dt))

    def describe(self, dt: float | None = None) -> dict[str, object]:
        """What metrics.json says of the control (``continuous`` or the sampled options);
        with ``dt``, the period the controller runs at when only delay, noise or quantization
        is set (every plant step, ``dt``)."""
        if not self.sampled:
            return {"mode": "continuous"}
        period = self.period if self.period is not None or dt is None else dt
        return {"mode": "sampled", "period": period, "delay": self.delay,
                "noise_q": self.noise.q, "noise_dq": self.noise.dq,
                "quantization": self.quantization}
