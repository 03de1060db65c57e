"""The controller contract: what every controller declares and gives the simulation.

A controller is a :class:`Controller` subclass that declares

* ``name`` (its registry key), ``label`` and ``color`` (tables and figures);
* ``Params``, a pydantic :class:`ControllerParams` model whose defaults are the paper's
  Table II: the config validates a controller's parameters with it, field by field;
* ``state_blocks`` and ``signal_blocks``: named blocks of its internal state z and of the
  signals it logs, each with a width (a number, ``"m"`` task axes, ``"n"`` joints, or a
  function of the controller).  The state size, the default initial state (zeros), the
  logged column names and the offsets its compiled kernel uses all follow from them;
* :meth:`Controller.compute`: the commanded torque and ż for one state.

The simulation integrates z with the arm's (q, q̇) and, at log samples, asks for the signals;
a signal that was not declared is a :class:`~udetask.errors.ContractError`, not dropped.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Annotated, Any, ClassVar, Generic, NamedTuple, TypeVar, cast

import numpy as np
from pydantic import ConfigDict, Field, field_validator

from udetask.engine import core, typed
from udetask.errors import ContractError
from udetask.references import ReferenceSample
from udetask.robot.task_space import TaskTerms
from udetask.strict_numbers import NumbersAreNumbers
from udetask.vectors import as_vector

#: a positive gain given as one number for every task axis or as one number per axis
Gain = Annotated[float, Field(gt=0)] | Annotated[list[Annotated[float, Field(gt=0)]],
                                                 Field(min_length=1)]


#: the magnitudes a controller's nonzero number may have: a gain's reciprocal, square and
#: fourth power stay finite (r1 = 1e-300 made the UDE's 1/(2 r1²) infinite, a traceback)
PARAMETER_RANGE = (1e-50, 1e50)


class ControllerParams(NumbersAreNumbers):
    """Base of every controller's parameters: unknown keys are errors, values are frozen,
    and every nonzero number lies within :data:`PARAMETER_RANGE` in magnitude."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*")
    @classmethod
    def _in_range(cls, value: Any) -> Any:
        low, high = PARAMETER_RANGE

        def check(x: Any, where: str) -> None:
            if isinstance(x, (list, tuple)):
                for i, item in enumerate(x):
                    check(item, f"{where}[{i}]")
            elif isinstance(x, (int, float)) and not isinstance(x, bool) and x != 0 \
                    and not low <= abs(x) <= high:
                raise ValueError(f"{where + ' = ' if where else ''}{x:g} is outside the "
                                 f"magnitudes a controller parameter may have, {low:g} to "
                                 f"{high:g} (its reciprocal or powers would not be finite)")

        check(value, "")
        return value


@dataclass(frozen=True)
class OrientationHold:
    """Hold the end-effector orientation ``target`` (a rotation matrix, world frame)."""

    target: np.ndarray
    stiffness: float = 2500.0
    damping: float = 100.0


@dataclass(frozen=True)
class PostureTask:
    """The null-space secondary task, at the acceleration level (robosuite's operational-space
    controller does the same):

        a0 = K_p (q_ref - q) - K_d q̇ + a_limits,   τ0 = M(q) a0 + C q̇ + G,   applied as Nᵀ τ0,

    (q_ref - q taken modulo 2π on continuous joints: :meth:`error`),

    so the posture's closed-loop modes, s² + K_d s + K_p, do not depend on link inertia (a
    torque-level K_d on a light wrist is stiff enough to break explicit RK4 at dt = 1e-3).
    ``a_limits`` pushes joints back when they come within ``limit_band`` (a fraction of their
    range) of a URDF position limit.  With ``orientation`` the initial end-effector
    orientation is held first: the joints move by N a0 (N = I - J̄ J, what survives Nᵀ), so
    a0 = (J_ω N)⁺ (K_o e_R - D_o ω) + (I - (J_ω N)⁺ J_ω N) a_posture, the posture acting in
    what is left.
    """

    stiffness: float
    damping: float
    reference: np.ndarray  # (n,) joint angles
    angles: Callable[[np.ndarray], np.ndarray]  # q -> joint angles (n,)
    lower: np.ndarray | None = None           # (n,) position limits, ±inf where none
    upper: np.ndarray | None = None
    limit_band: float = 0.1
    limit_gain: float = 0.0
    orientation: OrientationHold | None = None
    continuous: np.ndarray | None = None      # (n,) True for continuous joints

    def __post_init__(self) -> None:
        edges = None
        if self.limit_gain > 0 and self.lower is not None and self.upper is not None \
                and np.isfinite(self.lower).any():
            span = np.where(np.isfinite(self.upper - self.lower), self.upper - self.lower, 0.0)
            edges = (self.lower + self.limit_band * span, self.upper - self.limit_band * span)
        object.__setattr__(self, "_edges", edges)

    def compiled_parameters(self) -> Any:
        """This task's constants as the engine's ``Posture`` (src/engine/posture.hpp)."""
        edges = self._edges  # type: ignore[attr-defined]
        n = self.reference.size
        fields: dict[str, Any] = {
            "stiffness": float(self.stiffness), "damping": float(self.damping),
            "reference": np.asarray(self.reference, float),
            "limit_gain": float(self.limit_gain),
            "continuous": (np.zeros(n) if self.continuous is None
                           else np.asarray(self.continuous, float)),
            "has_edges": edges is not None, "hold": self.orientation is not None}
        if edges is not None:
            fields["low"], fields["high"] = (np.asarray(e, float) for e in edges)
        if self.orientation is not None:
            fields.update(target=np.asarray(self.orientation.target, float),
                          hold_stiffness=float(self.orientation.stiffness),
                          hold_damping=float(self.orientation.damping))
        return typed("Posture", **fields)

    def torque(self, terms: TaskTerms, robot: Any) -> np.ndarray:
        """τ0 = M a0 + C q̇ + G at the state of ``terms`` (the nominal model's), computed by
        the engine on ``robot``'s model.  The controller applies it through Nᵀ, so Nᵀ(C q̇ + G)
        completes the task law's J̄ᵀ-part of the compensation: without it gravity would act on
        the null-space motion uncompensated."""
        held = self.__dict__.get("_compiled")      # the struct, built once (not pickled)
        if held is None:
            held = self.compiled_parameters()
            object.__setattr__(self, "_compiled", held)
        return np.asarray(core().posture_torque(robot.arm, held, terms))

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "_compiled"}



@dataclass(frozen=True)
class ControlSetup:
    """What a controller knows of the loop besides its parameters.

    ``robot`` is the arm's nominal model; ``field`` is where its parameters live in the config
    (``controller`` or ``compare.params.NAME``), so an error names the right place.
    """

    n_joints: int
    n_task: int
    torque_limit: np.ndarray          # U_m of eq. (2), (n,)
    posture: PostureTask | None = None
    field: str = "controller"
    #: the nominal model (a :class:`~udetask.robot.model.Robot`): a compiled law and the
    #: posture term are evaluated by the engine on it
    robot: Any = None


class BarrierBroken(Exception):
    """Raised by a controller whose law is undefined at the current state (a barrier crossed).

    The simulation stops with status ``constraint_violated`` and this reason.
    """


class ControlOutput(NamedTuple):
    """A controller's answer for one state: commanded torque and internal-state derivative.

    ``signals`` maps declared signal names to values; it is filled only when asked for.
    """

    torque: np.ndarray
    state_derivative: np.ndarray
    signals: dict[str, np.ndarray] | None = None


Width = int | str | Callable[[Any], int]


@dataclass(frozen=True)
class Block:
    """A named block of a controller's state or signals; ``width`` is a number, ``"m"`` (one
    per task axis), ``"n"`` (one per joint) or a function of the controller."""

    name: str
    width: Width = "m"
    doc: str = ""


class Layout:
    """Resolved blocks: each name's start and width in one flat vector."""

    def __init__(self, blocks: Sequence[tuple[str, int]]) -> None:
        names = [b for b, _ in blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"block names repeat: {names}")
        self.widths = {name: int(w) for name, w in blocks}
        self.starts: dict[str, int] = {}
        offset = 0
        for name, w in blocks:
            self.starts[name] = offset
            offset += int(w)
        self.size = offset
        #: the starts as an array, in declaration order (what compiled kernels take)
        self.offsets = np.array([self.starts[n] for n in names], dtype=np.int64)

    @property
    def names(self) -> list[str]:
        """Block names in declaration order."""
        return list(self.widths)

    def slice(self, name: str) -> slice:
        """Where block ``name`` lives in the flat vector."""
        start = self.starts[name]
        return slice(start, start + self.widths[name])

    def split(self, vector: np.ndarray) -> dict[str, np.ndarray]:
        """The flat ``vector`` as {name: view} (blocks of width 0 left out)."""
        return {n: vector[self.slice(n)] for n, w in self.widths.items() if w > 0}


P = TypeVar("P", bound=ControllerParams)


class Controller(ABC, Generic[P]):
    """A task-space tracking controller with an internal state z (module docstring)."""

    name: ClassVar[str] = ""
    label: ClassVar[str] = ""
    color: ClassVar[str] = ""
    Params: ClassVar[type[ControllerParams]] = ControllerParams
    state_blocks: ClassVar[tuple[Block, ...]] = ()
    signal_blocks: ClassVar[tuple[Block, ...]] = ()
    #: True when the control law is undefined outside the constraint box (a barrier or NSDF):
    #: the run must stop at a violation whatever ``simulation.on_violation`` says.
    needs_feasible_output: ClassVar[bool] = False

    #: the name of this class's law in the compiled engine (src/engine/controllers), set only
    #: by a class whose compute() the engine reproduces; a subclass that overrides compute,
    #: initial_state or compiled_parameters runs its own Python law inside the compiled loop
    #: (udetask.sim.plugins), one that overrides none of them runs this compiled law
    compiled_law: ClassVar[str | None] = None

    def __init__(self, setup: ControlSetup, params: P | None = None) -> None:
        self.setup = setup
        self.params: P = params if params is not None else cast(P, self.Params())
        self.m = setup.n_task
        self.n = setup.n_joints

    # ------------------------------------------------------------------ layouts
    def _resolve(self, blocks: Sequence[Block]) -> Layout:
        out = []
        what = f"controller {self.name!r} ({type(self).__name__})"
        for b in blocks:
            w = b.width
            try:
                width = (self.m if w == "m" else self.n if w == "n"
                         else w(self) if callable(w) else w)
            except Exception as exc:     # the plugin's width function: its bug, named
                raise ContractError(f"{what}: the width of block {b.name!r} raised "
                                    f"{type(exc).__name__}: {exc}") from exc
            if isinstance(width, bool) or not isinstance(width, (int, np.integer)) \
                    or width < 0:
                raise ContractError(f"{what}: block {b.name!r} has width {width!r}; a width "
                                    "is a whole number >= 0, 'm', 'n' or a function of the "
                                    "controller giving one")
            out.append((b.name, int(width)))
        names = [name for name, _ in out]
        if len(set(names)) != len(names):
            raise ContractError(f"{what}: block names repeat: {names}")
        return Layout(out)

    @cached_property
    def state_layout(self) -> Layout:
        """The declared state blocks, resolved for this arm."""
        return self._resolve(self.state_blocks)

    @cached_property
    def signal_layout(self) -> Layout:
        """The declared signal blocks, resolved for this arm."""
        return self._resolve(self.signal_blocks)

    def state_size(self) -> int:
        """Length of the internal state z."""
        return self.state_layout.size

    def signal_names(self) -> dict[str, int]:
        """Names and widths of the signals :meth:`compute` logs (width-0 blocks left out)."""
        return {k: w for k, w in self.signal_layout.widths.items() if w > 0}

    def initial_state(self, terms: TaskTerms, ref: ReferenceSample) -> np.ndarray:
        """z(0), given the terms and the reference at t = 0 (default: zeros)."""
        return np.zeros(self.state_size())

    @abstractmethod
    def compute(self, t: float, terms: TaskTerms, ref: ReferenceSample, state: np.ndarray,
                want_signals: bool = False) -> ControlOutput:
        """Commanded torque τ and ż at time t."""

    # ------------------------------------------------------------------ helpers
    def per_axis(self, *names: str) -> tuple[np.ndarray, ...]:
        """The gains ``names`` as arrays of length m (one number stands for every axis);
        a wrong length names ``<setup.field>.<name>``."""
        return tuple(as_vector(getattr(self.params, name), self.m,
                               f"{self.setup.field}.{name}", "one per task axis")
                     for name in names)

    def posture_torque(self, terms: TaskTerms) -> np.ndarray | None:
        """The null-space posture τ0, for arms with more joints than task axes."""
        if self.setup.posture is None or self.n == self.m:
            return None
        return self.setup.posture.torque(terms, self._robot())

    def _robot(self) -> Any:
        robot = self.setup.robot
        if robot is None:
            raise ContractError(f"controller {self.name!r} was set up without its robot "
                                "(ControlSetup.robot): the engine evaluates its terms on it")
        return robot

    @staticmethod
    def barrier_reason(axis: int, value: float, t: float) -> str:
        """Why the run stops where the law's barrier is crossed on task axis ``axis``."""
        return f"a barrier of the control law is crossed on axis {axis + 1} ({value:.4g}) at " \
               f"t={t:.4g}"


def law_layout(controller: Controller) -> Any:
    """The engine's ``LawLayout`` of ``controller``: its declared state and signal blocks
    and U_m of eq. (2)."""
    states, signals = controller.state_layout, controller.signal_layout
    return typed("LawLayout", state_offsets=[int(o) for o in states.offsets],
                 signal_offsets=[int(o) for o in signals.offsets], state_size=states.size,
                 signal_size=signals.size,
                 torque_limit=np.asarray(controller.setup.torque_limit, float).ravel())


class CompiledController(Controller[P]):
    """A built-in controller: its law is the engine's (src/engine/controllers), reached through
    :meth:`compiled_parameters`, the engine's typed struct of this law's constants.
    :meth:`compute` and :meth:`initial_state` call it, so a Python subclass's
    ``super().compute(...)`` runs the compiled law on the terms it is given; in a simulation a
    subclass that overrides nothing runs the compiled law inside the compiled loop."""

    @abstractmethod
    def compiled_parameters(self) -> Any:
        """This law's constants as the engine's struct (``UDEParams``, ...)."""

    def _law(self) -> Any:
        law = self.__dict__.get("_engine_law")
        if law is None:
            robot = self._robot()
            posture = self.setup.posture
            law = core().Law(robot.arm, self.compiled_parameters(), law_layout(self),
                             posture.compiled_parameters()
                             if posture is not None and self.n > self.m else None)
            self.__dict__["_engine_law"] = law
        return law

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "_engine_law"}

    def initial_state(self, terms: TaskTerms, ref: ReferenceSample) -> np.ndarray:
        """z(0) of the compiled law at the terms of t = 0."""
        return np.asarray(self._law().initial_state(terms), float)

    def compute(self, t: float, terms: TaskTerms, ref: ReferenceSample, state: np.ndarray,
                want_signals: bool = False) -> ControlOutput:
        """τ and ż of the compiled law at ``terms`` (its posture term included); a crossed
        barrier raises :class:`BarrierBroken`."""
        tau, _applied, zdot, sig, axis, value = self._law().compute(
            t, terms, np.ascontiguousarray(ref.row, dtype=float),
            np.ascontiguousarray(state, dtype=float), want_signals)
        if axis >= 0:
            raise BarrierBroken(self.barrier_reason(axis, value, t))
        return ControlOutput(tau, zdot, self.signal_layout.split(sig) if want_signals else None)
