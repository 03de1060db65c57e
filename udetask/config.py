"""The run configuration: a YAML file validated by pydantic before anything is simulated.

Every error becomes one :class:`ConfigError` naming the dotted field and the fix, controller
parameters included: ``controller.c1`` and ``compare.params.idcsmc.Kp`` are validated by the
controller's own ``Params`` model as part of the config.  Relative paths in the file are
relative to the file's folder.  :mod:`udetask.spec` turns a validated config into a resolved
run specification (robot loaded, vectors at their lengths, assumptions checked).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from udetask.errors import (
    ConfigError,
    ControllerError,
    UnknownKeyError,
    UnknownParameterError,
    resolved_or_refused,
)
from udetask.settings import ControlSettings, SimulationSettings
from udetask.strict_numbers import NumbersAreNumbers
from udetask.yamlsafe import MAX_BYTES, YAMLInputError, load_bytes, load_text

Expr = str | float
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]

#: how validation finds a controller: ``controllers(name, field)`` is the class registered as
#: ``name`` (its ``Params`` a pydantic model of the controller's parameters), or raises a
#: :class:`ControllerError` naming ``field``.  The caller of :func:`load_config` or
#: :func:`config_from_dict` must pass it: the schema sits below the controllers and imports
#: none of them (:mod:`udetask.loading` binds the registry, ``get_controller``, for the
#: callers above both).
ControllerLookup = Callable[[str, str], Any]


def _controllers_of(info: ValidationInfo) -> ControllerLookup:
    """The lookup the caller passed to validation (pydantic's validation context)."""
    lookup = (info.context or {}).get("controllers")
    if lookup is None:
        raise TypeError("a Config is validated with a controller lookup: use load_config or "
                        "config_from_dict(..., controllers=...) (udetask.loading binds the "
                        "registry), not Config.model_validate alone")
    return lookup


class _Strict(NumbersAreNumbers):
    model_config = ConfigDict(extra="forbid")


class BaseConfig(_Strict):
    """Where the arm's base stands in the world: position (m) and roll-pitch-yaw (rad).
    Gravity stays -z of the world, so a planar URDF drawn in x-y can work in a vertical plane."""

    position: list[FiniteFloat] = Field(default=[0.0, 0.0, 0.0], min_length=3, max_length=3)
    rpy: list[FiniteFloat] = Field(default=[0.0, 0.0, 0.0], min_length=3, max_length=3)


class RobotConfig(_Strict):
    """Which arm: a URDF path or an example-robot-data name, and its end-effector frame."""

    urdf: str | None = None
    name: str | None = None
    end_effector: str | None = None
    package_dirs: list[str] = Field(default_factory=list)
    locked_joints: dict[str, FiniteFloat] = Field(default_factory=dict)
    base: BaseConfig | None = None
    damping_threshold: PositiveFloat = 1e-2
    damping: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1e-3
    urdf_sha256: Annotated[str, Field(pattern=r"^[0-9a-fA-F]{64}$")] | None = Field(
        None, description="the URDF's sha256 (of robot.urdf, or of the bundled arm's file): "
        "when given, the file must have it; a results folder's config.yaml records it")
    _read_sha256: str | None = PrivateAttr(default=None)   # what the run read (spec sets it)

    @model_validator(mode="after")
    def _one_source(self) -> RobotConfig:
        if (self.urdf is None) == (self.name is None):
            raise ValueError("give exactly one of robot.urdf (a path) or robot.name "
                             "(see `udetask robots`)")
        return self


class PostureConfig(_Strict):
    """Null-space posture task for arms with more joints than task axes, at the acceleration
    level: a0 = stiffness (q_ref - q) - damping q̇ (1/s², 1/s), τ0 = M a0 through Nᵀ."""

    stiffness: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 400.0
    damping: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 40.0
    q: list[FiniteFloat] | None = None  # default: the initial joint angles
    limit_avoidance: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 100.0
    limit_band: Annotated[float, Field(gt=0, lt=0.5, allow_inf_nan=False)] = 0.1


class OrientationGains(_Strict):
    """Gains of ``task.orientation: hold`` (1/s², 1/s)."""

    stiffness: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 2500.0
    damping: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 100.0


class TaskConfig(_Strict):
    """Task axes (a subset of the world x, y, z of the end-effector) and the task origin."""

    axes: list[Literal["x", "y", "z"]] = Field(min_length=1, max_length=3)
    origin: list[FiniteFloat] | None = None
    posture: PostureConfig = Field(default_factory=PostureConfig)
    orientation: Literal["free", "hold"] = "free"
    orientation_gains: OrientationGains = Field(default_factory=OrientationGains)


class WaypointsConfig(_Strict):
    """Waypoints of a data reference: ``values[k]`` (one per task axis) at ``time[k]``."""

    time: list[FiniteFloat] = Field(min_length=2, description="s, strictly increasing")
    values: list[list[FiniteFloat]] = Field(min_length=2)


class DataReferenceConfig(_Strict):
    """y_d or a constraint function from data (:mod:`udetask.data_reference`): the columns of
    a CSV, npz or parquet ``file`` against its ``time`` column, or ``waypoints``, interpolated
    by a spline (quintic or cubic) whose exact derivatives feed the controller.  The run sees
    S(t / time_scale) + offset."""

    file: str | None = Field(None, description="relative to the config file's folder")
    columns: list[str] | None = Field(None, min_length=1, description="one per task axis")
    time: str = "t"
    waypoints: WaypointsConfig | None = None
    interpolation: Literal["quintic", "cubic"] = "quintic"
    extrapolate: Literal["hold", "error"] = "error"
    time_scale: PositiveFloat = Field(1.0, description="s in τ = t / s: 2 plays the data at "
                                      "half speed")
    offset: FiniteFloat | list[FiniteFloat] = Field(0.0, description="added to the values "
                                                    "(one number or one per column)")
    sha256: Annotated[str, Field(pattern=r"^[0-9a-fA-F]{64}$")] | None = Field(
        None, description="the file's sha256: when given, the file must have it")
    _read_sha256: str | None = PrivateAttr(default=None)   # what the run read (spec sets it)

    @model_validator(mode="after")
    def _one_source(self, info: ValidationInfo) -> DataReferenceConfig:
        field = (info.context or {}).get("field", "reference")
        if (self.file is None) == (self.waypoints is None):
            raise ConfigError(field, "give exactly one of file (with columns) or waypoints")
        if self.file is not None and self.columns is None:
            raise ConfigError(f"{field}.columns", f"is required with {field}.file: name the "
                              "file's column of each task axis")
        for name in ("columns", "sha256"):
            if self.file is None and getattr(self, name) is not None:
                raise ConfigError(f"{field}.{name}", "belongs to a file, not to waypoints")
        return self


class ReferenceConfig(_Strict):
    """y_d(t) and the constraint functions: -lower_i(t) <= y_i <= upper_i(t); each a list of
    expressions of t or a data reference (:class:`DataReferenceConfig`)."""

    desired: Annotated[list[Expr], Field(min_length=1)] | DataReferenceConfig
    lower: Annotated[list[Expr], Field(min_length=1)] | DataReferenceConfig = Field(
        description="F_i1(t) > 0")
    upper: Annotated[list[Expr], Field(min_length=1)] | DataReferenceConfig = Field(
        description="F_i2(t) > 0")

    @model_validator(mode="before")
    @classmethod
    def _data_references(cls, data: Any) -> Any:
        """A mapping is a data reference, validated on its own so an error names
        ``reference.NAME.KEY`` (not the branches of the union)."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        for name in ("desired", "lower", "upper"):
            if isinstance(data.get(name), dict):
                try:
                    data[name] = DataReferenceConfig.model_validate(
                        data[name], context={"field": f"reference.{name}"})
                except ValidationError as exc:
                    raise format_validation_error(exc, DataReferenceConfig,
                                                  f"reference.{name}") from None
        return data

    def data_parts(self) -> dict[str, DataReferenceConfig]:
        """The parts given as data references, by name."""
        return {name: part for name in ("desired", "lower", "upper")
                if isinstance(part := getattr(self, name), DataReferenceConfig)}


def _sha256_or_none(path: Path) -> str | None:
    """The sha256 of a data reference's file, None when it cannot be read now."""
    from udetask.data_reference import file_sha256

    try:
        return file_sha256(path)
    except OSError:
        return None


class InitialConfig(_Strict):
    """Initial state: output position y(0) (solved by IK from ``seed``) or joint angles q."""

    position: list[FiniteFloat] | None = None
    q: list[FiniteFloat] | None = None
    seed: list[FiniteFloat] | None = None
    velocity: list[FiniteFloat] | None = None

    @model_validator(mode="after")
    def _one_start(self) -> InitialConfig:
        if (self.position is None) == (self.q is None):
            raise ValueError("give exactly one of initial.position (task output) or initial.q "
                             "(joint angles)")
        return self


class ScaledUncertainty(_Strict):
    """The paper's section 4.1: true M, C, G = inertia M0, coriolis C0, gravity G0."""

    type: Literal["scaled"] = "scaled"
    inertia: PositiveFloat = 0.9
    coriolis: FiniteFloat = 0.8
    gravity: FiniteFloat = 0.9


class InertialUncertainty(_Strict):
    """Physically consistent: link masses and inertias scaled (optionally CoM shifted).

    ``mass_spread`` > 0 multiplies each body's scale by a factor drawn uniformly from
    [1 - spread, 1 + spread] with the config's ``seed`` (Monte Carlo studies).
    """

    type: Literal["inertial"]
    mass_scale: PositiveFloat | list[PositiveFloat] = 0.9
    mass_spread: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0
    com_shift: list[FiniteFloat] | None = None


class FrictionConfig(_Strict):
    """Joint friction of the true arm, unknown to the controller: τ_f = b q̇ + f_c tanh(q̇/v_s)
    (viscous ``b`` and smoothed Coulomb ``f_c``; ``smoothing`` is v_s).  ``from_urdf`` adds the
    URDF's ``<dynamics damping friction>`` per joint (Pinocchio reads them)."""

    viscous: NonNegative | list[NonNegative] = 0.0
    coulomb: NonNegative | list[NonNegative] = 0.0
    smoothing: PositiveFloat | list[PositiveFloat] = Field(
        0.01, description="v_s of tanh(q̇/v_s), rad/s (one for every joint, or one per joint)")
    from_urdf: bool = False


def mujoco_term_set(value: Any) -> bool:
    """Whether a ``plant.mujoco`` value adds anything (armature or damping not all zero,
    ``urdf_dynamics`` true): a value of zeros is the default, whatever its shape."""
    values = value if isinstance(value, (list, tuple)) else [value]
    return any(bool(v) for v in values)


class MujocoConfig(_Strict):
    """What MuJoCo adds when it is the true arm (``plant.engine: mujoco``): rotor
    ``armature`` and viscous ``damping`` per joint, and the URDF's own ``<dynamics>`` with
    ``urdf_dynamics``."""

    armature: NonNegative | list[NonNegative] = 0.0
    damping: NonNegative | list[NonNegative] = 0.0
    urdf_dynamics: bool = False


class ActuatorConfig(_Strict):
    """First-order actuators: τ̇_a = clip((U(τ) - τ_a)/time_constant, ±rate_limit)."""

    time_constant: PositiveFloat = Field(description="T_a of the lag, s")
    rate_limit: PositiveFloat | list[PositiveFloat] | None = Field(
        None, description="largest |dτ_a/dt| per joint, N m/s (none: unlimited)")


class PlantConfig(_Strict):
    """The true arm: model error, external disturbance τ_d(t), saturation limits U_m."""

    uncertainty: Annotated[ScaledUncertainty | InertialUncertainty,
                           Field(discriminator="type")] = Field(default_factory=ScaledUncertainty)
    disturbance: list[Expr] | None = None
    torque_limit: PositiveFloat | list[PositiveFloat] | None = None
    friction: FrictionConfig | None = None
    actuator: ActuatorConfig | None = None
    engine: Literal["pinocchio", "mujoco"] = Field(
        "pinocchio", description="who computes the true arm's dynamics: Pinocchio (the scaled "
        "or inertial plant) or MuJoCo (an independent implementation; pip install "
        "'udetask[mujoco]')")
    mujoco: MujocoConfig = Field(default_factory=MujocoConfig)

    @model_validator(mode="after")
    def _each_term_once(self) -> PlantConfig:
        """``plant.mujoco`` reaches only the MuJoCo plant (on Pinocchio's it changed nothing,
        without a word), and the URDF's ``<dynamics>`` are applied once: by MuJoCo
        (``urdf_dynamics``) or by udetask's friction (``from_urdf``), not by both."""
        given = sorted(name for name in self.mujoco.model_fields_set     # (a resolved dump
                       if mujoco_term_set(getattr(self.mujoco, name)))        # has all)
        if self.engine != "mujoco" and given:
            raise ConfigError(f"plant.mujoco.{given[0]}", "applies to the MuJoCo plant only; "
                              "set plant.engine: mujoco, or leave plant.mujoco out (on "
                              "Pinocchio's plant: plant.friction, with from_urdf for the "
                              "URDF's <dynamics>)")
        if self.engine == "mujoco" and self.mujoco.urdf_dynamics and \
                self.friction is not None and self.friction.from_urdf:
            raise ConfigError("plant.friction.from_urdf", "and plant.mujoco.urdf_dynamics "
                              "both apply the URDF's <dynamics damping friction>: it would "
                              "count twice; keep one of them")
        return self


class ControllerConfig(BaseModel):
    """``name`` picks the controller; every other key is one of its parameters, validated by
    that controller's ``Params`` model (see :meth:`Config.params_for`)."""

    model_config = ConfigDict(extra="allow", defer_build=True)
    name: str = "ude"


class MetricsConfig(_Strict):
    """Where the MAX columns of Table III start."""

    max_error_after: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 2.0


class CompareConfig(_Strict):
    """Controllers of ``udetask compare`` and their parameters (Table II)."""

    controllers: list[str] = Field(default=["ude", "adaptive_nn", "idcsmc"], min_length=1)
    params: dict[str, dict[str, Any]] = Field(default_factory=dict)
    # every controller runs its whole duration unless its own law breaks (the UDE's NSDF
    # at the box, the NN's BLF): violations are counted, as the paper's comparison needs
    on_violation: Literal["stop", "continue"] = "continue"
    reference_controller: str = "ude"   # the "improvement of the proposed controller" rows

    @model_validator(mode="after")
    def _compared_once_with_the_reference(self, info: ValidationInfo) -> CompareConfig:
        """Each controller is compared once, and the controller of the improvement rows,
        (other - reference) / other, is one of them."""
        check_controller_names(self.controllers, "compare.controllers", indexed=True)
        if info.context is not None:  # a config's section (the defaults are checked as one)
            controllers = _controllers_of(info)
            for i, name in enumerate(self.controllers):   # a typo is named before the ref.
                controllers(name, f"compare.controllers[{i}]")
        ref = self.reference_controller
        if ref not in self.controllers:
            close = difflib.get_close_matches(ref, self.controllers, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError("compare.reference_controller", f"{ref!r} is not one of "
                              f"compare.controllers ({', '.join(self.controllers)}); {hint}"
                              "the improvement rows of Table III compare against it")
        return self


def check_controller_names(names: list[str], field: str, *, indexed: bool) -> None:
    """Refuse an empty or repeated controller name in ``names``, naming ``field`` (the
    config's ``compare.controllers[i]`` when ``indexed``, else an option such as
    ``--controllers``)."""
    for i, name in enumerate(names):
        where = f"{field}[{i}]" if indexed else field
        if not name.strip():
            raise ConfigError(where, "an empty controller name; give names such as ude, "
                              "adaptive_nn, idcsmc")
        if name in names[:i]:
            raise ConfigError(where, f"{name!r} is listed twice; compare each controller once")


class NormalDraw(_Strict):
    """A normal distribution: each of mean and std one number or one per element."""

    mean: FiniteFloat | list[FiniteFloat]
    std: Annotated[float, Field(ge=0, allow_inf_nan=False)] | list[
        Annotated[float, Field(ge=0, allow_inf_nan=False)]]


class Variation(_Strict):
    """How one config value varies in a campaign: exactly one of ``uniform: [low, high]``,
    ``normal: {mean, std}``, ``choice: [...]`` (random) or ``grid: [...]`` (every value, the grids
    combined as a Cartesian product).  ``size`` draws a vector of that many independent values
    (a number, ``joints`` or ``axes``); bounds, mean and std may also be given per element."""

    uniform: list[FiniteFloat | list[FiniteFloat]] | None = Field(None, min_length=2,
                                                                   max_length=2)
    normal: NormalDraw | None = None
    choice: list[Any] | None = Field(None, min_length=1)
    grid: list[Any] | None = Field(None, min_length=1, max_length=10000)
    size: Annotated[int, Field(ge=1, le=1000)] | Literal["joints", "axes"] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> Variation:
        kinds = [k for k in ("uniform", "normal", "choice", "grid") if getattr(self, k)]
        if len(kinds) != 1:
            raise ValueError("give exactly one of uniform, normal, choice, grid (got "
                             f"{', '.join(kinds) or 'none'})")
        if self.uniform is not None:
            low, high = (np.atleast_1d(np.asarray(b, float)) for b in self.uniform)
            if low.shape != high.shape and low.size != 1 and high.size != 1:
                raise ValueError("uniform bounds must have the same length")
            if np.any(np.broadcast_to(low, np.broadcast_shapes(low.shape, high.shape))
                      > np.broadcast_to(high, np.broadcast_shapes(low.shape, high.shape))):
                raise ValueError("uniform: [low, high] needs low <= high")
        if self.size is not None and (self.choice is not None or self.grid is not None):
            raise ValueError("size applies to uniform and normal draws only")
        return self

    @property
    def kind(self) -> str:
        """uniform, normal, choice or grid."""
        return next(k for k in ("uniform", "normal", "choice", "grid") if getattr(self, k))


class KeepConfig(_Strict):
    """Which runs of a campaign keep their whole results folder (the summary has them all)."""

    worst: Annotated[int, Field(ge=0, le=1000)] = 5
    metric: str = Field("max_error", description="a metric of metrics.json: the worst runs "
                        "have its largest value (the largest over axes for a vector; the "
                        "smallest for min_constraint_margin)")
    failed: bool | Annotated[int, Field(ge=0)] = Field(
        50, description="folders of runs that did not end ok: true (all), false, or at most N")


class CampaignConfig(_Strict):
    """A Monte Carlo campaign or a parameter sweep (``udetask campaign``)."""

    runs: Annotated[int, Field(ge=1, le=1_000_000)] = 1
    seed: Annotated[int, Field(ge=0)] = Field(
        0, description="run i's draws and seed derive from this and i alone (>= 0)")
    controllers: list[str] | None = Field(None, min_length=1, description="every sample is run "
                                          "with each of these (default: controller.name)")
    vary: dict[str, Variation] = Field(default_factory=dict)
    keep: KeepConfig = Field(default_factory=KeepConfig)

    @field_validator("vary")
    @classmethod
    def _keys(cls, v: dict[str, Variation]) -> dict[str, Variation]:
        for key in v:
            parts = key.split(".")
            if not all(p.isidentifier() for p in parts):
                raise ValueError(f"{key!r} is not a dotted config key such as "
                                 "plant.uncertainty.inertia")
            if parts[0] == "campaign":
                raise ValueError(f"{key!r}: a campaign cannot vary its own section")
        return v


def _check_dotted_keys(keys: Any, section: str) -> None:
    """Every key a dotted config key, none inside the ``tune`` or ``campaign`` section."""
    for key in keys:
        parts = key.split(".")
        if not all(p.isidentifier() for p in parts):
            raise ValueError(f"{key!r} is not a dotted config key such as controller.c1")
        if parts[0] in ("tune", "campaign"):
            raise ValueError(f"{key!r}: {section} cannot set the {parts[0]} section")


class TuneRange(_Strict):
    """One tuned value: a number in ``[low, high]``, sampled uniformly, or uniformly in its
    logarithm with ``log: true`` (for gains that span decades); ``integer: true`` for a
    whole-number parameter (a count of nodes, an order), whole bounds included."""

    low: FiniteFloat
    high: FiniteFloat
    log: bool = False
    integer: bool = False

    @model_validator(mode="after")
    def _a_range(self) -> TuneRange:
        if self.low > self.high:
            raise ValueError(f"low ({self.low:g}) is above high ({self.high:g}): swap them")
        if self.low == self.high:
            raise ValueError(f"an empty range (low = high = {self.low:g}): widen it, or fix "
                             "the value in the config instead of tuning it")
        if self.log and self.low <= 0:
            raise ValueError(f"log: true needs low > 0 (got {self.low:g}); give a positive "
                             "low or drop log")
        if self.integer and not (self.low.is_integer() and self.high.is_integer()):
            raise ValueError(f"integer: true needs whole bounds (got [{self.low:g}, "
                             f"{self.high:g}])")
        return self


class TunePlants(_Strict):
    """The plants every trial runs on: a campaign's ``vary`` block, drawn ``runs`` times per
    grid point from ``tune.seed`` (once per study: common random numbers)."""

    runs: Annotated[int, Field(ge=1, le=100_000)] = 20
    vary: dict[str, Variation] = Field(default_factory=dict)

    @field_validator("vary")
    @classmethod
    def _keys(cls, v: dict[str, Variation]) -> dict[str, Variation]:
        _check_dotted_keys(v, "tune.plants.vary")
        return v


class TuneObjective(_Strict):
    """One objective: ``maximize: METRIC`` or ``minimize: METRIC`` (exactly one)."""

    maximize: str | None = None
    minimize: str | None = None

    @model_validator(mode="after")
    def _one_direction(self) -> TuneObjective:
        if (self.maximize is None) == (self.minimize is None):
            raise ValueError("give exactly one of maximize: METRIC or minimize: METRIC")
        return self

    @property
    def direction(self) -> Literal["maximize", "minimize"]:
        """maximize or minimize."""
        return "maximize" if self.maximize is not None else "minimize"

    @property
    def metric(self) -> str:
        """The metric, e.g. ``ok_rate`` or ``max_error.q95``."""
        return self.maximize if self.maximize is not None else str(self.minimize)


class TuneBound(_Strict):
    """A constraint's bound: ``max`` (upper) and/or ``min`` (lower); a plain number is a
    ``max``."""

    min: FiniteFloat | None = None
    max: FiniteFloat | None = None

    @model_validator(mode="before")
    @classmethod
    def _number_is_max(cls, data: Any) -> Any:
        return {"max": data} if isinstance(data, (int, float)) and not isinstance(data, bool) \
            else data

    @model_validator(mode="after")
    def _some_bound(self) -> TuneBound:
        if self.min is None and self.max is None:
            raise ValueError("give max (an upper bound), min (a lower bound) or a number")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min ({self.min:g}) is above max ({self.max:g})")
        return self


class TuneConfig(_Strict):
    """Gains tuned over many plants (``udetask tune``; :mod:`udetask.tune`)."""

    seed: Annotated[int, Field(ge=0)] = Field(0, description="the plants and the sampler "
                                              "derive from it")
    sampler: Literal["tpe", "cmaes", "random", "nsga2"] = "tpe"
    trials: Annotated[int, Field(ge=1, le=100_000)] = Field(
        30, description="trials in the study in all (--trials)")
    params: dict[str, TuneRange] = Field(min_length=1)
    plants: TunePlants = Field(default_factory=TunePlants)
    objective: list[TuneObjective] = Field(
        default_factory=lambda: [TuneObjective(maximize="ok_rate"),
                                 TuneObjective(minimize="max_error.q95")],
        min_length=1, description="in order of priority (nsga2: a Pareto front)")
    constraints: dict[str, TuneBound] = Field(default_factory=dict)
    pruner: Literal["bound", "median", "none"] | None = Field(
        None, description="default: bound when ok_rate is maximised first, else none")
    rounds: Annotated[int, Field(ge=1, le=1000)] = Field(
        4, description="the plants run in this many rounds; pruning acts between rounds")

    @field_validator("params")
    @classmethod
    def _param_keys(cls, v: dict[str, TuneRange]) -> dict[str, TuneRange]:
        _check_dotted_keys(v, "tune.params")
        return v


class Config(_Strict):
    """A whole run."""

    robot: RobotConfig
    task: TaskConfig
    reference: ReferenceConfig
    initial: InitialConfig
    plant: PlantConfig = Field(default_factory=PlantConfig)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    simulation: SimulationSettings = Field(default_factory=SimulationSettings)
    control: ControlSettings = Field(default_factory=ControlSettings)
    metrics: MetricsConfig = Field(default_factory=MetricsConfig)
    compare: CompareConfig = Field(default_factory=CompareConfig)
    campaign: CampaignConfig | None = None
    tune: TuneConfig | None = None
    parameters: dict[str, FiniteFloat] = Field(
        default={}, description="named numbers the expressions of t may use (a campaign or "
        "--set parameters.NAME=... varies them)")
    seed: int = 0

    @field_validator("parameters")
    @classmethod
    def _parameter_names(cls, v: dict[str, float]) -> dict[str, float]:
        import unicodedata

        from udetask.expressions import FUNCTIONS, NAMES, NOT_SMOOTH

        for name in v:
            if not name.isidentifier() or name.startswith("_"):
                raise ValueError(f"parameter name {name!r} must be a plain identifier")
            if unicodedata.normalize("NFKC", name) != name:   # as expressions read names
                raise ValueError(f"parameter name {name!r} reads as "
                                 f"{unicodedata.normalize('NFKC', name)!r} in an expression "
                                 "(Unicode NFKC); write it so")
            if name in NAMES or name in FUNCTIONS or name in NOT_SMOOTH:
                raise ValueError(f"parameter name {name!r} is taken by the expression grammar")
        return v

    @field_validator("seed")
    @classmethod
    def _seed(cls, v: int) -> int:
        if v < 0:
            raise ValueError("seed must be a non-negative integer")
        return v

    # set by load_config, not part of the file
    _base_dir: Path = PrivateAttr(default=Path("."))
    _params: dict[str, BaseModel] = PrivateAttr(default_factory=dict)
    _controllers: ControllerLookup | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _control_grid(self) -> Config:
        """control.period and control.delay are whole multiples of simulation.dt."""
        dt = self.simulation.dt
        duration = self.simulation.duration
        for name in ("period", "delay"):
            value = getattr(self.control, name)
            if value is None or value == 0:
                continue
            if value > duration:     # a bound before any buffer is sized by value / dt
                raise ConfigError(f"control.{name}", f"{value:g} s is longer than "
                                  f"simulation.duration ({duration:g} s); give a shorter one")
            ratio = value / dt
            if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
                raise ConfigError(f"control.{name}", f"{value:g} s must be a whole multiple "
                                  f"of simulation.dt ({dt:g} s)")
        return self

    @model_validator(mode="after")
    def _controller_params(self, info: ValidationInfo) -> Config:
        """Every controller named anywhere, with its parameters, validated by its own model
        (found by the lookup the caller passed): errors name ``controller.X`` or
        ``compare.params.NAME.X``."""
        self._controllers = controllers = _controllers_of(info)
        params: dict[str, BaseModel] = {}
        main = self.controller.name
        params[main] = _validate_params(controllers, main,
                                        dict(self.controller.model_extra or {}),
                                        "controller", "controller.name")
        for name, values in self.compare.params.items():
            field = f"compare.params.{name}"
            if name == main and values:
                raise ControllerError(field, f"{name!r} is also controller.name: give its "
                                      "parameters once, under controller")
            if name != main:
                if not isinstance(values, dict):
                    raise ConfigError(field, "must be a mapping of parameter names to values")
                params[name] = _validate_params(controllers, name, values, field, field)
        for i, name in enumerate(self.compare.controllers):
            if name not in params:
                params[name] = _validate_params(controllers, name, {},
                                                f"compare.params.{name}",
                                                f"compare.controllers[{i}]")
        self._params = params
        return self

    def params_for(self, name: str) -> Any:
        """The validated parameters of controller ``name`` (its ``Params`` model): the
        ``controller`` section when it names it, else ``compare.params[name]``, else its
        defaults (Table II)."""
        if name not in self._params:
            if self._controllers is None:
                raise TypeError("this Config was not validated with a controller lookup "
                                "(load_config or config_from_dict)")
            self._params[name] = _validate_params(self._controllers, name, {},
                                                  f"compare.params.{name}", "--controller")
        return self._params[name]

    @property
    def base_dir(self) -> Path:
        """The folder relative paths in the file are relative to."""
        return self._base_dir

    def resolve(self, path: str) -> Path:
        """A path from the file, relative to the file's folder."""
        p = Path(path).expanduser()
        return p if p.is_absolute() else (self.base_dir / p)

    def dump(self) -> dict[str, Any]:
        """The fully resolved config as plain data (for ``config.yaml`` in a results folder):
        every default filled in and every path absolute, so it runs from any folder."""
        data = self.model_dump(mode="json")
        robot = data["robot"]
        if robot.get("urdf"):
            robot["urdf"] = str(resolved_or_refused(self.resolve(robot["urdf"]), "robot.urdf"))
        robot["package_dirs"] = [
            str(resolved_or_refused(self.resolve(d), f"robot.package_dirs[{i}]"))
            for i, d in enumerate(robot["package_dirs"])]
        robot["urdf_sha256"] = (self.robot.urdf_sha256.lower() if self.robot.urdf_sha256
                                else self.robot._read_sha256)    # the model the run used
        for name, part in self.reference.data_parts().items():   # which data the run used
            if part.file is not None:
                path = resolved_or_refused(self.resolve(part.file), f"reference.{name}.file")
                data["reference"][name]["file"] = str(path)
                given = part.sha256.lower() if part.sha256 else None
                data["reference"][name]["sha256"] = (given or part._read_sha256
                                                     or _sha256_or_none(path))
        return data

    def dump_for(self, controller: str) -> dict[str, Any]:
        """:meth:`dump` with the ``controller`` section set to ``controller`` and every one
        of its parameters (defaults filled in): the config that reruns exactly this run."""
        data = self.dump()
        main = self.controller.name
        if controller != main:   # the config's own controller keeps its parameters
            data["compare"]["params"][main] = self.params_for(main).model_dump(mode="json")
        data["controller"] = {"name": controller,
                              **self.params_for(controller).model_dump(mode="json")}
        data["compare"]["params"].pop(controller, None)
        return data


# --------------------------------------------------------------------------- loading
def _members(ann: Any) -> list[type[BaseModel]]:
    args = getattr(ann, "__args__", ()) or ()
    return [a for a in (ann, *args) if isinstance(a, type) and issubclass(a, BaseModel)]


def _model_at(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The pydantic model that owns the field at ``loc`` (for 'did you mean')."""
    current: Any = model
    pending: list[type[BaseModel]] = []
    for part in loc:
        if pending:  # a discriminated union: the next part is the tag
            tagged = [c for c in pending if "type" in c.model_fields
                      and part in (getattr(c.model_fields["type"].annotation, "__args__", ()))]
            if tagged:
                current, pending = tagged[0], []
                continue
            current, pending = pending[0], []
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return None
        fld = current.model_fields.get(str(part))
        if fld is None:
            return current
        members = _members(fld.annotation)
        if not members:
            return current
        if len(members) > 1:
            pending = members
        current = members[0]
    return current if isinstance(current, type) else None


def _loc_name(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("scaled", "inertial", "float", "int", "str", "bool") \
                or any(c in str(part) for c in "[-"):
            continue  # pydantic union tags (field names have neither '[' nor '-')
        else:
            out += ("." if out else "") + str(part)
    return out


def format_validation_error(exc: ValidationError, root: type[BaseModel] = BaseModel,
                            prefix: str = "", error: type[ConfigError] = ConfigError, *,
                            unknown: type[UnknownKeyError] = UnknownKeyError,
                            unknown_key: str = "unknown key") -> ConfigError:
    """The first pydantic error as a one-line :class:`ConfigError` with a fix; ``prefix`` is
    the dotted path of ``root`` in the config (``controller``, ``compare.params.idcsmc``).
    A key ``root`` does not have is an ``unknown`` (an :class:`UnknownKeyError`) saying
    ``unknown_key`` and the closest valid key; any other error is an ``error``."""
    errors = exc.errors()
    head = tuple(errors[0].get("loc", ()))[:1]
    # the branches of a union (a number or a list) fail together: the deepest error is the
    # one about the value actually given (an element of the list, say)
    err = max((e for e in errors if tuple(e.get("loc", ()))[:1] == head),
              key=lambda e: len(e.get("loc", ())))
    loc = tuple(err.get("loc", ()))
    name = _loc_name(loc)
    name = f"{prefix}.{name}" if prefix and name else (prefix or name)
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        owner = _model_at(root, loc[:-1])
        valid = sorted(owner.model_fields) if owner else []
        close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.5)
        hint = f"did you mean {close[0]!r}?" if close else f"valid keys: {', '.join(valid)}"
        return unknown(name, f"{unknown_key}; {hint}")
    if kind == "missing":
        return error(name, "is required but missing; add it to the config")
    if kind == "number":           # a boolean or text for a number (udetask.strict_numbers)
        where = str(err["ctx"]["where"])
        name = f"{name}.{where}" if name else where
        return error(name.replace(".[", "["), str(err["ctx"]["why"]))
    msg = err.get("msg", "invalid value").replace("Value error, ", "")
    got = err.get("input")
    if kind in ("finite_number",):
        msg = "must be a finite number"
    if not isinstance(got, (dict, list)) and kind not in ("value_error",):
        msg = f"{msg} (got {got!r})"
    return error(name, msg)


def _validate_params(controllers: ControllerLookup, name: str, values: dict[str, Any],
                     prefix: str, name_field: str) -> Any:
    """``values`` validated by controller ``name``'s Params (errors under ``prefix``)."""
    cls = controllers(name, name_field)
    try:
        return cls.Params.model_validate(values)
    except ValidationError as exc:
        raise format_validation_error(exc, cls.Params, prefix, ControllerError,
                                      unknown=UnknownParameterError,
                                      unknown_key=f"not a parameter of {name!r}") from None


def set_value(data: dict[str, Any], key: str, value: Any, field: str = "--set") -> None:
    """Set the dotted ``key`` of nested dict ``data`` to the plain ``value``."""
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ConfigError(field, f"{key!r} is an empty key")
    node = data
    for p in parts[:-1]:
        nxt = node.get(p)
        if nxt is None:
            nxt = node[p] = {}
        if not isinstance(nxt, dict):
            raise UnknownKeyError(field, f"{'.'.join(parts[:-1])} is not a section")
        node = nxt
    node[parts[-1]] = value


def set_dotted(data: dict[str, Any], assignment: str) -> None:
    """Apply ``a.b.c=value`` (value parsed as YAML) to nested dict ``data``."""
    if "=" not in assignment:
        raise ConfigError("--set", f"{assignment!r} is not key=value, e.g. simulation.dt=1e-4")
    key, raw = assignment.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ConfigError("--set", f"{assignment!r} has an empty key")
    try:
        value = load_text(raw) if raw.strip() else ""
    except YAMLInputError as exc:
        raise ConfigError("--set", f"{assignment!r}: {exc}") from None
    except yaml.YAMLError:
        value = raw
    set_value(data, key, value)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML mapping; syntax errors name the line and column."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_BYTES:       # before reading it (a sparse 1 GB file)
            raise ConfigError(str(path), f"is larger than {MAX_BYTES // 1024} KiB; a config "
                              "is a small text file")
    except (OSError, RuntimeError):
        pass                                      # said below, as "not found"
    if not path.is_file():
        raise ConfigError(str(path), "config file not found; check the path")
    try:
        data = load_bytes(path.read_bytes())
    except YAMLInputError as exc:
        raise ConfigError(str(path), str(exc)) from None
    except OSError as exc:
        raise ConfigError(str(path), f"cannot be read ({exc.strerror})") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        raise ConfigError(str(path), f"YAML syntax error at {where}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), f"YAML error: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), "must be a YAML mapping with robot, task, reference, ... "
                          "sections")
    return data


def load_config(path: str | Path, overrides: list[str] | tuple[str, ...] = (), *,
                controllers: ControllerLookup) -> Config:
    """Read, override and validate a config file (controllers found by ``controllers``;
    :func:`udetask.loading.load_config` passes udetask's registry)."""
    data = read_yaml(path)
    for item in overrides:
        set_dotted(data, item)
    return config_from_dict(data, base_dir=Path(path).resolve().parent, controllers=controllers)


def config_from_dict(data: dict[str, Any], base_dir: Path = Path("."), *,
                     controllers: ControllerLookup) -> Config:
    """Validate plain data as a :class:`Config` (relative paths against ``base_dir``;
    controllers found by ``controllers``; :func:`udetask.loading.config_from_dict` passes
    udetask's registry)."""
    if controllers is None:
        raise TypeError("config_from_dict needs the controller lookup (controllers=...)")
    try:
        cfg = Config.model_validate(data, context={"controllers": controllers})
    except ValidationError as exc:
        raise format_validation_error(exc, Config) from None
    cfg._base_dir = Path(base_dir)
    return cfg
