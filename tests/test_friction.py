"""Plant friction with its parameters per joint or one number for all, smoothing included:
τ_f,i = b_i q̇_i + f_c,i tanh(q̇_i / v_s,i), checked against numbers worked out by hand in the
plant's respond, which the engine answers (tests/test_sim_compiled.py runs a per-joint v_s
through the engine and its numpy oracle)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS, closed_form

from udetask.errors import ConfigError
from udetask.loading import load_config
from udetask.plant import Friction
from udetask.spec import resolve

PER_JOINT = ("plant.friction={viscous: [0.5, 0.2], coulomb: [0.3, 0.1], "
             "smoothing: [0.01, 0.2]}")
V = np.array([0.02, -0.1])
# by hand: 0.5·0.02 + 0.3·tanh(0.02/0.01) and 0.2·(-0.1) + 0.1·tanh(-0.1/0.2), with
# tanh(2) = 0.9640275800758169, tanh(0.5) = 0.46211715726000974
TAU_F = np.array([0.01 + 0.3 * 0.9640275800758169, -0.02 - 0.1 * 0.46211715726000974])


def _spec(*overrides):
    return resolve(load_config(CONFIGS / "twolink.yaml", list(overrides)))


def test_per_joint_smoothing_gives_the_hand_computed_torque():
    friction = _spec(PER_JOINT).plant.friction
    np.testing.assert_allclose(friction.smoothing, [0.01, 0.2], rtol=0)
    np.testing.assert_allclose(friction.torque(V), TAU_F, rtol=1e-15)


def test_the_engines_plant_feels_per_joint_friction(twolink):
    """q̈ of the scaled plant (unit scales) = M⁻¹ (U(τ) + τ_d − τ_f − C q̇ − G), with the
    closed forms of section 4.1 and the hand-computed τ_f."""
    spec = _spec(PER_JOINT, "plant.uncertainty={type: scaled, inertia: 1, coriolis: 1, "
                            "gravity: 1}")
    q, tau, tau_d = np.array([0.3, 0.5]), np.array([1.0, -0.5]), np.array([0.2, 0.1])
    terms = twolink.workspace()
    twolink.evaluate(twolink.configuration(q), V, terms)
    a, _applied = spec.plant.respond(terms, tau, tau_d)
    M, C, G, _ = closed_form(q, V)
    np.testing.assert_allclose(a, np.linalg.solve(M, tau + tau_d - TAU_F - C @ V - G),
                               rtol=1e-9, atol=1e-12)


def test_one_smoothing_stands_for_every_joint():
    one = Friction(np.array([0.5, 0.2]), np.array([0.3, 0.1]), 0.2)
    each = Friction(np.array([0.5, 0.2]), np.array([0.3, 0.1]), np.array([0.2, 0.2]))
    np.testing.assert_array_equal(one.smoothing, each.smoothing)
    np.testing.assert_array_equal(one.torque(V), each.torque(V))


def test_a_smoothing_of_the_wrong_length_names_its_field():
    with pytest.raises(ConfigError) as info:
        _spec("plant.friction={coulomb: 0.3, smoothing: [0.01, 0.02, 0.03]}")
    assert info.value.field == "plant.friction.smoothing"
    with pytest.raises(ConfigError) as info:
        load_config(CONFIGS / "twolink.yaml", ["plant.friction={smoothing: [0.01, 0]}"])
    assert "plant.friction.smoothing" in str(info.value)
