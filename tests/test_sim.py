"""The RK4 loop: fourth-order convergence through the real simulation, saturation, stops."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from conftest import DATA, load

from udetask.config import config_from_dict
from udetask.controllers.base import Controller, ControllerParams, ControlOutput, register
from udetask.scenario import build_scenario


class SpringParams(ControllerParams):
    stiffness: float = 3.0


@register
class SpringController(Controller):
    """τ = -k θ, with a decaying internal state ż = -z: a known closed-form solution."""

    name = "test_spring"
    Params: ClassVar = SpringParams

    def state_size(self) -> int:
        return 1

    def initial_state(self, terms, ref):
        return np.ones(1)

    def compute(self, t, terms, ref, state, want_signals=False):
        angle = np.arctan2(terms.q[1], terms.q[0]) if terms.q.size == 2 else terms.q
        return ControlOutput(-self.params.stiffness * np.atleast_1d(angle), -state)


def _oscillator(dt: float, duration: float = 2.0):
    cfg = config_from_dict({
        "robot": {"urdf": str(DATA / "onelink.urdf"), "end_effector": "tip"},
        "task": {"axes": ["x"]},
        "reference": {"desired": ["0"], "lower": ["10"], "upper": ["10"]},
        "initial": {"q": [0.5]},
        "plant": {"uncertainty": {"type": "scaled", "inertia": 1, "coriolis": 1, "gravity": 1},
                  "torque_limit": [1e6]},
        "controller": {"name": "test_spring"},
        "simulation": {"duration": duration, "dt": dt, "log_interval": dt},
    })
    res = build_scenario(cfg).run()
    assert res.status == "ok"
    inertia = 0.05 + 1.0 * 0.5**2          # izz + m r² about the joint
    omega = np.sqrt(3.0 / inertia)
    exact = 0.5 * np.cos(omega * res.time)
    return np.max(np.abs(res.series["q"][:, 0] - exact))


def test_rk4_is_fourth_order():
    errors = [_oscillator(dt) for dt in (0.04, 0.02, 0.01)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.8), (errors, orders)
    assert np.all(orders < 4.3), (errors, orders)


def test_applied_torque_never_exceeds_the_limits():
    res = build_scenario(load("twolink.yaml", "simulation.duration=0.5")).run()
    limit = np.array([15.0, 5.0])
    cmd, app = np.abs(res.series["tau_cmd"]), np.abs(res.series["tau_applied"])
    assert np.all(cmd.max(axis=0) > limit)          # the start does saturate...
    assert np.all(app <= limit + 1e-12)             # ...and U(τ) keeps within U_m
    np.testing.assert_array_equal(app[cmd <= limit], cmd[cmd <= limit])


def test_literal_ude_input_winds_up_and_stops_with_a_reason():
    res = build_scenario(load("twolink.yaml", "controller.ude_input=commanded",
                              "simulation.duration=2")).run()
    assert res.status in ("diverged", "singular", "constraint_violated")
    assert res.reason and res.t_end < 1.0
    assert len(res.time) > 10                       # the prefix is kept
    assert np.all(np.isfinite(res.series["y"]))


def test_default_ude_input_keeps_the_constraints_through_saturation():
    res = build_scenario(load("twolink.yaml", "simulation.duration=1.0")).run()
    m = res.metrics()
    assert m["status"] == "ok" and m["constraint_violations"] == 0
    assert m["min_constraint_margin"] > 0


@pytest.mark.parametrize("status_key", ["status", "reason", "t_end", "rms_error", "max_error",
                                        "constraint_violations", "min_constraint_margin",
                                        "tau_commanded_max", "tau_applied_max", "wall_time_s"])
def test_metrics_have_the_documented_keys(status_key):
    res = build_scenario(load("twolink.yaml", "simulation.duration=0.05")).run()
    assert status_key in res.metrics()


def test_a_diverging_run_stops_with_the_reason_and_a_finite_prefix():
    # c2 = 3000 is too stiff for RK4 at dt = 1e-3: the commanded torque explodes
    res = build_scenario(load("twolink.yaml", "simulation.duration=2",
                              "controller.c2=3000")).run()
    assert res.status == "diverged", res.reason
    assert "max_torque" in res.reason and 0 < res.t_end < 1
    assert len(res.time) >= 3 and np.all(np.isfinite(res.series["tau_cmd"]))
    m = res.metrics()
    assert np.all(np.isfinite(m["rms_error"]))
