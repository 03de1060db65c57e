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

``python examples/custom_controller.py`` runs it on 6 s of the paper's case beside the paper's
controller, as the contrast the paper is about: the PI-D compensates only the nominal model, so
the external disturbance τ_d and the model error are left to its gains; its tracking error
grows beyond the few millimetres by which the desired path clears the box, and nothing in its
law sees the bound, so it leaves the box (``constraint_violated``).  Without τ_d it stays
inside.  The UDE controller estimates the lumped disturbance (eqs. 34-36) and keeps the output
inside through the NSDF (eqs. 7-17): on the same plant it ends ``ok``.  The script prints the
three runs and the numbers behind that explanation.
"""

import textwrap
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


CONFIG = Path(__file__).resolve().parent.parent / "configs" / "twolink.yaml"
# the config's controller section holds the UDE's gains: the plugin's go under
# compare.params, validated by TaskPIParams as the config loads
CASE = ["simulation.duration=6", "simulation.on_violation=continue",
        "compare.params.task_pi={ki: 50}"]


def run(controller, *overrides):
    """One run of the paper's case (6 s) with ``controller``."""
    return resolve(load_config(CONFIG, [*CASE, *overrides]), controller).run()


def clearance(result):
    """The smallest distance from the desired path to the box's edge, m (every axis)."""
    yd, low, high = (result.series[k] for k in ("yd", "bound_lower", "bound_upper"))
    return float(np.min(np.minimum(high - yd, yd - low)))


def line(title, result):
    m = result.metrics()
    outside = f"{m.constraint_violations} samples outside the box"
    why = f"; {m.reason}" if m.reason else ""
    return (f"  {title:<28s} {m.status:<20s} MAX error (t > {m.max_error_after:g} s) "
            f"{1000 * max(m.max_error):5.2f} mm, {outside}{why}")


if __name__ == "__main__":
    pid = run("task_pi")
    calm = run("task_pi", "plant.disturbance=[0, 0]")
    ude = run("ude")
    print("6 s of the paper's case (configs/twolink.yaml):")
    print(line("task_pi (this plugin)", pid))
    print(line("task_pi without τ_d", calm))
    print(line("ude (the paper's UDE+NSDF)", ude))
    worst = 1000 * max(pid.metrics().max_error)
    tau_d = ", ".join(load_config(CONFIG, CASE).plant.disturbance)
    print(textwrap.fill(
        f"The desired path passes {1000 * clearance(pid):.1f} mm from the box's edge.  The "
        f"PI-D compensates only the nominal model: τ_d = [{tau_d}] N m and the model error "
        f"are left to its gains, which leave errors up to {worst:.1f} mm, and no term of its "
        f"law sees the bound.  Without τ_d its error is "
        f"{1000 * max(calm.metrics().max_error):.1f} mm.  The UDE controller estimates the "
        f"lumped disturbance (eqs. 34-36) and the NSDF (eqs. 7-17) keeps the output inside "
        f"its box: {1000 * max(ude.metrics().max_error):.2f} mm, "
        f"{ude.metrics().constraint_violations} samples outside.", width=95))
