"""Both plants (answering through the engine) against independent forward dynamics, the
saturation U(τ) they report, the disturbance table."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from conftest import closed_form

from udetask.plant import InertialPlant, ScaledPlant
from udetask.references import TimeFunctions

LIMIT = np.array([15.0, 5.0])


def _state(twolink, rng):
    q = twolink.configuration(rng.uniform(-2, 2, 2))
    v = rng.uniform(-2, 2, 2)
    terms = twolink.workspace()
    twolink.evaluate(q, v, terms)
    return q, v, terms


def test_scaled_plant_equals_the_paper_closed_form(twolink, rng):
    plant = ScaledPlant(LIMIT, 0.9, 0.8, 0.9)
    for _ in range(5):
        q, v, terms = _state(twolink, rng)
        tau, tau_d = rng.uniform(-30, 30, 2), rng.uniform(-1, 1, 2)
        a, applied = plant.respond(terms, tau, tau_d)
        angles = twolink.joint_angles(q)
        M, C, G, _ = closed_form(angles, v)
        expected = np.linalg.solve(0.9 * M, np.clip(tau, -LIMIT, LIMIT) + tau_d - 0.8 * C @ v
                                   - 0.9 * G)
        np.testing.assert_allclose(a, expected, rtol=1e-10, atol=1e-10)
        np.testing.assert_array_equal(applied, np.clip(tau, -LIMIT, LIMIT))


def test_inertial_plant_at_scale_one_is_pinocchios_aba(twolink, rng):
    plant = InertialPlant(twolink.model, LIMIT, 1.0)
    data = twolink.model.createData()
    for _ in range(5):
        q, v, terms = _state(twolink, rng)
        tau = rng.uniform(-3, 3, 2)
        a, _ = plant.respond(terms, tau, np.zeros(2))
        np.testing.assert_allclose(a, pin.aba(twolink.model, data, q, v, tau), rtol=1e-12)


def test_scaling_every_body_scales_m_c_g_together(twolink, rng):
    # every inertia times s means M, C and G times s: the inertial plant must then equal the
    # scaled plant with s_M = s_C = s_G = s (an independent route through Pinocchio's CRBA)
    s = 0.8
    inertial = InertialPlant(twolink.model, LIMIT, s)
    scaled = ScaledPlant(LIMIT, s, s, s)
    for _ in range(5):
        _, _, terms = _state(twolink, rng)
        tau, tau_d = rng.uniform(-4, 4, 2), rng.uniform(-1, 1, 2)
        np.testing.assert_allclose(inertial.respond(terms, tau, tau_d)[0],
                                   scaled.respond(terms, tau, tau_d)[0], rtol=1e-9, atol=1e-9)


def test_saturation_clips_each_joint_to_its_limit(twolink, rng):
    # U(τ) of eq. (2) comes from the engine: respond reports it and accelerates with it
    plant = ScaledPlant(LIMIT)
    _, _, terms = _state(twolink, rng)
    zero = np.zeros(2)
    for tau, expected in (([20.0, -7.0], [15.0, -5.0]), ([1.0, -1.0], [1.0, -1.0]),
                          ([-15.5, 5.0], [-15.0, 5.0])):
        a, applied = plant.respond(terms, np.array(tau), zero)
        np.testing.assert_array_equal(applied, expected)
        np.testing.assert_allclose(a, plant.respond(terms, np.array(expected), zero)[0],
                                   rtol=1e-14, atol=1e-14)


def test_the_disturbance_is_a_property_of_the_plant():
    plant = ScaledPlant(LIMIT, disturbance=TimeFunctions(["sin(t)", "2"], "plant.disturbance",
                                                         orders=1))
    t = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(plant.disturbance_table(t), np.c_[np.sin(t), 2 * np.ones(3)])
    np.testing.assert_array_equal(ScaledPlant(LIMIT).disturbance_table(t), np.zeros((3, 2)))
