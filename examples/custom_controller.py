"""A third-party controller in one file: the whole controller contract.

A controller declares

* ``name`` (how a config picks it), ``label`` and ``color`` (tables and figures);
* ``Params``: a pydantic model of its parameters with defaults and descriptions; a config
  validates ``controller.kp`` (or ``compare.params.task_pi.kp``) with it, field by field;
* ``state_blocks`` / ``signal_blocks``: named blocks of its internal state and of the signals it
  logs, with widths ("m" task axes, "n" joints, a number, or a function of the controller).
  The state size, the default initial state, the offsets and the logged column names follow;
* ``compute``: the commanded torque and the state derivative at one state.

This one is a task-space PI-D with gravity and Coriolis compensation and an integral state,

    F = Λ (ÿ_d + K_d (ẏ_d - ẏ) + K_p e + K_i ∫e) + μ + g_x,   e = y_d - y,   τ = Jᵀ F (+ Nᵀ τ0)

Registered with ``@register`` here; a package would list it under the entry-point group
``udetask.controllers`` instead::

    [project.entry-points."udetask.controllers"]
    task_pi = "my_package.task_pi:TaskPI"

Run it on the paper's case with ``python examples/custom_controller.py``.
"""

from pathlib import Path

import numpy as np
from pydantic import Field

from udetask import load_config, resolve
from udetask.controllers import (
    Block,
    Controller,
    ControllerParams,
    ControlOutput,
    Gain,
    register,
)


class TaskPIParams(ControllerParams):
    """Gains of the task-space PI-D (one number for every axis, or one per axis)."""

    kp: Gain = Field(400.0, description="position gain, 1/s²")
    kd: Gain = Field(40.0, description="velocity gain, 1/s")
    ki: Gain = Field(100.0, description="integral gain, 1/s³")


@register
class TaskPI(Controller[TaskPIParams]):
    """Task-space PI-D with model compensation (an example plugin)."""

    name = "task_pi"
    label = "Task-space PI-D"
    color = "tab:purple"
    Params = TaskPIParams
    state_blocks = (Block("integral", "m", doc="∫ e dt"),)
    signal_blocks = (Block("error", "m", doc="e = y_d - y"), Block("task_force", "m"))

    def __init__(self, setup, params=None):
        super().__init__(setup, params)
        self.kp, self.kd, self.ki = self.per_axis("kp", "kd", "ki")   # arrays of length m

    def compute(self, t, terms, ref, state, want_signals=False):
        error = ref.yd - terms.x
        integral = state[self.state_layout.slice("integral")]
        accel = (ref.yd_ddot + self.kd * (ref.yd_dot - terms.x_dot) + self.kp * error
                 + self.ki * integral)
        force = terms.task_inertia @ accel + terms.task_coriolis + terms.task_gravity
        tau = terms.joint_torque(force, self.posture_torque(terms))
        zdot = np.zeros_like(state)
        zdot[self.state_layout.slice("integral")] = error
        signals = {"error": error, "task_force": force} if want_signals else None
        return ControlOutput(tau, zdot, signals)


if __name__ == "__main__":
    config = Path(__file__).resolve().parent.parent / "configs" / "twolink.yaml"
    # the config's controller section holds the UDE's gains: the plugin's go under
    # compare.params, validated by TaskPIParams as the config loads
    cfg = load_config(config, ["simulation.duration=6", "simulation.on_violation=continue",
                               "compare.params.task_pi={ki: 50}"])
    m = resolve(cfg, "task_pi").run().metrics()
    print(f"task_pi: {m.status}, RMS {m.rms_error}, MAX(t>{m.max_error_after:g}s) "
          f"{m.max_error}, violations {m.constraint_violations}")
