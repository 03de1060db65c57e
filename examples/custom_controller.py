"""A third-party controller: task-space PD plus gravity and Coriolis compensation, as a plugin.

A new controller is one class: its parameters (a pydantic model), the size and initial value
of its internal state, and ``compute`` returning the torque and the state derivative.  Here it
is registered with ``@register``; a package would list it under the entry-point group
``udetask.controllers`` instead.  Run it on the paper's case with

    python examples/custom_controller.py
"""

from pathlib import Path
from typing import ClassVar

import numpy as np

from udetask import load_config, resolve
from udetask.controllers import Controller, ControllerParams, ControlOutput, register


class TaskPDParams(ControllerParams):
    kp: float = 400.0
    kd: float = 40.0


@register
class TaskPD(Controller):
    """F = Λ (ÿ_d + K_d (ẏ_d - ẏ) + K_p (y_d - y)) + μ + g_x,  τ = Jᵀ F (no state)."""

    name = "task_pd"
    Params: ClassVar = TaskPDParams

    def state_size(self) -> int:
        return 0

    def initial_state(self, terms, ref):
        return np.zeros(0)

    def compute(self, t, terms, ref, state, want_signals=False):
        p = self.params
        accel = ref.yd_ddot + p.kd * (ref.yd_dot - terms.x_dot) + p.kp * (ref.yd - terms.x)
        force = terms.task_inertia @ accel + terms.task_coriolis + terms.task_gravity
        return ControlOutput(terms.joint_torque(force, self.posture_torque(terms)),
                             np.zeros(0))


if __name__ == "__main__":
    config = Path(__file__).resolve().parent.parent / "configs" / "twolink.yaml"
    cfg = load_config(config, ["simulation.duration=6", "simulation.on_violation=continue"])
    m = resolve(cfg, "task_pd").run().metrics()
    print(f"task_pd: {m['status']}, RMS {m['rms_error']}, MAX(t>2s) {m['max_error']}, "
          f"violations {m['constraint_violations']}")
