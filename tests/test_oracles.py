"""The compiled engine (``udetask._engine``) against its numpy oracles (``tests/oracles``),
function by function: the task-space terms, the NSDF, each built-in law for one state, the
null-space posture, one plant evaluation, and short whole runs.

The oracles are the numpy versions of what the engine replaced (numpy and Pinocchio's Python
API only, never the engine), so they are an independent reference.  Functions agree to 1e-12
relative to each array's magnitude (:func:`assert_agree`); whole runs to 1e-9, as the two loops
did before, with the same status, reason, warnings and end time.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest
from conftest import closed_form, l1, l2, load
from oracles import laws, plants, posture
from oracles import loop as oracle_loop
from oracles.task_space import FIELDS
from oracles.task_space import evaluate as oracle_evaluate

from udetask.controllers.base import BarrierBroken
from udetask.spec import resolve

TOL = 1e-12          # one function: relative to the magnitude of the engine's array
RUN_TOL = 1e-9       # a whole run: every logged series, as rtol and atol


def engine():
    from udetask.engine import core

    return core()


@cache
def simulation(config: str, *overrides: str, controller: str | None = None):
    """A resolved run (cached: the tests only read it)."""
    return resolve(load(config, "simulation.duration=0.05", *overrides), controller).simulation()


def assert_agree(ours, theirs, what: str, tol: float = TOL) -> float:
    """|oracle - engine| <= tol * max|engine| (exact for booleans, shapes equal); returns the
    relative difference."""
    if isinstance(theirs, (bool, np.bool_)):
        assert bool(ours) == bool(theirs), what
        return 0.0
    a, b = np.asarray(ours, float), np.asarray(theirs, float)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    if a.size == 0:
        return 0.0
    assert np.isfinite(b).all() and np.isfinite(a).all(), what
    scale = max(float(np.max(np.abs(b))), 1e-300)
    diff = float(np.max(np.abs(a - b))) / scale
    assert diff <= tol, f"{what}: relative difference {diff:.3g} > {tol:g}"
    return diff


def random_angles(robot, rng: np.random.Generator) -> np.ndarray:
    """Joint angles inside the URDF's limits (anywhere in (-π, π] where there are none)."""
    low = np.where(np.isfinite(robot.position_lower), robot.position_lower, -np.pi)
    high = np.where(np.isfinite(robot.position_upper), robot.position_upper, np.pi)
    return rng.uniform(low, high)


# ------------------------------------------------------------------ task-space terms
def test_the_oracle_terms_are_the_paper_arms_closed_forms():
    """The oracle itself (no engine): section 4.1's M0, C0, G0, J and tip, and the
    operational-space identities Λ Λ⁻¹ = I, J̄ᵀ Jᵀ = I, Λ̇ẋ by a finite difference."""
    robot = simulation("twolink.yaml").robot
    rng = np.random.default_rng(2)
    for _ in range(10):
        angles, dq = rng.uniform(-np.pi, np.pi, 2), rng.normal(0.0, 3.0, 2)
        if abs(np.sin(angles[1])) < 0.2:            # away from the stretched arm
            continue
        terms = oracle_evaluate(robot, robot.configuration(angles), dq)
        M, C, G, J = closed_form(angles, dq)
        for ours, exact in ((terms.M, M), (terms.C, C), (terms.g, G), (terms.J, J)):
            np.testing.assert_allclose(ours, exact, atol=1e-10)
        tip = [l1 * np.cos(angles[0]) + l2 * np.cos(angles.sum()),
               l1 * np.sin(angles[0]) + l2 * np.sin(angles.sum())]
        np.testing.assert_allclose(terms.x, tip, atol=1e-12)
        np.testing.assert_allclose(terms.M_inv @ M, np.eye(2), atol=1e-10)
        np.testing.assert_allclose(terms.task_inertia @ terms.task_inertia_inv, np.eye(2),
                                   atol=1e-10)
        np.testing.assert_allclose(terms.force_map @ J.T, np.eye(2), atol=1e-10)
        h = 1e-6                                    # d(Λ ẋ)/dt at constant ẋ = J q̇ ... along q̇
        ahead = oracle_evaluate(robot, robot.configuration(angles + h * dq), dq)
        behind = oracle_evaluate(robot, robot.configuration(angles - h * dq), dq)
        Lam_dot = (ahead.task_inertia - behind.task_inertia) / (2 * h)
        np.testing.assert_allclose(terms.lamdot_xdot, Lam_dot @ terms.x_dot, rtol=1e-5,
                                   atol=1e-6)


ARMS = [("twolink.yaml", 20), ("panda.yaml", 20), ("ur5.yaml", 10)]


@pytest.mark.parametrize("config, count", ARMS, ids=[a for a, _ in ARMS])
def test_the_task_terms_are_the_oracles_at_random_states(config, count):
    """Every TaskTerms attribute, at random states (the two-link arm's joints are continuous,
    nq = 4: (cos, sin) each; the damped inverse near a singularity included where drawn)."""
    robot = simulation(config).robot
    rng = np.random.default_rng(11)
    compared = 0
    for _ in range(count):
        q = robot.configuration(random_angles(robot, rng))
        v = rng.normal(0.0, 1.0, robot.n)
        theirs = robot.evaluate(q, v)
        ours = oracle_evaluate(robot, q, v)
        for name in FIELDS:
            assert_agree(getattr(ours, name), getattr(theirs, name), f"{config} {name}")
        compared += 1
    assert compared == count


def test_the_task_terms_agree_in_the_damped_branch():
    """Near the stretched two-link arm (σ_min(J) below robot.damping_threshold)."""
    robot = simulation("twolink.yaml").robot
    for elbow in (1e-3, 3e-3, -2e-3):
        q = robot.configuration([0.4, elbow])
        v = np.array([0.3, -0.2])
        theirs, ours = robot.evaluate(q, v), oracle_evaluate(robot, q, v)
        assert ours.damped and theirs.damped
        # σ_min = √λ_min(J Jᵀ) is ill-conditioned here (λ_min carries an error of eps tr(J Jᵀ)
        # from rounding alone): σ² is compared against tr(J Jᵀ)
        scale = float(np.sum(theirs.J ** 2))
        assert abs(ours.sigma_min ** 2 - theirs.sigma_min ** 2) <= TOL * scale
        for name in FIELDS:
            if name != "sigma_min":
                assert_agree(getattr(ours, name), getattr(theirs, name), f"damped {name}")


# ------------------------------------------------------------------ NSDF
def test_the_nsdf_and_its_partials_are_the_oracles():
    rng = np.random.default_rng(3)
    nsdf = engine().nsdf
    for _ in range(200):
        K = rng.uniform(1e-3, 1.0)
        a, b = rng.uniform(0.05, 0.5, 2)
        y = rng.uniform(-0.98 * a, 0.98 * b)
        a_dot, a_ddot, b_dot, b_ddot = rng.normal(0.0, 0.3, 4)
        ours = laws.nsdf_scalar(K, y, a, a_dot, a_ddot, b, b_dot, b_ddot)
        theirs = nsdf(K, y, a, a_dot, a_ddot, b, b_dot, b_ddot)
        assert len(theirs) == 6
        for name, x, e in zip(("zeta", "zeta_y", "zeta_t", "zeta_yy", "zeta_yt", "zeta_tt"),
                              ours, theirs):
            assert_agree(x, e, name)


# ------------------------------------------------------------------ one law step
CONTROLLERS = ("ude", "adaptive_nn", "idcsmc")


def law_state(sim, rng: np.random.Generator):
    """(t, terms, ref, z) near the run's start, the output inside its box and, for the
    adaptive NN, z1 inside its barrier (drawn until so)."""
    robot, ctrl = sim.robot, sim.controller
    angles0 = robot.joint_angles(sim.q0)
    for _ in range(200):
        t = rng.uniform(0.0, 0.5)
        q = robot.configuration(angles0 + rng.normal(0.0, 0.01, robot.n))
        v = rng.normal(0.0, 0.2, robot.n)
        terms = robot.evaluate(q, v)
        ref = sim.reference.at(t)
        if np.any(terms.x <= -ref.lower) or np.any(terms.x >= ref.upper):
            continue
        z = rng.normal(0.0, 0.01, ctrl.state_size())
        if ctrl.name == "ude":
            z[ctrl.state_layout.slice("xi")] += terms.task_inertia @ terms.x_dot
        if ctrl.name == "adaptive_nn":      # θ1 puts z1 = x1 - x_d - θ1 inside the BLF
            u = rng.uniform(-0.8, 0.8, ctrl.m)
            z1 = np.where(u >= 0, u * (ref.upper - ref.yd), u * (ref.lower + ref.yd))
            z[ctrl.state_layout.slice("theta1")] = terms.x - ref.yd - z1
        return t, terms, ref, z
    raise AssertionError("no admissible state drawn")


def without_posture(sim):
    """The run's controller with no posture task (a new instance, same parameters)."""
    ctrl = sim.controller
    return type(ctrl)(dataclasses.replace(ctrl.setup, posture=None), ctrl.params)


LAW_CASES = [(config, name, variant) for name in CONTROLLERS
             for config, variant in (("twolink.yaml", ()),
                                     ("panda.yaml", ()),
                                     ("panda.yaml", ("no-posture",)))]
LAW_CASES += [("twolink.yaml", "ude", ("controller.ude_input=commanded",)),
              ("twolink.yaml", "ude", ("controller.mu2_sign=paper",)),
              ("ur5.yaml", "ude", ())]


@pytest.mark.parametrize("config, name, variant", LAW_CASES,
                         ids=[f"{c[:-5]}-{n}{'-' + v[0] if v else ''}" for c, n, v in LAW_CASES])
def test_one_law_step_is_the_oracles(config, name, variant):
    """τ, ż and every signal at random states (Panda and UR5, n > m: with the posture term
    unless ``no-posture``; UR5's posture holds the orientation too)."""
    overrides = tuple(o for o in variant if o != "no-posture")
    sim = simulation(config, *overrides, controller=name)
    ctrl = without_posture(sim) if "no-posture" in variant else sim.controller
    assert laws.builtin_law(ctrl) == name      # the oracle's own law, not ctrl.compute
    active = ctrl.setup.posture is not None and ctrl.n > ctrl.m
    assert active == (config != "twolink.yaml" and "no-posture" not in variant)
    rng = np.random.default_rng(5)
    for _ in range(8):
        t, terms, ref, z = law_state(sim, rng)
        theirs = ctrl.compute(t, terms, ref, z, True)
        tau0 = posture.posture_torque(ctrl, terms)
        assert (tau0 is not None) == active
        ours = laws.compute(ctrl, t, terms, ref, z, True, tau0)
        assert_agree(ours.torque, theirs.torque, "torque")
        assert_agree(ours.state_derivative, theirs.state_derivative, "state derivative")
        assert set(ours.signals) == set(theirs.signals)
        for key, value in ours.signals.items():
            assert_agree(value, theirs.signals[key], f"signal {key}")


def test_a_broken_barrier_is_the_oracles():
    """The adaptive NN's BLF: both refuse the state, with the same reason."""
    sim = simulation("twolink.yaml", controller="adaptive_nn")
    ctrl, robot = sim.controller, sim.robot
    t = 0.1
    ref = sim.reference.at(t)
    terms = robot.evaluate(sim.q0, np.zeros(robot.n))
    assert terms.x[0] > ref.yd[0]
    z = np.zeros(ctrl.state_size())
    z[ctrl.state_layout.slice("theta1")] = -(ref.upper - ref.yd)    # z1_1 beyond k_b
    with pytest.raises(BarrierBroken) as theirs:
        ctrl.compute(t, terms, ref, z, False)
    with pytest.raises(BarrierBroken) as ours:
        laws.compute(ctrl, t, terms, ref, z, False, None)
    assert str(ours.value) == str(theirs.value)
    assert "adaptive_nn: BLF error z1_1" in str(ours.value)


# ------------------------------------------------------------------ posture
POSTURES = [("panda.yaml", ()), ("ur5.yaml", ("task.orientation=hold",)), ("ur5.yaml", ()),
            ("z1.yaml", ("task.posture={stiffness: 400, damping: 40, limit_band: 0.4}",))]


@pytest.mark.parametrize("config, overrides", POSTURES,
                         ids=["panda", "ur5-hold", "ur5-free", "z1-wide-band"])
def test_the_posture_torque_is_the_oracles(config, overrides):
    from udetask.engine import typed

    sim = simulation(config, *overrides)
    robot, task = sim.robot, sim.controller.setup.posture
    assert task is not None
    assert (task.orientation is not None) == ("task.orientation=hold" in overrides)
    params = task.compiled_parameters()
    if isinstance(params, dict):
        params = typed("Posture", **params)
    rng = np.random.default_rng(8)
    edged = 0
    for _ in range(10):
        angles = random_angles(robot, rng)
        terms = robot.evaluate(robot.configuration(angles), rng.normal(0.0, 0.5, robot.n))
        band = posture.edges(task)
        if band is not None and (np.any(angles < band[0]) or np.any(angles > band[1])):
            edged += 1
        theirs = engine().posture_torque(robot.arm, params, terms)
        assert_agree(posture.torque(task, terms), theirs, f"{config} posture torque")
    if posture.edges(task) is not None:
        assert edged > 0      # the limit band's push was exercised


# ------------------------------------------------------------------ one plant step
PLANTS = {
    "scaled": (),
    "scaled-friction": ("plant.friction={viscous: [0.5, 0.2], coulomb: 0.3, smoothing: 0.05}",),
    "inertial": ("plant.uncertainty={type: inertial, mass_scale: 0.9, mass_spread: 0.2}",),
    "inertial-friction": ("plant.uncertainty={type: inertial, mass_scale: 1.1, "
                          "com_shift: [0.01, 0.0, 0.0]}",
                          "plant.friction={viscous: 0.4, coulomb: [0.2, 0.1]}"),
    "actuator": ("plant.actuator={time_constant: 0.005}",),
    "actuator-rate-limit": ("plant.actuator={time_constant: 0.005, rate_limit: [500.0, 200.0]}",
                            "plant.uncertainty={type: inertial, mass_scale: 0.9}"),
}


@pytest.mark.parametrize("variant", list(PLANTS))
def test_one_plant_step_is_the_oracles(variant):
    from udetask.plant.base import plant_params
    from udetask.sim.compiled import compiled_plant

    sim = simulation("twolink.yaml", *PLANTS[variant])
    robot, plant = sim.robot, sim.plant
    assert plants.kind(plant) == ("inertial" if "uncertainty" in str(PLANTS[variant])
                                  else "scaled")
    assert (plant.actuator is not None) == variant.startswith("actuator")
    assert (plant.friction is not None) == variant.endswith("friction")
    params, model = plant_params(plant, robot.n, compiled_plant(plant))
    compiled = engine().Plant(params, robot.n, model)
    limit = np.asarray(plant.torque_limit, float)
    rng = np.random.default_rng(13)
    for _ in range(10):
        terms = robot.evaluate(robot.configuration(random_angles(robot, rng)),
                               rng.normal(0.0, 1.0, robot.n))
        tau = rng.uniform(-2.0, 2.0, robot.n) * limit            # saturating at times
        tau_d = rng.normal(0.0, 1.0, robot.n)
        torque = (rng.uniform(-1.0, 1.0, robot.n) * limit if plant.actuator is not None
                  else np.zeros(0))
        ours = plants.respond_with(plant, terms, tau, tau_d, torque)
        theirs = compiled.respond_with(terms, tau, tau_d, torque)
        for what, a, b in zip(("acceleration", "applied", "actuator rate"), ours, theirs):
            assert_agree(a, b, f"{variant} {what}")


# ------------------------------------------------------------------ whole runs
RUNS = [("twolink.yaml", name, ()) for name in CONTROLLERS] + [
    ("twolink.yaml", "ude", ("controller.ude_input=commanded",)),
    ("twolink.yaml", "ude", PLANTS["inertial-friction"]),
    ("twolink.yaml", "ude", PLANTS["actuator-rate-limit"]),
    ("twolink.yaml", "ude", ("control.period=0.003", "control.delay=0.002",
                             "control.noise={q: 1e-5, dq: 1e-4}")),
    ("twolink.yaml", "adaptive_nn", ("simulation.duration=0.3",)),   # stops at t = 0.054
    ("panda.yaml", "ude", ()),
]


@pytest.mark.parametrize("config, name, overrides", RUNS,
                         ids=["ude", "adaptive_nn", "idcsmc", "ude-literal", "inertial-friction",
                              "actuator", "sampled", "adaptive_nn-stop", "panda"])
def test_a_short_run_is_the_oracles(config, name, overrides):
    sim = simulation(config, *overrides, controller=name)
    assert laws.builtin_law(sim.controller) == name and plants.kind(sim.plant) is not None
    theirs = sim.run()
    ours = oracle_loop.run(sim)
    assert ours.engine == "oracle" and theirs.engine != "oracle"
    assert (ours.status, ours.reason) == (theirs.status, theirs.reason)
    assert ours.warnings == theirs.warnings
    assert ours.t_end == theirs.t_end
    if "simulation.duration=0.3" in overrides:      # a stop: the output left its box
        assert ours.status == "constraint_violated" and ours.t_end < 0.3
    else:
        assert ours.status == "ok"
    assert set(ours.series) == set(theirs.series)
    for key, series in theirs.series.items():
        assert ours.series[key].shape == series.shape, key
        np.testing.assert_allclose(ours.series[key], series, rtol=RUN_TOL, atol=RUN_TOL,
                                   err_msg=key)
    for key in ("tau_commanded_max", "tau_applied_max", "saturated_fraction"):
        np.testing.assert_allclose(ours.peaks[key], theirs.peaks[key], rtol=RUN_TOL,
                                   atol=RUN_TOL, err_msg=key)


# ------------------------------------------------------------------ the MuJoCo plant
MUJOCO = "plant.uncertainty={type: inertial, mass_scale: 0.95}"


@pytest.mark.parametrize("config, extra", [
    ("twolink.yaml", ()),                                       # continuous joints: (cos, sin)
    ("twolink.yaml", ("plant.friction={viscous: 0.4, coulomb: [0.2, 0.1]}",)),
    ("panda.yaml", ()),
], ids=["twolink", "twolink-friction", "panda"])
def test_one_mujoco_plant_step_through_its_c_api_is_the_python_bindings(config, extra):
    pytest.importorskip("mujoco")
    from udetask.plant.base import plant_params
    from udetask.sim.compiled import compiled_plant

    sim = simulation(config, "plant.engine=mujoco", MUJOCO, *extra)
    robot, plant = sim.robot, sim.plant
    assert compiled_plant(plant) == "mujoco" and plants.kind(plant) == "mujoco"
    params, model = plant_params(plant, robot.n, "mujoco")
    compiled = engine().Plant(params, robot.n, model, plant.engine_owner())
    limit = np.asarray(plant.torque_limit, float)
    rng = np.random.default_rng(17)
    for _ in range(10):
        terms = robot.evaluate(robot.configuration(random_angles(robot, rng)),
                               rng.normal(0.0, 1.0, robot.n))
        tau = rng.uniform(-2.0, 2.0, robot.n) * limit
        tau_d = rng.normal(0.0, 1.0, robot.n)
        ours = plants.respond(plant, terms, tau, tau_d)
        a, applied, _ = compiled.respond_with(terms, tau, tau_d, np.zeros(0))
        assert_agree(ours[0], a, f"{config} MuJoCo acceleration")
        assert_agree(ours[1], applied, f"{config} applied")
        # the product's own respond is the engine's (one implementation)
        product = plant.respond(terms, tau, tau_d)
        np.testing.assert_array_equal(product[0], a)


def test_a_mujoco_run_never_enters_python_and_is_the_oracles():
    pytest.importorskip("mujoco")
    sim = simulation("twolink.yaml", "plant.engine=mujoco", MUJOCO)
    theirs = sim.run()
    assert (theirs.engine, theirs.law) == ("compiled", "compiled")
    ours = oracle_loop.run(sim)
    assert (ours.status, ours.reason, ours.t_end) == (theirs.status, theirs.reason, theirs.t_end)
    for key, series in theirs.series.items():
        np.testing.assert_allclose(ours.series[key], series, rtol=RUN_TOL, atol=RUN_TOL,
                                   err_msg=key)
