"""Every arm gives the right answer or says why not: the acceleration-level posture, the
orientation hold, joint limits, base placement, the step-size check, the accuracy monitor,
the near-bound warning."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import CONFIGS, DATA, load

from udetask.errors import ConfigError
from udetask.loading import config_from_dict
from udetask.spec import resolve


def _posture_error(spec, duration_steps=600):
    """Joint-space distance from the posture reference over time, from a posture offset."""
    res = spec.run()
    ref = spec.controller.setup.posture.reference
    return res.time, np.linalg.norm(res.series["q"] - ref, axis=1)


def _panda_spec(scale_link: int | None):
    # the end-effector held still: every joint motion is the posture's, in the null space
    cfg = load("panda.yaml", "simulation.duration=1.5", "plant.disturbance=null",
               "plant.uncertainty={type: scaled, inertia: 1, coriolis: 1, gravity: 1}",
               "reference.desired=['0.05', '0', '0.0866']", "plant.torque_limit=100000",
               "initial.position=[0.05, 0.0, 0.0866]",
               "task.posture.q=[0.1, -0.6, 0.1, -2.1, 0.1, 1.7, 0.9]")
    spec = resolve(cfg)
    if scale_link is not None:          # a link 100 times heavier, in the model and the plant
        inertia = spec.robot.model.inertias[scale_link]
        spec.robot.model.inertias[scale_link] = pin.Inertia(
            inertia.mass * 100, inertia.lever, inertia.inertia * 100)
        spec.robot._bind_data()
    return spec


@pytest.mark.slow
def test_posture_modes_do_not_depend_on_link_inertia():
    t, base = _posture_error(_panda_spec(None))
    _, heavy = _posture_error(_panda_spec(6))
    moved = np.abs(base - base[0]).max()
    assert moved > 0.1                          # the posture does move the arm...
    late = t > 1.0
    assert np.ptp(base[late]) < 0.02 * moved    # ...and settles within a second (ω = 20 /s)
    # whatever the link inertia, the same modes: the same normalised step response (where it
    # settles moves a little, as the M-weighted null space does)
    def shape(e):
        return (e - e[0]) / (e[-1] - e[0])

    np.testing.assert_allclose(shape(heavy), shape(base), atol=0.05)


def test_orientation_hold_keeps_the_tool_orientation_on_the_ur5_circle():
    spec = resolve(load("ur5.yaml", "simulation.duration=4", "task.orientation=hold"))
    res = spec.run()
    assert res.status == "ok", res.reason
    robot = spec.robot
    R0 = robot.frame_rotation(spec.q0)
    angles = [np.linalg.norm(pin.log3(R0.T @ robot.frame_rotation(robot.configuration(q))))
              for q in res.series["q"][::10]]
    free = resolve(load("ur5.yaml", "simulation.duration=4")).run()
    free_angles = [np.linalg.norm(pin.log3(R0.T @ robot.frame_rotation(robot.configuration(q))))
                   for q in free.series["q"][::10]]
    assert max(angles) < np.deg2rad(1.0), np.rad2deg(max(angles))
    assert max(free_angles) > 5 * max(angles)            # without the hold it drifts
    assert max(res.metrics().max_error) < 1e-3


def test_orientation_hold_needs_redundancy():
    with pytest.raises(ConfigError, match="needs joints beyond") as info:
        resolve(load("twolink.yaml", "task.orientation=hold"))
    assert info.value.field == "task.orientation"


def test_joint_limit_counting_against_a_hand_made_trajectory():
    from udetask.results import SimResult

    t = np.linspace(0, 1, 11)
    q = np.zeros((11, 2))
    q[3:6, 0] = [1.2, 1.4, 1.1]          # joint 1 beyond its upper limit 1.0 at 3 samples
    dq = np.zeros((11, 2))
    dq[8, 1] = -3.5                      # joint 2 faster than 2 rad/s once
    series = {"q": q, "dq": dq, "y": np.zeros((11, 1)), "yd": np.zeros((11, 1)),
              "bound_lower": -np.ones((11, 1)), "bound_upper": np.ones((11, 1)),
              "tau_cmd": np.zeros((11, 2)), "tau_applied": np.zeros((11, 2))}
    res = SimResult(t, series, ["x"], ["a", "b"], np.ones(2), "x",
                    joint_limits={"lower": np.array([-1.0, -np.inf]),
                                  "upper": np.array([1.0, np.inf]),
                                  "velocity": np.array([np.inf, 2.0])})
    v = res.metrics().joint_limit_violations
    assert v["position"]["samples"] == 3 and v["position"]["worst_joint"] == "a"
    assert v["position"]["worst_excess"] == pytest.approx(0.4)
    assert v["velocity"]["samples"] == 1 and v["velocity"]["worst_joint"] == "b"
    assert v["velocity"]["worst_excess"] == pytest.approx(1.5)


def test_a_run_leaving_a_joint_limit_warns_or_stops():
    tight = "simulation.duration=0.5"
    # the Z1's wrist roll 1 rad/s velocity limit is easy to exceed from a 5 cm start offset
    common = [tight, "initial.position=[0.0, 0.0, 0.052]"]
    warned = resolve(load("z1.yaml", *common)).run()
    assert warned.status == "joint_limit_exceeded"          # ran to the end, but not ok
    assert warned.t_end == 0.5
    assert any("beyond its URDF velocity limit" in w for w in warned.warnings), warned.warnings
    assert warned.metrics().joint_limit_samples("velocity") > 0
    stopped = resolve(load("z1.yaml", *common, "simulation.on_joint_limit=stop")).run()
    assert stopped.status == "joint_limit" and "limit" in stopped.reason
    ignored = resolve(load("z1.yaml", *common, "simulation.on_joint_limit=ignore")).run()
    assert ignored.status == "ok"
    assert not any("URDF" in w for w in ignored.warnings)
    assert ignored.metrics().joint_limit_samples("velocity") > 0      # still counted


def _twolink_cfg(extra: dict):
    base = {"robot": {"urdf": str(CONFIGS.parent / "robots" / "twolink.urdf"),
                      "end_effector": "tip"},
            "task": {"axes": ["x", "z"]},
            "reference": {"desired": ["0.2*sin(pi*t)", "0.2*cos(pi*t)"],
                          "lower": ["0.3", "0.3"], "upper": ["0.3", "0.3"]},
            "initial": {"position": [0.01, 0.19], "seed": [1.0, 1.0]},
            "plant": {"torque_limit": [15, 5]},
            "simulation": {"duration": 0.5}}
    base.update(extra)
    return config_from_dict(base)


def test_base_placement_gives_the_same_motion_as_a_rotated_arm():
    # the arm turned 90 degrees about the vertical: its x-z motion becomes a y-z motion
    plain = resolve(_twolink_cfg({})).run()
    turned_cfg = _twolink_cfg({})
    data = turned_cfg.model_dump(mode="json")
    data["robot"]["base"] = {"position": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, np.pi / 2]}
    data["task"]["axes"] = ["y", "z"]
    turned = resolve(config_from_dict(data)).run()
    assert plain.status == turned.status == "ok"
    np.testing.assert_allclose(turned.series["y"], plain.series["y"], atol=1e-9)
    np.testing.assert_allclose(turned.series["q"], plain.series["q"], atol=1e-9)


def test_a_base_placement_moves_the_end_effector():
    cfg = _twolink_cfg({})
    data = cfg.model_dump(mode="json")
    data["robot"]["base"] = {"position": [0.0, 0.0, 0.5], "rpy": [0.0, 0.0, 0.0]}
    data["task"]["origin"] = [0.0, 0.5]
    spec = resolve(config_from_dict(data))
    plain = resolve(cfg)
    np.testing.assert_allclose(spec.robot.task_position(spec.q0),
                               plain.robot.task_position(plain.q0), atol=1e-9)


@pytest.mark.parametrize("case, overrides", [
    ("twolink.yaml", ["controller.c2=3000"]),
    ("panda.yaml", ["task.posture={stiffness: 400, damping: 6000}"]),
])
def test_a_dt_beyond_the_stability_limit_is_refused_before_simulating(case, overrides):
    with pytest.raises(ConfigError, match="stability limit") as info:
        resolve(load(case, *overrides))
    assert info.value.field == "simulation.dt"
    assert "needs dt <=" in info.value.detail


def test_the_stability_limit_of_a_real_axis_mode():
    from udetask.sim.stability import max_stable_step, rk4_amplification

    assert max_stable_step(-1000.0) == pytest.approx(2.785e-3, rel=1e-3)
    assert rk4_amplification(-2.78) < 1 < rk4_amplification(-2.8)


def test_a_run_made_unstable_on_purpose_ends_inaccurate_never_ok():
    # the step check off, a posture so stiff that dt = 1e-3 is far beyond RK4's limit
    res = resolve(load("panda.yaml", "simulation.duration=1", "simulation.check_step=false",
                       "task.posture={stiffness: 400, damping: 6000}")).run()
    assert res.status == "inaccurate", (res.status, res.reason)
    assert "simulation.dt" in res.reason
    # a milder excess that does not blow up is caught by the local-error estimate
    res = resolve(load("twolink.yaml", "simulation.duration=1", "simulation.check_step=false",
                       "simulation.dt=0.0095", "simulation.log_interval=0.0095",
                       "simulation.accuracy_check_every=1")).run()
    assert res.status == "inaccurate", (res.status, res.reason)


def test_the_accuracy_estimate_is_recorded():
    m = resolve(load("twolink.yaml", "simulation.duration=0.5")).run().metrics()
    assert 0 < m.accuracy["max_local_error"] < m.accuracy["tolerance"]
    assert m.to_json()["accuracy"]["every_steps"] == 100


def test_a_path_near_its_bound_is_warned_about():
    spec = resolve(load("twolink.yaml", "simulation.duration=1",
                        "reference.upper=['0.24', '0.2003']", "initial.position=[0.235, 0.195]"))
    assert any("within 0.3 mm of its upper bound on axis z at t=0" in w for w in spec.warnings)
    assert not resolve(load("twolink.yaml", "simulation.duration=1")).warnings


def test_a_start_outside_the_joint_limits_is_refused(tmp_path):
    text = (DATA / "onelink.urdf").read_text().replace('lower="-100" upper="100"',
                                                       'lower="-0.2" upper="0.2"')
    (tmp_path / "arm.urdf").write_text(text)
    cfg = config_from_dict({
        "robot": {"urdf": str(tmp_path / "arm.urdf"), "end_effector": "tip"},
        "task": {"axes": ["y"]},
        "reference": {"desired": ["0"], "lower": ["10"], "upper": ["10"]},
        "initial": {"q": [0.5]}, "plant": {"torque_limit": [10]},
        "simulation": {"duration": 0.1}})
    with pytest.raises(ConfigError, match="outside its URDF limits") as info:
        resolve(cfg)
    assert info.value.field == "initial.q"
