"""Continuous joints (Pinocchio's nq = 2, nv = 1): locking one at an angle, and inverse
kinematics that crosses its ±π seam, also while the position-limit clip is active."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, l1, l2

from udetask.errors import RobotError
from udetask.robot import Robot

TWOLINK = ROOT / "robots" / "twolink.urdf"
ELBOW = '<joint name="joint2" type="continuous">'


def _twolink_variant(tmp_path, elbow: str, name: str):
    """robots/twolink.urdf with the elbow joint's element replaced by ``elbow``."""
    text = TWOLINK.read_text()
    start = text.index(ELBOW)
    end = text.index("</joint>", start) + len("</joint>")
    path = tmp_path / name
    path.write_text(text[:start] + elbow + text[end:])
    return path


def _limited_elbow(tmp_path, kind: str, lower: float, upper: float, name: str):
    """robots/twolink.urdf with a ``kind`` (revolute or prismatic) elbow in [lower, upper]."""
    return _twolink_variant(tmp_path, f"""
  <joint name="joint2" type="{kind}">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="5.0" velocity="100.0" lower="{lower}" upper="{upper}"/>
  </joint>""", name)


@pytest.mark.parametrize("angle", [0.7, -2.9, 3.1])
def test_a_locked_continuous_joint_is_the_joint_fixed_at_that_angle(tmp_path, twolink, angle):
    locked = Robot.from_urdf(TWOLINK, "tip", ["x"], load_visuals=False,
                             locked_joints={"joint2": angle})
    assert locked.n == 1 and "joint2" not in locked.model.names
    # written by hand: a fixed joint turned by the angle about the elbow axis -y
    fixed = Robot.from_urdf(_twolink_variant(tmp_path, f"""
  <joint name="joint2" type="fixed">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.35 0 0" rpy="0 {-angle!r} 0"/>
  </joint>""", "fixed.urdf"), "tip", ["x"], load_visuals=False)
    rng = np.random.default_rng(2)
    for q1 in rng.uniform(-np.pi, np.pi, 5):
        v = rng.normal(size=1)
        a, b = locked.evaluate(locked.configuration([q1]), v), fixed.evaluate(
            fixed.configuration([q1]), v)
        np.testing.assert_allclose(a.M, b.M, rtol=1e-12)
        np.testing.assert_allclose(a.g, b.g, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-15)
        # and the unlocked arm held at the angle: its first joint sees the same arm
        full = twolink.evaluate(twolink.configuration([q1, angle]), np.r_[v, 0.0])
        np.testing.assert_allclose(a.M[0, 0], full.M[0, 0], rtol=1e-12)
        np.testing.assert_allclose(a.g[0], full.g[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.x[0], full.x[0], rtol=1e-12, atol=1e-15)


def test_inverse_kinematics_crosses_the_seam_of_a_continuous_joint(twolink):
    """Seeded just past -π, the shoulder ends just below +π (the same side of the circle)."""
    goal = np.array([np.pi - 0.05, 2.5])
    target = twolink.task_position(twolink.configuration(goal))
    q = twolink.inverse_kinematics(target, twolink.configuration([-np.pi + 0.02, 2.6]))
    np.testing.assert_allclose(twolink.joint_angles(q), goal, atol=1e-9)
    np.testing.assert_allclose(np.hypot(*q[:2]), 1.0, atol=1e-14)   # (cos, sin) on the circle


@pytest.mark.parametrize("shoulder", [np.pi - 0.02, -np.pi + 0.02])
def test_inverse_kinematics_clips_a_limited_joint_beside_a_continuous_one(tmp_path, shoulder):
    """The elbow limited to [0.2, 2.8] rad, the shoulder continuous: reaching x = -0.654 m
    needs the arm nearly straight, so the projected Newton step holds the elbow on its
    clip bound (2 % of the range inside the limit) while the shoulder, seeded either side
    of the ±π seam, turns to the one angle that puts the tip there."""
    path = _limited_elbow(tmp_path, "revolute", 0.2, 2.8, "limited.urdf")
    arm = Robot.from_urdf(path, "tip", ["x"], load_visuals=False)
    bound = 0.2 + 0.02 * (2.8 - 0.2)
    reach_x = -0.654
    q = arm.inverse_kinematics(np.array([reach_x]), arm.configuration([shoulder, 0.3]))
    q1, q2 = arm.joint_angles(q)
    assert q2 == pytest.approx(bound, abs=1e-12)                       # the clip acted
    assert l1 * np.cos(q1) + l2 * np.cos(q1 + q2) == pytest.approx(reach_x, abs=1e-11)
    # the shoulder angle from the closed form: x = r cos(q1 + φ), r and φ of the bent elbow,
    # so q1 = ±arccos(x / r) - φ (mod 2π), and joint_angles reports it in (-π, π]
    r = np.hypot(l1 + l2 * np.cos(q2), l2 * np.sin(q2))
    phi = np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    roots = np.angle(np.exp(1j * (np.array([1, -1]) * np.arccos(reach_x / r) - phi)))
    assert -np.pi < q1 <= np.pi
    assert np.min(np.abs(roots - q1)) < 1e-9, (q1, roots)
    np.testing.assert_allclose(np.hypot(*q[:2]), 1.0, atol=1e-14)


@pytest.mark.parametrize("kind,lower,upper,unit", [("revolute", 0.2, 2.8, "rad"),
                                                   ("prismatic", 0.0, 0.2, "m")])
def test_a_joint_is_locked_only_within_its_urdf_position_limits(tmp_path, kind, lower, upper,
                                                                unit):
    """Inside [lower, upper] (ends included) the elbow locks; beyond either end it is refused
    naming robot.locked_joints.joint2 and the limits.  A continuous joint has none (the tests
    above lock one at any angle)."""
    path = _limited_elbow(tmp_path, kind, lower, upper, f"{kind}.urdf")
    span = upper - lower
    for value in (lower, (lower + upper) / 2, upper):
        arm = Robot.from_urdf(path, "tip", ["x"], load_visuals=False,
                              locked_joints={"joint2": value})
        assert arm.n == 1
    for value in (lower - 0.01 * span, upper + 0.01 * span):
        with pytest.raises(RobotError) as refused:
            Robot.from_urdf(path, "tip", ["x"], load_visuals=False,
                            locked_joints={"joint2": value})
        assert refused.value.field == "robot.locked_joints.joint2"
        assert f"[{lower:g}, {upper:g}] {unit}" in refused.value.detail


def test_a_redundant_arm_with_continuous_and_limited_joints_runs(tmp_path):
    # joint1 continuous (no limit), joint2 revolute with limits, one task axis: the posture's
    # limit band acts on joint2 alone (joint1's edges are -inf, +inf: no edge).  The engine
    # refused such an arm ("Posture.low is not finite", a traceback) before.
    from conftest import load

    from udetask.spec import resolve

    path = _limited_elbow(tmp_path, "revolute", 0.3, 2.8, "mixed.urdf")
    spec = resolve(load("twolink.yaml", f"robot.urdf={path}", "task.axes=[x]",
                        "task.origin=[0.0]", "reference.desired=['0.2*sin(pi*t)']",
                        "reference.lower=['0.21']", "reference.upper=['0.21']",
                        "initial.position=[0.0]", "initial.seed=[1.0, 2.0]",
                        "initial.velocity=[0.0, 0.0]", "plant.disturbance=['sin(t)', 'sin(t)']",
                        "controller.T=[0.014]", "simulation.duration=0.5"))
    posture = spec.controller.setup.posture
    low, high = posture._edges
    assert np.isneginf(low[0]) and np.isposinf(high[0])      # the continuous joint: no edge
    assert np.isclose(low[1], 0.3 + 0.1 * 2.5) and np.isclose(high[1], 2.8 - 0.1 * 2.5)
    result = spec.run()
    assert result.status == "ok", result.reason
