"""The closed loop's lighter task-space passes (src/engine/terms.hpp without the Coriolis
matrix: M, G and C q̇ from one sweep over Pinocchio's joint Jacobians and their time variation,
src/engine/world_dynamics.hpp; Λ̇ẋ from Ṁu computed in O(n)) against the full terms
(Pinocchio's CRBA, gravity and Coriolis matrix: what a Python plugin reads and what the numpy
oracle reproduces), at random states of every shipped arm and of models with every joint type
the sweep takes, against Pinocchio's own CRBA, gravity and RNEA: every quantity to 1e-12."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import load

from udetask.engine import core
from udetask.robot.task_space import TaskTerms
from udetask.spec import resolve

ARMS = ["twolink.yaml", "panda.yaml", "ur5.yaml", "ur10.yaml", "z1.yaml", "so101.yaml"]
FIELDS = ("M", "M_inv", "Cv", "g", "J", "J_dot", "x", "task_inertia", "task_inertia_inv",
          "force_map", "vec", "frame_jacobian", "rotation")


@pytest.mark.parametrize("config", ARMS)
def test_the_lighter_passes_give_the_full_terms(config):
    robot = resolve(load(config, "simulation.duration=0.05")).robot
    rng = np.random.default_rng(23)
    low = np.where(np.isfinite(robot.position_lower), robot.position_lower, -np.pi)
    high = np.where(np.isfinite(robot.position_upper), robot.position_upper, np.pi)
    worst = 0.0
    for _ in range(20):
        q = robot.configuration(rng.uniform(low, high))
        v = rng.normal(0.0, 1.5, robot.n)
        full, light = robot.workspace(), robot.workspace()
        try:
            robot.arm.evaluate(q, v, full, coriolis_matrix=True)
        except np.linalg.LinAlgError:
            continue                          # a singular draw: nothing to compare
        robot.arm.evaluate(q, v, light, coriolis_matrix=False)
        for name in FIELDS:
            a, b = np.asarray(getattr(light, name)), np.asarray(getattr(full, name))
            scale = max(1.0, float(np.max(np.abs(b))))
            error = float(np.max(np.abs(a - b))) / scale
            assert error <= 1e-12, (config, name, error)
            worst = max(worst, error)
        assert abs(light.sigma_min - full.sigma_min) <= 1e-12 * max(1.0, full.sigma_min)
        assert light.damped == full.damped
        assert not light.C.any()              # C itself is not formed on this path
        assert full.C.any()
    assert worst > 0.0 or config == "twolink.yaml"   # the paths differ in rounding, or agree
    # every shipped arm's joints have one degree of freedom: the lighter passes take
    # udetask's kinematics (one_dof_kinematics.hpp), not Pinocchio's pass
    assert robot.arm.one_dof_kinematics


def test_the_lighter_passes_are_what_a_compiled_run_uses():
    # a run with the built-in law (lighter passes) and the same run through a Python law that
    # only calls the built-in one (full terms, C formed for the plugin) agree to rounding
    from udetask.controllers.ude import UDEController

    spec = resolve(load("panda.yaml", "simulation.duration=0.3"))
    fast = spec.run()

    class Same(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            return super().compute(t, terms, ref, state, want_signals)

    plugin = resolve(load("panda.yaml", "simulation.duration=0.3"))
    plugin.controller.__class__ = Same
    slow = plugin.run()
    assert (fast.law, slow.law) == ("compiled", "python")
    for key, series in fast.series.items():
        np.testing.assert_allclose(series, slow.series[key], rtol=1e-9, atol=1e-9, err_msg=key)


def _random_body(rng):
    """A placement and a spatial inertia from ``rng`` (positive definite about the CoM)."""
    axis = rng.normal(size=3)
    rotation = pin.AngleAxis(rng.uniform(0, np.pi), axis / np.linalg.norm(axis)).matrix()
    placement = pin.SE3(rotation, rng.uniform(-0.3, 0.3, 3))
    a = rng.normal(size=(3, 3))
    inertia = pin.Inertia(rng.uniform(0.5, 3.0), rng.uniform(-0.1, 0.1, 3),
                          a @ a.T * 0.05 + 0.02 * np.eye(3))
    return placement, inertia


def _tree(joints, rng):
    """A model of ``joints`` [(parent index, JointModel), ...] with random bodies, and the
    frame of its last joint."""
    model = pin.Model()
    ids = [0]
    for parent, joint in joints:
        placement, inertia = _random_body(rng)
        jid = model.addJoint(ids[parent], joint, placement, f"j{len(ids)}")
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        ids.append(jid)
    tip = pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.2]))
    frame = model.addFrame(pin.Frame("tip", ids[-1], 0, tip, pin.FrameType.OP_FRAME))
    return model, frame


# every joint a URDF gives Pinocchio (revolute, continuous, prismatic, floating, planar) and
# the other constant-subspace joints, in one tree with branches
EVERY_JOINT = [(0, pin.JointModelFreeFlyer()), (1, pin.JointModelRX()), (2, pin.JointModelRUBZ()),
               (3, pin.JointModelPY()), (4, pin.JointModelPlanar()), (5, pin.JointModelSpherical()),
               (4, pin.JointModelTranslation()),
               (4, pin.JointModelRevoluteUnaligned(np.array([0.3, 0.5, 0.8]) / np.sqrt(0.98))),
               (8, pin.JointModelPrismaticUnaligned(np.array([0.6, 0.0, 0.8]))),
               (9, pin.JointModelRY()), (10, pin.JointModelHZ(0.2)), (11, pin.JointModelRZ())]


def _unit(*v):
    return np.array(v) / np.linalg.norm(v)


# every joint udetask's own kinematics pass takes (one_dof_kinematics.hpp): revolute, continuous
# and prismatic, about or along x, y, z or any axis, in one tree with branches
ONE_DOF = [(0, pin.JointModelRZ()), (1, pin.JointModelRUBX()), (2, pin.JointModelPZ()),
           (2, pin.JointModelRevoluteUnaligned(_unit(0.3, -0.5, 0.8))),
           (4, pin.JointModelRevoluteUnboundedUnaligned()),   # axis x (no axis argument
           # in Pinocchio's Python; robots/twolink.urdf's joints are this type about -y)
           (5, pin.JointModelPrismaticUnaligned(_unit(0.6, 0.0, -0.8))),
           (4, pin.JointModelRY()), (7, pin.JointModelPX()), (8, pin.JointModelRUBY()),
           (7, pin.JointModelRX()), (10, pin.JointModelPY()), (11, pin.JointModelRUBZ())]
# (in depth-first order, as Pinocchio's algorithms and its URDF reader have a tree's joints:
# each joint's subtree is one range of q̇)


def _composite():
    joint = pin.JointModelComposite()
    joint.addJoint(pin.JointModelRX(), pin.SE3.Identity())
    joint.addJoint(pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.1])))
    return joint


# joints whose motion subspace moves in their own frame: not the sweep's (the full passes)
MOVING_SUBSPACE = {
    "spherical-zyx": pin.JointModelSphericalZYX(),
    "universal": pin.JointModelUniversal(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
    "composite": _composite(),
}


@pytest.mark.parametrize(
    "joints",
    [EVERY_JOINT, ONE_DOF, [(0, pin.JointModelRZ()), (1, pin.JointModelRY())]]
    + [[(0, pin.JointModelRX()), (1, joint), (2, pin.JointModelRY())]
       for joint in MOVING_SUBSPACE.values()],
    ids=["every-joint-tree", "one-dof-tree", "two-joint", *MOVING_SUBSPACE])
def test_the_one_sweep_dynamics_equal_pinocchios_passes(joints):
    # M, G and C q̇ of the lighter passes against Pinocchio's CRBA, gravity and RNEA (an
    # independent reference: other algorithms, other frames), and Λ̇ẋ against the full
    # terms'; a model with a joint whose subspace moves (spherical ZYX) takes the full
    # passes, so its lighter terms are the full ones exactly
    rng = np.random.default_rng(5)
    model, frame = _tree(joints, rng)
    data = model.createData()
    axes = [0, 1, 2] if model.nv >= 3 else [0, 2]
    arm = core().Arm(model, frame, axes, np.zeros(len(axes)), 1e-2, 1e-3)
    # udetask's kinematics pass where every joint has one degree of freedom, else Pinocchio's
    assert arm.one_dof_kinematics == all(j.nv == 1 for _, j in joints)
    compared = 0
    for _ in range(10):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        v = rng.normal(0.0, 1.5, model.nv)
        light = TaskTerms(model.nv, len(axes), model.nq)
        full = TaskTerms(model.nv, len(axes), model.nq)
        try:
            arm.evaluate(q, v, full, coriolis_matrix=True)
        except np.linalg.LinAlgError:
            continue
        arm.evaluate(q, v, light, coriolis_matrix=False)
        if any(j.shortname() in {m.shortname() for m in MOVING_SUBSPACE.values()}
               for _, j in joints):
            # not the sweep's kind of joint: the full passes for both (their C q̇ is not
            # RNEA's here: Pinocchio's J̇ = v × J leaves out this joint's Ṡ; no URDF joint has one)
            assert light.C.any()
            for name in FIELDS:
                assert np.array_equal(getattr(light, name), getattr(full, name)), name
            compared += 1
            continue
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        gravity = pin.computeGeneralizedGravity(model, data, q).copy()
        zero_g = model.copy()
        zero_g.gravity = pin.Motion.Zero()
        coriolis = pin.rnea(zero_g, zero_g.createData(), q, v, np.zeros(model.nv))
        for name, reference in (("M", mass), ("g", gravity), ("Cv", coriolis)):
            value = np.asarray(getattr(light, name))
            scale = max(1.0, float(np.max(np.abs(reference))))
            assert np.max(np.abs(value - reference)) <= 1e-12 * scale, name
        for name in FIELDS:
            a, b = np.asarray(getattr(light, name)), np.asarray(getattr(full, name))
            assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, float(np.max(np.abs(b)))), name
        assert not light.C.any()
        compared += 1
    assert compared >= 5


def test_a_floating_base_urdf_takes_the_one_sweep_dynamics():
    # the UR5 of example-robot-data on a free flyer (a URDF arm on a mobile or floating base):
    # M, G, C q̇ against Pinocchio's CRBA, gravity and RNEA, the rest against the full terms
    from udetask.robot import example_robot_data_dir

    path = example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf"
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    data = model.createData()
    frame = model.getFrameId("tool0")
    arm = core().Arm(model, frame, [0, 1, 2], np.zeros(3), 1e-2, 1e-3)
    rng = np.random.default_rng(8)
    zero_g = model.copy()
    zero_g.gravity = pin.Motion.Zero()
    for _ in range(5):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        v = rng.normal(0.0, 1.0, model.nv)
        light = TaskTerms(model.nv, 3, model.nq)
        full = TaskTerms(model.nv, 3, model.nq)
        arm.evaluate(q, v, full, coriolis_matrix=True)
        arm.evaluate(q, v, light, coriolis_matrix=False)
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        for value, reference in ((light.M, mass),
                                 (light.g, pin.computeGeneralizedGravity(model, data, q)),
                                 (light.Cv, pin.rnea(zero_g, zero_g.createData(), q, v,
                                                     np.zeros(model.nv)))):
            scale = max(1.0, float(np.max(np.abs(reference))))
            assert np.max(np.abs(np.asarray(value) - reference)) <= 1e-12 * scale
        for name in FIELDS:
            a, b = np.asarray(getattr(light, name)), np.asarray(getattr(full, name))
            assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, float(np.max(np.abs(b)))), name
        assert not light.C.any()
