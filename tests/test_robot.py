"""The robot layer against independent references: closed forms and finite differences."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import closed_form, l1, l2


def test_twolink_matches_section_4_1_closed_forms(twolink, rng):
    for _ in range(25):
        angles = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.normal(size=2) * 3
        terms = twolink.evaluate(twolink.configuration(angles), dq)
        M, C, G, J = closed_form(angles, dq)
        np.testing.assert_allclose(terms.M, M, atol=1e-10)
        np.testing.assert_allclose(terms.C, C, atol=1e-10)
        np.testing.assert_allclose(terms.g, G, atol=1e-10)
        np.testing.assert_allclose(terms.J, J, atol=1e-10)
        tip = [l1 * np.cos(angles[0]) + l2 * np.cos(angles.sum()),
               l1 * np.sin(angles[0]) + l2 * np.sin(angles.sum())]
        np.testing.assert_allclose(terms.x, tip, atol=1e-12)


def _along(robot, q, v, h):
    return pin.integrate(robot.model, q, v * h)


def test_jdot_matches_finite_differences(twolink, rng):
    for _ in range(10):
        q = twolink.configuration(rng.uniform(-3, 3, 2))
        v = rng.normal(size=2)
        h = 1e-6
        fd = (twolink.task_jacobian(_along(twolink, q, v, h)) -
              twolink.task_jacobian(_along(twolink, q, v, -h))) / (2 * h)
        terms = twolink.evaluate(q, v)
        np.testing.assert_allclose(terms.J_dot, fd, atol=1e-7)
        np.testing.assert_allclose(terms.J_dot_v, fd @ v, atol=1e-7)


def test_square_task_terms_equal_eq5(twolink, rng):
    """Λ, J̄ᵀ, μ, g_x reduce to eq. (5)'s J^{-T} M J^{-1}, J^{-T}, C_x x2, J^{-T} G."""
    for _ in range(10):
        angles = rng.uniform(-3, 3, 2)
        angles[1] = rng.choice([-1, 1]) * rng.uniform(0.4, 2.7)
        dq = rng.normal(size=2)
        t = twolink.evaluate(twolink.configuration(angles), dq)
        Ji = np.linalg.inv(t.J)
        Mx = Ji.T @ t.M @ Ji
        Cx = Ji.T @ (t.C - t.M @ Ji @ t.J_dot) @ Ji
        np.testing.assert_allclose(t.task_inertia, Mx, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(t.force_map, Ji.T, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(t.task_coriolis, Cx @ t.x_dot, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(t.task_gravity, Ji.T @ t.g, rtol=1e-10, atol=1e-10)
        # Property 2: Ṁ_x = C_x + C_xᵀ, so Λ̇ẋ = (C_x + C_xᵀ) ẋ
        np.testing.assert_allclose(t.lamdot_xdot, (Cx + Cx.T) @ t.x_dot,
                                   rtol=1e-9, atol=1e-10)


def test_task_inertia_rate_matches_finite_differences(twolink, rng):
    q = twolink.configuration([0.4, 1.3])
    v = np.array([0.7, -1.1])
    h = 1e-6
    lam = [twolink.evaluate(_along(twolink, q, v, s * h), v).task_inertia for s in (1, -1)]
    fd = (lam[0] - lam[1]) / (2 * h)
    t = twolink.evaluate(q, v)
    np.testing.assert_allclose(t.lamdot_xdot, fd @ t.x_dot, atol=1e-7)


def test_inverse_kinematics_picks_the_seeded_elbow_branch(twolink):
    target = np.array([0.235, 0.205])
    up = twolink.joint_angles(twolink.inverse_kinematics(target, twolink.configuration([0, 2])))
    down = twolink.joint_angles(twolink.inverse_kinematics(target,
                                                           twolink.configuration([0, -2])))
    assert up[1] > 0 > down[1]
    cos_q2 = (target @ target - l1**2 - l2**2) / (2 * l1 * l2)   # law of cosines
    assert up[1] == pytest.approx(np.arccos(cos_q2), abs=1e-9)
    np.testing.assert_allclose(twolink.task_position(twolink.configuration(up)), target,
                               atol=1e-11)


def test_null_space_torque_leaves_task_acceleration_alone(twolink):
    """Nᵀ τ0 = τ0 - Jᵀ J̄ᵀ τ0 is zero for a square J (and in general does not move ẍ)."""
    t = twolink.evaluate(twolink.configuration([0.3, 1.0]), np.zeros(2))
    tau = t.joint_torque(np.zeros(2), np.array([3.0, -2.0]))
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)


def test_a_model_changed_in_place_is_what_the_next_evaluation_uses():
    import pinocchio as pin
    from conftest import load

    from udetask.spec import resolve

    robot = resolve(load("twolink.yaml", "simulation.duration=0.05")).robot
    q = robot.configuration(np.array([0.3, 0.9]))
    assert np.abs(robot.evaluate(q, np.zeros(2)).g).max() > 1.0
    robot.model.gravity = pin.Motion.Zero()
    np.testing.assert_array_equal(robot.evaluate(q, np.zeros(2)).g, np.zeros(2))


def test_a_frame_or_joint_name_typo_gets_the_close_name():
    # (an outside tester: the frames and joints were listed, without the close one)
    from udetask.errors import RobotError
    from udetask.robot.model import Robot

    urdf = Path(__file__).resolve().parent.parent / "robots" / "twolink.urdf"
    with pytest.raises(RobotError, match="did you mean 'tip'"):
        Robot.from_urdf(urdf, "tpi", ["x", "z"])
    with pytest.raises(RobotError, match="did you mean 'joint2'"):
        Robot.from_urdf(urdf, "tip", ["x"], locked_joints={"joint_2": 0.1})
