"""The step-size check linearises the ODE that is integrated: with actuator dynamics the
actuators' torque is part of the state."""

from __future__ import annotations

import numpy as np
from conftest import load

from udetask.sim.compiled import derivative_function
from udetask.sim.stability import closed_loop_jacobian
from udetask.spec import resolve


def _jacobian(spec):
    """The closed loop's Jacobian at the start, of the engine's derivative."""
    return closed_loop_jacobian(spec.robot, spec.plant, spec.controller, spec.reference,
                                spec.q0, spec.v0, derivative_function(spec.simulation()))


def test_the_actuator_state_is_part_of_the_linearised_closed_loop():
    T_a = 0.004
    spec = resolve(load("twolink.yaml", "simulation.duration=0.1",
                        f"plant.actuator={{time_constant: {T_a}}}"))
    J, names = _jacobian(spec)
    n = spec.robot.n
    nz = spec.controller.state_layout.size
    assert J.shape == (2 * n + nz + n,) * 2
    assert names[-n:] == [f"actuator torque of {j}" for j in spec.robot.model.names[1:]]
    # τ̇_a = (U(τ) - τ_a) / T_a: -1/T_a on the diagonal of its own block
    block = J[-n:, -n:]
    np.testing.assert_allclose(np.diag(block), -1.0 / T_a, rtol=1e-5)
    # and q̈ depends on τ_a (the arm is driven by it), not on τ directly
    assert np.abs(J[n: 2 * n, -n:]).max() > 0


def test_without_actuators_the_state_is_the_arm_and_the_controller():
    spec = resolve(load("twolink.yaml", "simulation.duration=0.1"))
    J, names = _jacobian(spec)
    assert J.shape[0] == 2 * spec.robot.n + spec.controller.state_layout.size
    assert not any("actuator" in name for name in names)
