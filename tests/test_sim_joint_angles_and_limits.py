"""Continuous joints and URDF limits in the closed loop (the engine).

* A continuous joint's angle is defined modulo 2π: an arm whose posture reference puts a
  continuous joint at π tracks exactly as its twin whose joint zero is turned by π (the same
  physics), although its angle crosses ±π all the time.
* A run that leaves a URDF limit does not end ``ok`` (``on_joint_limit: warn``, the default:
  ``joint_limit_exceeded`` with the worst excess and the time beyond; ``stop``: ``joint_limit``;
  ``ignore``: ``ok``); prismatic joints are reported in m and m/s.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from udetask.errors import InfeasibleStartError
from udetask.loading import config_from_dict
from udetask.spec import resolve

LINK = """
  <link name="{name}">
    <inertial><origin xyz="{cx} 0 0"/><mass value="{mass}"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{iyy}"/></inertial>
  </link>"""


def planar_arm(path, third_zero_turned: bool, velocity_limit: float = 100.0) -> str:
    """A vertical 3-link arm of continuous joints about -y (the x-z plane); with
    ``third_zero_turned`` the third joint's zero is turned by π (the link then points back
    along the second at angle 0: the same arm, its third angle shifted by π)."""
    lengths, masses = (0.4, 0.3, 0.2), (1.5, 1.0, 0.6)
    parts = ['<?xml version="1.0"?>\n<robot name="planar3">\n  <link name="base"/>']
    parent, offset = "base", 0.0
    for i, (length, mass) in enumerate(zip(lengths, masses), start=1):
        rpy = f"0 {math.pi!r} 0" if (i == 3 and third_zero_turned) else "0 0 0"
        parts.append(f"""
  <joint name="j{i}" type="continuous">
    <parent link="{parent}"/><child link="l{i}"/>
    <origin xyz="{offset} 0 0" rpy="{rpy}"/><axis xyz="0 -1 0"/>
    <limit effort="100" velocity="{velocity_limit if i == 1 else 100.0}"/>
  </joint>""")
        parts.append(LINK.format(name=f"l{i}", cx=length / 2, mass=mass,
                                 iyy=mass * length**2 / 12))
        parent, offset = f"l{i}", length
    parts.append(f"""
  <joint name="tip_joint" type="fixed"><parent link="l3"/><child link="tip"/>
    <origin xyz="{lengths[-1]} 0 0"/></joint>
  <link name="tip"/>
</robot>
""")
    path.write_text("".join(parts))
    return str(path)


def _config(urdf: str, q0, centre, radius: float = 0.02, **simulation):
    return config_from_dict({          # y is the tip relative to its start (task.origin)
        "robot": {"urdf": urdf, "end_effector": "tip"},
        "task": {"axes": ["x", "z"], "origin": list(centre)},
        "reference": {
            "desired": [f"{radius}*sin(pi*t)", f"{radius}*(cos(pi*t) - 1)"],
            "lower": ["0.08", "0.08"], "upper": ["0.08", "0.08"]},
        "initial": {"q": list(q0), "velocity": [0.0, 0.0, 0.0]},
        "plant": {"uncertainty": {"type": "scaled", "inertia": 0.9, "coriolis": 0.8,
                                  "gravity": 0.9},
                  "torque_limit": [100.0, 100.0, 100.0]},
        "controller": {"name": "ude"},
        "simulation": {"duration": 2.0, "dt": 1e-3, "log_interval": 0.01, **simulation},
        "metrics": {"max_error_after": 0.5},
    })


def _tip(urdf: str, q) -> tuple[float, float]:
    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    config = pin.neutral(model)
    config = pin.integrate(model, config, np.asarray(q, float))
    pin.framesForwardKinematics(model, data, config)
    p = data.oMf[model.getFrameId("tip")].translation
    return float(p[0]), float(p[2])


def test_a_continuous_joint_at_pi_tracks_as_its_turned_twin(tmp_path):
    at_pi = planar_arm(tmp_path / "at_pi.urdf", third_zero_turned=False)
    twin = planar_arm(tmp_path / "twin.urdf", third_zero_turned=True)
    q0, q0_twin = [0.3, 1.2, math.pi], [0.3, 1.2, 0.0]
    centre = _tip(at_pi, q0)
    np.testing.assert_allclose(_tip(twin, q0_twin), centre, atol=1e-12)
    a = resolve(_config(at_pi, q0, centre)).run()
    b = resolve(_config(twin, q0_twin, centre)).run()
    assert a.engine == b.engine == "compiled"
    assert b.status == "ok", b.reason
    assert a.status == "ok", a.reason
    q3 = a.series["q"][:, 2]
    assert (q3 > math.pi).any() and (q3 < math.pi).any()   # the angle does cross ±π
    np.testing.assert_allclose(a.series["y"], b.series["y"], atol=1e-9)
    np.testing.assert_allclose(a.series["q"][:, 2] - math.pi, b.series["q"][:, 2], atol=1e-9)
    np.testing.assert_allclose(a.series["tau_cmd"], b.series["tau_cmd"], atol=1e-6)
    assert max(a.metrics().max_error) < 1e-3


def test_the_posture_error_is_taken_modulo_two_pi(twolink):
    from udetask.controllers.base import PostureTask

    # at rest, with no damping and no limit push, the engine's τ0 = M K_p e + G: e read back
    # from τ0 is the posture error, modulo 2π on the continuous joint only
    k_p = 2.0
    task = PostureTask(k_p, 0.0, np.array([math.pi, math.pi]), lambda q: q,
                       continuous=np.array([True, False]))
    angles = np.array([-math.pi + 0.1, -math.pi + 0.1])
    terms = twolink.evaluate(twolink.configuration(angles), np.zeros(2))
    error = np.linalg.solve(terms.M, task.torque(terms, twolink) - terms.g) / k_p
    np.testing.assert_allclose(error, [-0.1, 2 * math.pi - 0.1], atol=1e-12)


def _limited_run(tmp_path, on_joint_limit):
    urdf = planar_arm(tmp_path / "slow.urdf", third_zero_turned=False, velocity_limit=0.05)
    q0 = [0.3, 1.2, 0.8]
    return resolve(_config(urdf, q0, _tip(urdf, q0), radius=0.03,
                           on_joint_limit=on_joint_limit)).run()


def test_a_run_beyond_a_velocity_limit_does_not_end_ok(tmp_path):
    res = _limited_run(tmp_path, "warn")
    assert res.engine == "compiled"
    assert res.status == "joint_limit_exceeded"
    assert res.t_end == pytest.approx(2.0)                  # it ran to the end
    m = res.metrics()
    velocity = m.joint_limit_violations["velocity"]
    dq = np.abs(res.series["dq"][:, 0])
    # the worst excess over every step is at least the worst logged one, and names it
    assert velocity["worst_joint"] == "j1"
    assert velocity["worst_value"] is not None
    assert abs(velocity["worst_value"]) >= dq.max() - 1e-12
    assert velocity["worst_excess"] == pytest.approx(abs(velocity["worst_value"]) - 0.05)
    assert velocity["unit"] == "rad/s"
    beyond = velocity["time_beyond_s"]
    logged_share = np.mean(dq > 0.05) * 2.0
    assert beyond == pytest.approx(logged_share, abs=0.05)
    text = next(w for w in m.warnings if "velocity limit" in w)
    assert "'j1'" in text and f"{abs(velocity['worst_value']):.4g}" in text
    assert f"{beyond:.4g} s beyond" in text
    assert res.reason.startswith("joint 'j1' beyond its URDF velocity limit")


def test_ignore_leaves_ok_and_stop_stops(tmp_path):
    ignored = _limited_run(tmp_path, "ignore")
    assert ignored.status == "ok"
    assert not any("limit" in w for w in ignored.warnings)
    stopped = _limited_run(tmp_path, "stop")
    assert stopped.status == "joint_limit"
    assert stopped.t_end < 2.0


GANTRY = """<?xml version="1.0"?>
<robot name="gantry">
  <link name="base"/>
  <joint name="lift" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="0 0 1"/><limit lower="-0.5" upper="0.5" effort="200" velocity="0.04"/></joint>
  <link name="carriage"><inertial><mass value="2"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="slide" type="prismatic"><parent link="carriage"/><child link="tool"/>
    <axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="200" velocity="1.0"/></joint>
  <link name="tool"><inertial><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
</robot>
"""


def test_prismatic_joints_are_reported_in_metres(tmp_path):
    path = tmp_path / "gantry.urdf"
    path.write_text(GANTRY)
    cfg = config_from_dict({
        "robot": {"urdf": str(path), "end_effector": "tool"},
        "task": {"axes": ["x", "z"]},
        "reference": {"desired": ["0.03*sin(pi*t)", "0.03*(cos(pi*t) - 1)"],
                      "lower": ["0.1", "0.1"], "upper": ["0.1", "0.1"]},
        "initial": {"q": [0.0, 0.0], "velocity": [0.0, 0.0]},
        "plant": {"torque_limit": [200.0, 200.0]},
        "controller": {"name": "ude"},
        "simulation": {"duration": 1.0},
    })
    spec = resolve(cfg)
    assert spec.robot.joint_kinds == ["prismatic", "prismatic"]
    res = spec.run()
    assert res.status == "joint_limit_exceeded"
    text = next(w for w in res.warnings if "velocity limit" in w)
    assert "'lift'" in text and "m/s" in text and "rad" not in text
    assert res.metrics().joint_limit_violations["velocity"]["unit"] == "m/s"


def test_a_prismatic_start_beyond_its_limit_is_refused_in_metres(tmp_path):
    path = tmp_path / "gantry.urdf"
    path.write_text(GANTRY)
    base = {"robot": {"urdf": str(path), "end_effector": "tool"}, "task": {"axes": ["x", "z"]},
            "reference": {"desired": ["0", "0"], "lower": ["1", "1"], "upper": ["1", "1"]},
            "plant": {"torque_limit": 200.0}, "simulation": {"duration": 0.1}}
    with pytest.raises(InfeasibleStartError, match=r"'lift' at 0\.6 m, outside") as info:
        resolve(config_from_dict({**base, "initial": {"q": [0.6, 0.0]}}))
    assert info.value.field == "initial.q" and " rad" not in str(info.value)
