"""Sampled-data control and plant friction: the torque held between control instants, the
measurement exactly ``delay`` old, the noise reproducible by seed, encoders quantised, friction
dissipating energy, and the default still the continuous law."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import CONFIGS
from oracles.rk4 import rk4_step

from udetask.errors import ConfigError
from udetask.loading import load_config
from udetask.plant import Friction, ScaledPlant
from udetask.settings import ControlSettings
from udetask.sim.sampled import Measurement
from udetask.spec import resolve

EVERY_STEP = ["simulation.log_interval=0.001"]


def run(*overrides, controller=None):
    return resolve(load_config(CONFIGS / "twolink.yaml", list(overrides)), controller).run()


def test_the_torque_is_held_between_control_instants():
    res = run("simulation.duration=0.3", "control.period=0.005", *EVERY_STEP)
    assert res.engine == "compiled" and res.status == "ok"   # the compiled loop serves it
    tau = res.series["tau_cmd"]
    k = np.arange(len(tau))
    changes = np.flatnonzero(np.any(np.diff(tau, axis=0) != 0, axis=1)) + 1
    assert len(changes) > 10 and np.all(changes % 5 == 0)          # only at instants
    for start in range(0, len(tau) - 5, 5):                        # constant within a period
        assert np.all(tau[start: start + 5] == tau[start])
    assert k[-1] == 300


def test_the_measurement_is_exactly_delay_old():
    # the UDE's logged ζ is the NSDF of the output the controller measured: with a delay of 3
    # steps it is the NSDF of the true output 3 steps before, at the current bounds
    K = 0.01
    res = run("simulation.duration=0.2", "control.period=0.001", "control.delay=0.003",
              *EVERY_STEP)
    y, a, b = res.series["y"], -res.series["bound_lower"], res.series["bound_upper"]
    zeta = res.series["zeta"]
    D = 3
    expected = K * y[:-D] / ((a[D:] + y[:-D]) * (b[D:] - y[:-D]))
    np.testing.assert_allclose(zeta[D:], expected, rtol=1e-12)
    first = K * y[0] / ((a[:D] + y[0]) * (b[:D] - y[0]))        # before: the initial state
    np.testing.assert_allclose(zeta[:D], first, rtol=1e-12)


def test_the_measurement_channel_delays_adds_noise_and_quantises(twolink):
    settings = ControlSettings(period=0.002, delay=0.003, noise={"q": 0.0}, quantization=0.01)
    m = Measurement(settings, 1e-3, twolink, seed=1)
    assert (m.period, m.delay) == (2, 3)
    states = [(twolink.configuration([0.1 * k, 0.003 * k]), np.full(2, float(k)))
              for k in range(8)]
    for k, (q, v) in enumerate(states):
        m.push(q, v)
        _, dv = m.delayed()
        assert dv[0] == max(k - 3, 0)
        angles = twolink.joint_angles(m.measure()[0])
        np.testing.assert_allclose(angles / 0.01, np.round(angles / 0.01), atol=1e-9)
    assert [m.is_instant(k) for k in range(5)] == [True, False, True, False, True]


def test_noise_is_reproducible_by_seed():
    args = ("simulation.duration=0.3", "control.period=0.002", "control.noise={q: 1e-4, dq: 1e-3}")
    a, b = run(*args), run(*args)
    c = run(*args, "seed=5")
    np.testing.assert_array_equal(a.series["tau_cmd"], b.series["tau_cmd"])
    assert not np.array_equal(a.series["tau_cmd"], c.series["tau_cmd"])
    quiet = run("simulation.duration=0.3", "control.period=0.002")
    assert not np.array_equal(a.series["tau_cmd"], quiet.series["tau_cmd"])


def test_the_paper_case_at_1_khz_with_1_ms_delay_and_noise_keeps_the_box():
    res = run("simulation.duration=4", "control.period=0.001", "control.delay=0.001",
              "control.noise.q=1e-5")
    m = res.metrics()
    assert m.status == "ok" and m.constraint_violations == 0, m.reason
    assert m.control == {"mode": "sampled", "period": 0.001, "delay": 0.001, "noise_q": 1e-5,
                         "noise_dq": 0.0, "quantization": None}
    assert run("simulation.duration=0.1").metrics().control == {"mode": "continuous"}


def _energy(robot, q, v):
    M = pin.crba(robot.model, robot.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    return 0.5 * v @ M @ v + pin.computePotentialEnergy(robot.model, robot.model.createData(), q)


@pytest.mark.parametrize("friction", [None, Friction(np.full(2, 0.05), np.full(2, 0.02))])
def test_friction_dissipates_energy_in_a_free_swing(twolink, friction):
    plant = ScaledPlant(np.full(2, 1e9), 1.0, 1.0, 1.0, friction=friction)   # the true arm
    terms = twolink.workspace()
    zero = np.zeros(2)

    def f(c, x):
        twolink.evaluate(x[0], x[1], terms)
        return x[1], plant.respond(terms, zero, zero)[0]

    def advance(x, k, h):
        return pin.integrate(twolink.model, x[0], k[0] * h), x[1] + h * k[1]

    def combine(*ks):
        return tuple(a + 2 * (b + c) + d for a, b, c, d in zip(*ks))

    x = (twolink.configuration([0.3, 0.5]), np.zeros(2))
    energies = [_energy(twolink, *x)]
    for _ in range(2000):
        x = rk4_step(f, x, 1e-3, advance, combine)
        energies.append(_energy(twolink, *x))
    e = np.array(energies)
    if friction is None:
        assert np.ptp(e) < 1e-8 * abs(e[0]) + 1e-9       # conserved (to RK4's accuracy)
    else:
        assert np.all(np.diff(e) <= 1e-12) and e[-1] < e[0] - 0.05 * abs(e[0] - e.min() + 1e-3)


def test_friction_is_part_of_the_disturbance_the_ude_estimates():
    free = run("simulation.duration=3").metrics()
    rough = run("simulation.duration=3", "plant.friction={viscous: 0.5, coulomb: 0.3}")
    m = rough.metrics()
    assert m.status == "ok" and m.constraint_violations == 0
    assert m.disturbance_rms[0] > free.disturbance_rms[0]            # D_x holds τ_f
    assert m.disturbance_estimate_rms_error[0] < 0.2 * m.disturbance_rms[0]


@pytest.mark.parametrize("overrides, field", [
    (["control.period=0.0015"], "control.period"),
    (["control.delay=0.0004"], "control.delay"),
    (["control.period=-1"], "control.period"),
    (["control.noise={q: -1}"], "control.noise.q"),
    (["plant.friction={viscous: [1, 2, 3]}"], "plant.friction.viscous"),
])
def test_bad_control_and_friction_settings_name_their_field(overrides, field):
    with pytest.raises(ConfigError) as info:
        resolve(load_config(CONFIGS / "twolink.yaml", overrides))
    assert info.value.field == field, info.value


def _actuator_rate(twolink, actuator, tau, tau_a):
    """τ̇_a the engine's plant gives for the command ``tau`` with the actuators at ``tau_a``."""
    from udetask.engine import core
    from udetask.plant.base import plant_params

    plant = ScaledPlant(np.array([15.0, 5.0]))
    plant.actuator = actuator
    params, model = plant_params(plant, 2, "scaled")
    terms = twolink.evaluate(twolink.configuration([0.3, 0.5]), np.zeros(2))
    _, applied, rate = core().Plant(params, 2, model).respond_with(terms, tau, np.zeros(2),
                                                                    tau_a)
    np.testing.assert_array_equal(applied, tau_a)       # the actuators' torque acts
    return rate


def test_actuator_rates_follow_the_saturated_command_and_their_limit(twolink):
    from udetask.plant import Actuator

    tau, tau_a = np.array([1.0, 1.0]), np.array([0.0, 0.9])
    lag = Actuator(0.01, np.array([5.0, 50.0]))
    rate = _actuator_rate(twolink, lag, tau, tau_a)
    np.testing.assert_allclose(rate, [5.0, 10.0])       # joint 1 at its limit, 2 on the lag
    free = _actuator_rate(twolink, Actuator(0.01), tau, tau_a)
    np.testing.assert_allclose(free, [100.0, 10.0])
    # the lag follows U(τ), not τ: joint 2 saturates at 5 N m
    saturated = _actuator_rate(twolink, Actuator(0.01), np.array([1.0, 9.0]), tau_a)
    np.testing.assert_allclose(saturated, [100.0, 410.0])


def test_a_run_with_actuators_lags_and_respects_the_rate_limit():
    R = 300.0
    res = run("simulation.duration=0.5", f"plant.actuator={{time_constant: 0.005, "
              f"rate_limit: {R}}}", *EVERY_STEP)
    assert res.engine == "compiled"
    applied, cmd = res.series["tau_applied"], res.series["tau_cmd"]
    limit = res.torque_limit
    np.testing.assert_allclose(applied[0], np.clip(cmd[0], -limit, limit))   # τ_a(0) = U(τ(0))
    rates = np.abs(np.diff(applied, axis=0)) / 1e-3
    assert rates.max() <= R * (1 + 1e-9) and rates.max() > 0.5 * R          # the limit binds
    assert not np.allclose(applied[1:], np.clip(cmd[1:], -limit, limit))    # it lags
    with pytest.raises(ConfigError) as info:
        resolve(load_config(CONFIGS / "twolink.yaml", ["plant.actuator={time_constant: 1e-4}"]))
    assert info.value.field == "plant.actuator.time_constant"


def test_metrics_say_the_period_the_controller_runs_at_when_only_a_delay_is_set():
    # delay (or noise, or quantization) alone: the controller runs every plant step
    assert ControlSettings(delay=0.002).describe(0.001)["period"] == 0.001
    assert ControlSettings(period=0.004).describe(0.001)["period"] == 0.004
    assert ControlSettings().describe(0.001) == {"mode": "continuous"}
