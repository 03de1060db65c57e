"""What the recorder logs: the true lumped disturbance D_x of eqs. (3), (5) is taken from
U(τ), the input the UDE works from, also when actuator dynamics make the torque on the
joints lag behind it."""

from __future__ import annotations

import numpy as np
from conftest import load

from udetask.spec import resolve


def test_the_logged_disturbance_is_taken_from_the_saturated_command_with_actuators():
    spec = resolve(load("twolink.yaml", "simulation.duration=0.5",
                        "plant.actuator={time_constant: 0.005}"))
    res = spec.run()
    assert res.status == "ok", res.reason
    robot, plant = spec.robot, spec.plant
    terms = robot.workspace()
    limit = plant.torque_limit
    gaps = []
    for k in range(0, res.time.size, 7):
        t = res.time[k]
        q = robot.configuration(res.series["q"][k])
        v = res.series["dq"][k]
        robot.evaluate(q, v, terms)
        tau_a = res.series["tau_applied"][k]
        a, _ = plant.respond(terms, tau_a, plant.disturbance_table(np.array([t]))[0])
        command = np.clip(res.series["tau_cmd"][k], -limit, limit)
        D = terms.M @ a + terms.Cv + terms.g - command                       # eq. (3)
        np.testing.assert_allclose(res.series["Dx"][k], terms.force_map @ D,  # eq. (5)
                                   rtol=1e-9, atol=1e-9)
        gaps.append(np.abs(tau_a - command).max())
    assert max(gaps) > 1e-3        # the lag is there: τ_a is not U(τ)
