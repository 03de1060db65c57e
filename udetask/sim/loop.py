"""One closed-loop run: robot -> controller -> U(τ) -> plant, integrated by fixed-step RK4.

State: the arm's configuration q (nq, on Pinocchio's configuration manifold, so continuous
joints stored as (cos, sin) work), its velocity q̇ (n), the controller's internal state z and
the actuators' torque τ_a (with actuator dynamics).  Each RK4 stage makes one evaluation of the
task-space terms (shared by controller and plant), one of the control law, one saturation and
one of the plant; stage configurations are ``integrate(q_k, c h k_v)`` with the increments
taken in the tangent space at q_k: for the revolute and prismatic joints of fixed-base arms
(commutative groups) this is classical RK4.  The loop is the compiled engine's
(:mod:`udetask.sim.compiled`, ``src/engine/closed_loop.hpp``); its numpy oracle is in
``tests/oracles/loop.py``.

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
``joint_limit_exceeded``.  A step that needed the damped task-space inverse is recorded as a
warning of the run.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from udetask.controllers.base import Controller
from udetask.interrupts import request_interrupt
from udetask.plant.base import Plant
from udetask.references import Reference
from udetask.results.result import SimResult
from udetask.robot.model import Robot
from udetask.settings import ControlSettings, SimulationSettings

__all__ = ["Simulation", "request_interrupt"]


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

    def run(self, progress: Callable[[float], None] | None = None) -> SimResult:
        """Integrate from t = 0 to ``duration`` in the compiled loop
        (:func:`udetask.sim.compiled.run_compiled`); never raises for a failed run."""
        from udetask.sim.compiled import run_compiled

        return run_compiled(self, progress)
