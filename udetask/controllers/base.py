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
from pydantic import BaseModel, ConfigDict, Field

from udetask.references import ReferenceSample
from udetask.robot.task_space import NO_POSTURE, TaskTerms
from udetask.vectors import as_vector

#: a positive gain given as one number for every task axis or as one number per axis
Gain = Annotated[float, Field(gt=0)] | Annotated[list[Annotated[float, Field(gt=0)]],
                                                 Field(min_length=1)]


class ControllerParams(BaseModel):
    """Base of every controller's parameters: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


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

    def error(self, angles: np.ndarray) -> np.ndarray:
        """q_ref - q, wrapped to (-π, π] on continuous joints (whose angles are equal modulo
        2π: a plain difference would jump by 2π where the angle crosses ±π)."""
        difference = self.reference - angles
        if self.continuous is None or not self.continuous.any():
            return difference
        wrapped = difference - 2 * np.pi * np.ceil((difference - np.pi) / (2 * np.pi))
        return np.where(self.continuous, wrapped, difference)

    def __post_init__(self) -> None:
        edges = None
        if self.limit_gain > 0 and self.lower is not None and self.upper is not None \
                and np.isfinite(self.lower).any():
            span = np.where(np.isfinite(self.upper - self.lower), self.upper - self.lower, 0.0)
            edges = (self.lower + self.limit_band * span, self.upper - self.limit_band * span)
        object.__setattr__(self, "_edges", edges)

    def compiled_parameters(self) -> dict[str, Any]:
        """This task's constants for the compiled loop (src/engine/posture.hpp)."""
        edges = self._edges  # type: ignore[attr-defined]
        out: dict[str, Any] = {"stiffness": self.stiffness, "damping": self.damping,
                               "reference": self.reference, "limit_gain": self.limit_gain,
                               "continuous": (np.zeros(self.reference.size)
                                              if self.continuous is None
                                              else self.continuous.astype(float)),
                               "has_edges": float(edges is not None), "hold": 0.0}
        if edges is not None:
            out["low"], out["high"] = edges
        if self.orientation is not None:
            out.update(hold=1.0, target=np.asarray(self.orientation.target).ravel(),
                       hold_stiffness=self.orientation.stiffness,
                       hold_damping=self.orientation.damping)
        return out

    def acceleration(self, terms: TaskTerms) -> np.ndarray:
        """a0 at the state of ``terms``."""
        angles = self.angles(terms.q)
        a = self.stiffness * self.error(angles) - self.damping * terms.v
        edges = self._edges  # type: ignore[attr-defined]
        if edges is not None:    # push back from the band next to each position limit
            low, high = edges
            a = a + self.limit_gain * (np.maximum(low - angles, 0.0)
                                       - np.maximum(angles - high, 0.0))
        if self.orientation is not None:
            import pinocchio as pin

            hold = self.orientation
            # what the controller applies is Nᵀ M a0, so the joints accelerate by N a0
            # (N = I - J̄ J): the orientation task is solved through J_ω N
            N = np.eye(terms.v.size) - terms.force_map.T @ terms.J
            JwN = terms.frame_jacobian[3:6] @ N
            error = pin.log3(hold.target @ terms.rotation.T)        # world frame
            omega = terms.frame_jacobian[3:6] @ terms.v
            gram = JwN @ JwN.T + 1e-6 * np.eye(3)
            pinv = JwN.T @ np.linalg.inv(gram)
            a = pinv @ (hold.stiffness * error - hold.damping * omega) + a - pinv @ (JwN @ a)
        return a

    def torque(self, terms: TaskTerms) -> np.ndarray:
        """τ0 = M a0 + C q̇ + G at the state of ``terms`` (the nominal model's).  The controller
        applies it through Nᵀ, so Nᵀ(C q̇ + G) completes the task law's J̄ᵀ-part of the
        compensation: without it gravity would act on the null-space motion uncompensated."""
        return terms.M @ self.acceleration(terms) + terms.Cv + terms.g


@dataclass(frozen=True)
class ControlSetup:
    """What a controller knows of the loop besides its parameters.

    ``field`` is where its parameters live in the config (``controller`` or
    ``compare.params.NAME``), so an error names the right place.
    """

    n_joints: int
    n_task: int
    torque_limit: np.ndarray          # U_m of eq. (2), (n,)
    posture: PostureTask | None = None
    field: str = "controller"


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
        for b in blocks:
            w = b.width
            width = self.m if w == "m" else self.n if w == "n" else w(self) if callable(w) else w
            if not isinstance(width, (int, np.integer)) or width < 0:
                raise TypeError(f"{type(self).__name__}: block {b.name!r} has width {w!r}")
            out.append((b.name, int(width)))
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
        return self.setup.posture.torque(terms)

    def posture_for_kernel(self, terms: TaskTerms) -> np.ndarray:
        """τ0 for a compiled kernel: an empty array stands for "no posture term"."""
        posture = self.posture_torque(terms)
        return NO_POSTURE if posture is None else posture
