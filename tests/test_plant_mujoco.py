"""MuJoCo as an independent true arm: its forward dynamics against Pinocchio's at random
states (the two-link arm, every catalogue arm with its shipped config, locked joints and a
rotated base), the paper case's and the Panda's metrics against the Pinocchio inertial plant,
and what armature and joint damping change."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from conftest import CONFIGS

from udetask.errors import ConfigError
from udetask.loading import load_config
from udetask.plant import InertialPlant
from udetask.robot import KNOWN_ROBOTS, Robot, example_robot_data_dir
from udetask.spec import load_robot, resolve

mujoco = pytest.importorskip("mujoco")
from udetask.plant.mujoco import MujocoPlant  # noqa: E402

LIMIT = np.array([1e6, 1e6])
INERTIAL = "plant.uncertainty={type: inertial, mass_scale: 0.9}"


@pytest.mark.parametrize("scale", [1.0, [0.8, 1.3]])
def test_mujocos_forward_dynamics_equal_pinocchios(twolink, scale):
    ours = InertialPlant(twolink.model, LIMIT, scale)
    theirs = MujocoPlant(CONFIGS.parent / "robots" / "twolink.urdf", twolink, LIMIT, scale)
    rng = np.random.default_rng(3)
    terms = twolink.workspace()
    for _ in range(50):
        q = twolink.configuration(rng.uniform(-3, 3, 2))
        v, tau, tau_d = rng.uniform(-3, 3, 2), rng.uniform(-20, 20, 2), rng.uniform(-1, 1, 2)
        twolink.evaluate(q, v, terms)
        a_pin, _ = ours.respond(terms, tau, tau_d)
        a_mj, applied = theirs.respond(terms, tau, tau_d)
        np.testing.assert_allclose(a_mj, a_pin, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(applied, tau)
    again = pickle.loads(pickle.dumps(theirs))          # compare's workers receive it pickled
    np.testing.assert_array_equal(again.respond(terms, tau, tau_d)[0], a_mj)


def _worst_relative_gap(robot, ours, theirs, rng, states=5):
    """max over random states of |q̈_MuJoCo - q̈_ABA|∞ / |q̈_ABA|∞, the joint angles drawn
    inside the URDF's limits (±π where a joint has none)."""
    lower = np.where(np.isfinite(robot.position_lower), robot.position_lower, -np.pi)
    upper = np.where(np.isfinite(robot.position_upper), robot.position_upper, np.pi)
    terms, worst = robot.workspace(), 0.0
    for _ in range(states):
        q = robot.configuration(rng.uniform(lower, upper))
        v, tau, tau_d = (rng.uniform(-2, 2, robot.n), rng.uniform(-5, 5, robot.n),
                         rng.uniform(-1, 1, robot.n))
        robot.evaluate(q, v, terms)
        a_pin = ours.respond(terms, tau, tau_d)[0]
        a_mj = theirs.respond(terms, tau, tau_d)[0]
        worst = max(worst, np.max(np.abs(a_mj - a_pin)) / np.max(np.abs(a_pin)))
    return worst


@pytest.mark.parametrize("name", sorted(KNOWN_ROBOTS))
def test_every_catalogue_arm_on_mujoco_has_pinocchios_dynamics(name):
    """Their URDFs name package:// meshes MuJoCo cannot open; the dynamics need none."""
    robot = load_robot(load_config(CONFIGS / f"{name}.yaml"), load_visuals=False)
    assert robot.name == name
    rng = np.random.default_rng(5)
    scale = rng.uniform(0.8, 1.2, robot.n)        # one per body: fused bodies scale with it
    limit = np.full(robot.n, 1e6)
    theirs = MujocoPlant(robot.source, robot, limit, scale)
    assert theirs.model.nv == robot.n
    assert _worst_relative_gap(robot, InertialPlant(robot.model, limit, scale), theirs,
                               rng) < 1e-8


def test_locked_joints_at_values_and_a_rotated_base_reach_mujoco_too():
    """Panda with joint 7 and the fingers locked off zero (a revolute joint turns the hand,
    a prismatic one moves a finger body), its base tilted so that gravity has a component
    along every joint; also the two-link arm's continuous elbow locked at an angle."""
    path = example_robot_data_dir() / KNOWN_ROBOTS["panda"].urdf
    rng = np.random.default_rng(8)
    arms = [
        Robot.from_urdf(path, "panda_hand_tcp", ["x", "y", "z"], load_visuals=False,
                        locked_joints={"panda_joint7": 0.5, "panda_finger_joint1": 0.03,
                                       "panda_finger_joint2": 0.03},   # (its <mimic>)
                        base=([0.1, -0.2, 0.3], [0.4, -0.3, 1.1])),
        Robot.from_urdf(CONFIGS.parent / "robots" / "twolink.urdf", "tip", ["x"],
                        load_visuals=False, locked_joints={"joint2": 2.5},
                        base=([0, 0, 0], [0.2, 0, 0.3])),
    ]
    for robot in arms:
        limit = np.full(robot.n, 1e6)
        scale = rng.uniform(0.8, 1.2, robot.n)
        theirs = MujocoPlant(robot.source, robot, limit, scale)
        assert _worst_relative_gap(robot, InertialPlant(robot.model, limit, scale), theirs,
                                   rng) < 1e-8
        # the same arm unlocked and unrotated is a different arm: the test can tell
        plain = Robot.from_urdf(robot.source, robot.frame_name, ["x"], load_visuals=False,
                                locked_joints={k: 0.0 for k in robot.locked_joints})
        other = MujocoPlant(plain.source, plain, limit, scale)
        assert _worst_relative_gap(robot, InertialPlant(robot.model, limit, scale), other,
                                   rng) > 1e-3


def test_a_urdfs_own_mujoco_compiler_settings_do_not_change_the_arm(tmp_path, twolink):
    """boundmass would raise every body to 10 kg in MuJoCo; udetask's compiler replaces it."""
    text = (CONFIGS.parent / "robots" / "twolink.urdf").read_text()
    path = tmp_path / "twolink_mujoco.urdf"
    path.write_text(text.replace('<robot name="twolink">', '<robot name="twolink"><mujoco>'
                                 '<compiler boundmass="10" fusestatic="false"/></mujoco>'))
    theirs = MujocoPlant(path, twolink, LIMIT, [0.8, 1.3])
    assert theirs.model.body_mass[1:].sum() == pytest.approx(0.8 * 2.0 + 1.3 * 0.85, rel=1e-14)
    ours = InertialPlant(twolink.model, LIMIT, [0.8, 1.3])
    assert _worst_relative_gap(twolink, ours, theirs, np.random.default_rng(4)) < 1e-8


def test_the_panda_on_mujoco_gives_the_pinocchio_plants_metrics():
    # both in the engine: only the true arm differs
    # (the max error and the disturbance figures from 0.05 s: after the shipped 2 s they
    # would be NaN on both)
    common = ["simulation.duration=0.2", "metrics.max_error_after=0.05", INERTIAL]
    pin_run = resolve(load_config(CONFIGS / "panda.yaml", common)).run()
    mj_run = resolve(load_config(CONFIGS / "panda.yaml", [*common, "plant.engine=mujoco"])
                     ).run()
    assert pin_run.status == mj_run.status == "ok"
    a, b = mj_run.metrics(), pin_run.metrics()
    assert a.t_end == b.t_end == pytest.approx(0.2)
    for key in ("rms_error", "max_error", "tau_commanded_max", "disturbance_rms",
                "disturbance_estimate_rms_error"):
        assert np.all(np.isfinite(getattr(a, key))), key
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=1e-6, err_msg=key)
    assert a.min_constraint_margin == pytest.approx(b.min_constraint_margin, rel=1e-6)


@pytest.mark.slow
def test_the_paper_case_on_mujoco_gives_the_pinocchio_plants_metrics():
    common = ["simulation.duration=8", INERTIAL]
    pin_run = resolve(load_config(CONFIGS / "twolink.yaml", common)).run()
    mj_run = resolve(load_config(CONFIGS / "twolink.yaml", [*common, "plant.engine=mujoco"])
                     ).run()
    # the MuJoCo plant is called by the compiled loop at every stage (a Python plant)
    assert mj_run.engine == "compiled" and pin_run.status == mj_run.status == "ok"
    a, b = mj_run.metrics(), pin_run.metrics()
    for key in ("rms_error", "max_error", "tau_commanded_max", "disturbance_rms",
                "disturbance_estimate_rms_error"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=1e-6, err_msg=key)
    assert a.min_constraint_margin == pytest.approx(b.min_constraint_margin, rel=1e-6)


def test_armature_and_damping_change_the_arm_the_ude_sees():
    common = ["simulation.duration=3", INERTIAL, "plant.engine=mujoco"]
    plain = resolve(load_config(CONFIGS / "twolink.yaml", common)).run().metrics()
    heavy = resolve(load_config(CONFIGS / "twolink.yaml", [
        *common, "plant.mujoco={armature: 0.01, damping: 0.1}"])).run().metrics()
    assert heavy.status == "ok" and heavy.constraint_violations == 0
    # the rotor inertia and the damping are part of the lumped disturbance D_x
    assert heavy.disturbance_rms[0] > 1.01 * plain.disturbance_rms[0]
    assert heavy.max_error[0] != pytest.approx(plain.max_error[0], rel=1e-3)


@pytest.mark.parametrize("overrides, field", [
    (["plant.engine=mujoco"], "plant.uncertainty"),               # the default scaled plant
    (["plant.engine=mujoco", "plant.uncertainty={type: inertial, mass_spread: 0.1}"],
     "plant.uncertainty"),
    (["plant.engine=mujoco", INERTIAL, "plant.mujoco={armature: [1, 2, 3]}"],
     "plant.mujoco.armature"),
])
def test_mujoco_settings_it_cannot_honour_name_their_field(overrides, field):
    with pytest.raises(ConfigError) as info:
        resolve(load_config(CONFIGS / "twolink.yaml", overrides))
    assert info.value.field == field, info.value
