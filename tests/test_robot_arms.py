"""Any arm: J̇ on the Panda, the null space through the dynamics, locked joints, user URDFs,
every controller on a 7-DoF arm."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from conftest import CONFIGS, load

from udetask.errors import RobotError
from udetask.robot import KNOWN_ROBOTS, Robot, example_robot_data_dir
from udetask.spec import resolve


@pytest.fixture(scope="module")
def panda():
    r = KNOWN_ROBOTS["panda"]
    return Robot.from_urdf(example_robot_data_dir() / r.urdf, r.end_effector, ["x", "y", "z"],
                           locked_joints=dict(r.locked_joints), load_visuals=False)


def test_panda_jdot_matches_finite_differences(panda):
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = pin.randomConfiguration(panda.model)
        v = rng.normal(size=panda.n)
        h = 1e-6
        fd = (panda.task_jacobian(pin.integrate(panda.model, q, v * h)) -
              panda.task_jacobian(pin.integrate(panda.model, q, -v * h))) / (2 * h)
        np.testing.assert_allclose(panda.evaluate(q, v).J_dot, fd, atol=1e-6)


def test_null_space_torque_does_not_move_the_task(panda):
    """ẍ = J q̈ + J̇ q̇ with q̈ from the forward dynamics: adding Nᵀ τ0 leaves ẍ unchanged."""
    q = panda.configuration([0.1, -0.6, 0.2, -2.2, 0.1, 1.7, 0.6])
    v = np.linspace(-0.3, 0.4, panda.n)
    t = panda.evaluate(q, v)
    F = np.array([3.0, -2.0, 5.0])
    tau0 = np.array([4.0, -3.0, 2.0, 1.0, -0.5, 0.7, 0.3])
    data = panda.model.createData()

    def task_accel(tau):
        a = pin.aba(panda.model, data, q, v, tau)
        return t.J @ a + t.J_dot_v

    base = task_accel(t.joint_torque(F))
    with_posture = task_accel(t.joint_torque(F, tau0))
    np.testing.assert_allclose(with_posture, base, atol=1e-9)
    assert not np.allclose(t.joint_torque(F, tau0), t.joint_torque(F))   # τ0 does act
    # and Λ ẍ + μ + g_x = F: the operational-space terms predict the task acceleration
    np.testing.assert_allclose(t.task_inertia @ base + t.task_coriolis + t.task_gravity, F,
                               atol=1e-8)


def test_locked_joint_reduction_matches_the_full_model():
    r = KNOWN_ROBOTS["panda"]
    path = example_robot_data_dir() / r.urdf
    # (the fingers are coupled by a <mimic>: udetask takes them only locked together)
    fingers = {"panda_finger_joint1": 0.01, "panda_finger_joint2": 0.01}
    full = Robot.from_urdf(path, r.end_effector, ["x", "y", "z"], load_visuals=False,
                           locked_joints=fingers)
    reduced = Robot.from_urdf(path, r.end_effector, ["x", "y", "z"], load_visuals=False,
                              locked_joints={"panda_joint7": 0.5, **fingers})
    assert full.n == 7 and reduced.n == 6
    assert "panda_joint7" not in reduced.model.names
    angles = np.array([0.1, -0.6, 0.2, -2.2, 0.1, 1.7])
    q_full = full.configuration(np.r_[angles, 0.5])
    np.testing.assert_allclose(reduced.task_position(reduced.configuration(angles)),
                               full.task_position(q_full), atol=1e-12)
    with pytest.raises(RobotError, match=r"no joint 'wrist'"):
        Robot.from_urdf(path, r.end_effector, ["x"], load_visuals=False,
                        locked_joints={"wrist": 0.0})


@pytest.mark.parametrize("name", ["ude", "adaptive_nn", "idcsmc"])
def test_every_controller_runs_on_a_7dof_arm(name):
    cfg = load("panda.yaml", "simulation.duration=2.5", "simulation.on_violation=continue")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = resolve(cfg, name).run()
    m = res.metrics()
    assert m.t_end == 2.5, m.reason
    assert np.all(np.isfinite(res.series["y"]))
    assert max(m.max_error) < 0.02, m.max_error
    assert np.all(np.abs(res.series["tau_applied"]) <= res.torque_limit + 1e-9)


def test_a_user_urdf_runs_after_changing_only_the_robot_section(tmp_path):
    import yaml

    data = yaml.safe_load((CONFIGS / "ur5.yaml").read_text())
    data["robot"] = {"urdf": str(example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf"),
                     "end_effector": "tool0"}
    data["simulation"]["duration"] = 0.5
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(data))
    from udetask.loading import load_config

    res = resolve(load_config(path)).run()
    assert res.status == "ok"


def test_missing_mesh_is_named(tmp_path):
    src = (example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf").read_text()
    bad = src.replace("meshes/ur5/visual/base.dae", "meshes/ur5/visual/nothere.dae", 1)
    path = tmp_path / "ur5_bad.urdf"
    path.write_text(bad)
    from udetask.robot.urdf_check import check_urdf

    with pytest.raises(RobotError, match=r"nothere\.dae"):
        check_urdf(path)
