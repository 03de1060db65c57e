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
class PostureTask:
    """Null-space posture torque τ0 = -K_p (q - q_ref) - K_d q̇, applied through Nᵀ."""

    stiffness: float
    damping: float
    reference: np.ndarray  # (n,) joint angles
    angles: Callable[[np.ndarray], np.ndarray]  # q -> joint angles (n,)

    def torque(self, terms: TaskTerms) -> np.ndarray:
        """τ0 at the state of ``terms``."""
        return -self.stiffness * (self.angles(terms.q) - self.reference) - self.damping * terms.v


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
