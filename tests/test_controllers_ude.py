"""The proposed controller: α̇1 by finite differences, the UDE on a known disturbance."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from conftest import load

from udetask.spec import resolve


def test_alpha1_dot_matches_finite_differences():
    sc = resolve(load())
    robot, ctrl, ref = sc.robot, sc.controller, sc.reference
    rng = np.random.default_rng(3)
    for t0 in (0.13, 0.9, 1.61):
        q = robot.inverse_kinematics(ref.at(t0).yd + [0.01, -0.008], sc.q0)
        v = rng.normal(size=2) * 0.5
        z = rng.normal(size=ctrl.state_size()) * 0.01

        def alpha(s, q=q, v=v, z=z, t0=t0):
            qs = pin.integrate(robot.model, q, v * s)
            terms = robot.evaluate(qs, v)
            return ctrl.compute(t0 + s, terms, ref.at(t0 + s), z, True).signals

        h = 1e-5
        fd = (alpha(h)["alpha1"] - alpha(-h)["alpha1"]) / (2 * h)
        np.testing.assert_allclose(alpha(0.0)["alpha1_dot"], fd, rtol=1e-5, atol=1e-6)


def test_mu2_sign_option_changes_the_law():
    a = resolve(load())
    b = resolve(load("twolink.yaml", "controller.mu2_sign=paper"))
    terms = a.robot.evaluate(a.q0, np.zeros(2))
    r = a.reference.at(0.3)
    z = a.controller.initial_state(terms, r)
    ta = a.controller.compute(0.3, terms, r, z).torque
    tb = b.controller.compute(0.3, terms, r, z).torque
    assert not np.allclose(ta, tb)


def _known_disturbance_run(duration=1.5):
    sc = resolve(load(
        "twolink.yaml", "plant.uncertainty.inertia=1", "plant.uncertainty.coriolis=1",
        "plant.uncertainty.gravity=1", "plant.torque_limit=[1e6,1e6]",
        "plant.disturbance=['2 + sin(3*t)', '-1 + 0.5*cos(2*t)']",
        f"simulation.duration={duration}", "simulation.log_interval=0.001"))
    return sc, sc.run()


def test_ude_tracks_a_known_injected_disturbance():
    """Exact model, τ_d known: D_x = J^{-T} τ_d, and D̂ must equal G_f * D_x
    (dD̂/dt = (D_x - D̂)/T)."""
    sc, res = _known_disturbance_run()
    assert res.status == "ok"
    t = res.time
    Dx, D_hat = res.series["Dx"], res.series["D_hat"]
    # the logged truth is J^{-T} τ_d, computed here independently
    for k in (0, 700, 1400):
        q = sc.robot.configuration(res.series["q"][k])
        J = sc.robot.task_jacobian(q)
        tau_d = np.array([2 + np.sin(3 * t[k]), -1 + 0.5 * np.cos(2 * t[k])])
        np.testing.assert_allclose(Dx[k], np.linalg.solve(J.T, tau_d), rtol=1e-6, atol=1e-8)
    # first-order filter of the truth, integrated here with the exact exponential
    T = 0.014
    filt = np.zeros_like(Dx)
    decay = np.exp(-(t[1] - t[0]) / T)
    for k in range(1, len(t)):
        mid = 0.5 * (Dx[k] + Dx[k - 1])
        filt[k] = decay * filt[k - 1] + (1 - decay) * mid
    late = t > 0.3
    scale = np.max(np.abs(Dx[late]))
    assert np.max(np.abs(D_hat[late] - filt[late])) < 2e-3 * scale
    # and the estimate is close to the truth itself (lag T on a slow signal)
    assert np.max(np.abs(D_hat[late] - Dx[late])) < 0.1 * scale
