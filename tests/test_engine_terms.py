"""The closed loop's lighter task-space passes (src/engine/terms.hpp without the Coriolis
matrix: C q̇ from one RNEA, Λ̇ẋ from Ṁu computed in O(n)) against the full terms (Pinocchio's
Coriolis matrix, what a Python plugin reads and what the numpy oracle reproduces), at random
states of every shipped arm: every quantity to 1e-12."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load

from udetask.spec import resolve

ARMS = ["twolink.yaml", "panda.yaml", "ur5.yaml", "ur10.yaml", "z1.yaml", "so101.yaml"]
FIELDS = ("M", "M_inv", "Cv", "g", "J", "J_dot", "x", "task_inertia", "task_inertia_inv",
          "force_map", "vec", "frame_jacobian", "rotation")


@pytest.mark.parametrize("config", ARMS)
def test_the_lighter_passes_give_the_full_terms(config):
    robot = resolve(load(config, "simulation.duration=0.05")).robot
    rng = np.random.default_rng(23)
    low = np.where(np.isfinite(robot.position_lower), robot.position_lower, -np.pi)
    high = np.where(np.isfinite(robot.position_upper), robot.position_upper, np.pi)
    worst = 0.0
    for _ in range(20):
        q = robot.configuration(rng.uniform(low, high))
        v = rng.normal(0.0, 1.5, robot.n)
        full, light = robot.workspace(), robot.workspace()
        try:
            robot.arm.evaluate(q, v, full, coriolis_matrix=True)
        except np.linalg.LinAlgError:
            continue                          # a singular draw: nothing to compare
        robot.arm.evaluate(q, v, light, coriolis_matrix=False)
        for name in FIELDS:
            a, b = np.asarray(getattr(light, name)), np.asarray(getattr(full, name))
            scale = max(1.0, float(np.max(np.abs(b))))
            error = float(np.max(np.abs(a - b))) / scale
            assert error <= 1e-12, (config, name, error)
            worst = max(worst, error)
        assert (light.sigma_min, light.damped) == (full.sigma_min, full.damped)
        assert not light.C.any()              # C itself is not formed on this path
        assert full.C.any()
    assert worst > 0.0 or config == "twolink.yaml"   # the paths differ in rounding, or agree


def test_the_lighter_passes_are_what_a_compiled_run_uses():
    # a run with the built-in law (lighter passes) and the same run through a Python law that
    # only calls the built-in one (full terms, C formed for the plugin) agree to rounding
    from udetask.controllers.ude import UDEController

    spec = resolve(load("panda.yaml", "simulation.duration=0.3"))
    fast = spec.run()

    class Same(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            return super().compute(t, terms, ref, state, want_signals)

    plugin = resolve(load("panda.yaml", "simulation.duration=0.3"))
    plugin.controller.__class__ = Same
    slow = plugin.run()
    assert (fast.law, slow.law) == ("compiled", "python")
    for key, series in fast.series.items():
        np.testing.assert_allclose(series, slow.series[key], rtol=1e-9, atol=1e-9, err_msg=key)
