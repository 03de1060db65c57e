"""The two reconstructed baselines: tracking, bounded weights, the IDCSMC estimate."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load

from udetask.spec import resolve

CALM = ("plant.disturbance=null", "simulation.duration=4",
        # a start on the desired trajectory's neighbourhood, well inside the box
        "initial.position=[0.01, 0.19]")


@pytest.mark.parametrize("name", ["adaptive_nn", "idcsmc", "ude"])
def test_every_controller_tracks_a_reachable_trajectory_without_disturbance(name):
    res = resolve(load("twolink.yaml", *CALM), name).run()
    m = res.metrics()
    assert m.status == "ok", m.reason
    assert max(m.max_error) < 5e-3, m.max_error
    assert m.constraint_violations == 0


def test_nn_weights_stay_bounded():
    res = resolve(load("twolink.yaml", "simulation.duration=6",
                                  "simulation.on_violation=continue"), "adaptive_nn").run()
    w = res.series["weight_norm"][:, 0]
    assert np.all(np.isfinite(w))
    late = res.time > 3
    assert w.max() < 50
    # σ-modification: the norm does not keep growing over the last seconds
    assert w[late][-1] < 1.5 * w[late][0] + 1.0


def test_idcsmc_estimate_converges_to_a_constant_disturbance():
    """Exact model, constant τ_d: d̂ must converge to τ_d (the quoted law cancels -d̂)."""
    tau_d = [1.5, -0.7]
    res = resolve(load(
        "twolink.yaml", "plant.uncertainty.inertia=1", "plant.uncertainty.coriolis=1",
        "plant.uncertainty.gravity=1", f"plant.disturbance={tau_d}",
        "plant.torque_limit=[1e4,1e4]", "simulation.duration=6", "simulation.on_violation=continue",
        "initial.position=[0.01, 0.19]"), "idcsmc").run()
    assert res.t_end == 6.0, res.reason      # IDCSMC has no constraint handling: it may touch
    d_hat = res.series["d_hat"]
    late = res.time > 4
    np.testing.assert_allclose(d_hat[late].mean(axis=0), tau_d, atol=0.05)
    assert np.abs(d_hat[late] - tau_d).max() < 0.2


def test_baselines_take_per_axis_gains():
    ctrl = resolve(load("twolink.yaml", "compare.params.idcsmc={Kp: [100, 50], Kd: 20}"),
                   "idcsmc").controller
    np.testing.assert_array_equal(ctrl.Kp, [100, 50])
    np.testing.assert_array_equal(ctrl.Kd, [20, 20])
