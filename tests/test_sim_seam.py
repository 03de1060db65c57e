"""The typed seam between Python and the engine (src/engine/seam.hpp): each built-in law's
constants cross as one bound struct, checked here against the law's pydantic ``Params``; a
field not set or of the wrong size is refused naming it; the model crosses as the robot's own
``pinocchio.Model``."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import load

from udetask.controllers.base import law_layout
from udetask.engine import core, typed
from udetask.spec import resolve

#: a value other than the default for every field of each controller's Params: the test
#: below demands that the table names every field, so a new parameter cannot skip the check
OTHER_VALUES = {
    "ude": {"c1": 47.0, "c2": 91.0, "r1": 1.7, "K": 0.013, "T": 0.019,
            "ude_input": "commanded", "mu2_sign": "paper"},
    "adaptive_nn": {"K1": 33.0, "K2": 97.0, "Gamma1": 71.0, "Gamma2": 83.0, "delta1": 0.002,
                    "delta2": 0.003, "P1": 3.3, "P2": 5.5, "lambda_tau": 1.2, "lambda1": 1.3,
                    "lambda2": 1.4, "beta": 0.2, "L": 6.5, "Mx_bar": 4.4,
                    "nn_nodes_per_input": 2, "nn_position_range": 0.3,
                    "nn_velocity_range": 1.1, "nn_width": 1.2},
    "idcsmc": {"k1": 11.0, "Kp": 90.0, "Kd": 21.0, "Ks": 1.5, "epsilon": 0.02},
}


def _spec(controller: str, *overrides: str):
    return resolve(load("twolink.yaml", "simulation.duration=0.05", *overrides), controller)


def _fields(struct) -> dict[str, object]:
    """Every field of an engine struct, as plain values (nanobind attributes)."""
    names = [n for n in dir(struct) if not n.startswith("_")]
    out = {}
    for name in names:
        value = getattr(struct, name)
        if callable(value):
            continue
        out[name] = np.array(value, dtype=float) if not isinstance(value, bool) else value
    return out


def _differs(a: dict, b: dict) -> list[str]:
    return [k for k in a if not np.array_equal(np.asarray(a[k], float), np.asarray(b[k], float))]


@pytest.mark.parametrize("name", sorted(OTHER_VALUES))
def test_every_parameter_of_a_law_reaches_its_engine_struct(name):
    base = _spec(name).controller
    params_type = type(base.params)
    assert set(OTHER_VALUES[name]) == set(params_type.model_fields), \
        "the table must give another value for every parameter"
    reference = _fields(base.compiled_parameters())
    assert type(base.compiled_parameters()).__name__ in {"UDEParams", "AdaptiveNNParams",
                                                         "IDCSMCParams"}
    for field, value in OTHER_VALUES[name].items():
        changed = type(base)(base.setup, params_type(**{field: value}))
        moved = _differs(_fields(changed.compiled_parameters()), reference)
        assert moved, f"{name}.{field} changes nothing the engine receives"


@pytest.mark.parametrize("name", sorted(OTHER_VALUES))
def test_every_field_of_the_struct_is_set_and_finite(name):
    ctrl = _spec(name).controller
    for field, value in _fields(ctrl.compiled_parameters()).items():
        assert np.all(np.isfinite(np.asarray(value, float))), field
        assert np.asarray(value).size > 0, field
    # the engine accepts it (its own checks of every field pass)
    core().Law(ctrl.setup.robot.arm, ctrl.compiled_parameters(), law_layout(ctrl), None)


def test_a_field_left_out_or_of_the_wrong_size_is_refused_naming_it():
    ctrl = _spec("ude").controller
    arm, layout = ctrl.setup.robot.arm, law_layout(ctrl)
    partial = typed("UDEParams", c1=np.full(2, 40.0), c2=np.full(2, 100.0),
                    inv_T=np.full(2, 70.0), K=0.01, sign=1.0)          # no robust gain
    with pytest.raises(ValueError, match=r"UDEParams\.robust is not set"):
        core().Law(arm, partial, layout, None)
    wrong = typed("UDEParams", c1=np.full(3, 40.0), c2=np.full(2, 100.0),
                  inv_T=np.full(2, 70.0), K=0.01, robust=0.5, sign=1.0)
    with pytest.raises(ValueError, match=r"UDEParams\.c1 has 3 entries, needs 2"):
        core().Law(arm, wrong, layout, None)
    with pytest.raises(AttributeError, match="no field 'c3'"):
        typed("UDEParams", c3=1.0)
    with pytest.raises(TypeError):
        core().Law(arm, {"c1": [40.0]}, layout, None)          # no bag of string keys


def test_loop_settings_and_plant_constants_are_checked_by_field():
    spec = _spec("ude")
    sim = spec.simulation()
    from udetask.sim import compiled

    settings = compiled.loop_settings(sim)
    settings.dt = -1.0
    with pytest.raises(ValueError, match=r"Settings\.dt"):
        core().ClosedLoop(spec.robot.arm, spec.controller.compiled_parameters(),
                          law_layout(spec.controller), None,
                          typed("PlantParams", torque_limit=np.full(2, 50.0)), None, settings,
                          np.full(2, -np.inf), np.full(2, np.inf), np.full(2, np.inf), None,
                          None)
    with pytest.raises(ValueError, match=r"PlantParams\.torque_limit has 3 entries"):
        core().Plant(typed("PlantParams", torque_limit=np.full(3, 50.0)), 2, None)
    actuated = typed("PlantParams", torque_limit=np.full(2, 50.0), actuator=True)
    with pytest.raises(ValueError, match=r"PlantParams\.time_constant"):
        core().Plant(actuated, 2, None)


def test_the_model_crosses_as_the_robots_pinocchio_model_not_as_text():
    spec = _spec("ude")
    robot = spec.robot
    with pytest.raises(TypeError, match=r"must be a pinocchio\.Model"):
        core().Arm(robot.model.saveToString(), int(robot.frame_id), [0, 1], robot.origin,
                   robot.damping_threshold, robot.damping)
    q, v = spec.q0, np.array([0.3, -0.2])
    before = robot.evaluate(q, v).M.copy()
    heavier = robot.model.copy()
    inertia = heavier.inertias[2]
    heavier.inertias[2] = pin.Inertia(2.0 * inertia.mass, inertia.lever, 2.0 * inertia.inertia)
    arm = core().Arm(heavier, int(robot.frame_id), [int(a) for a in robot.axes],
                     np.asarray(robot.origin, float), robot.damping_threshold, robot.damping)
    terms = robot.workspace()
    arm.evaluate(q, v, terms)
    # the engine evaluated the model it was given: the second link's mass doubled M22
    assert terms.M[1, 1] > 1.9 * before[1, 1]
    upper = np.triu(pin.crba(heavier, heavier.createData(), q))
    np.testing.assert_allclose(terms.M, upper + np.triu(upper, 1).T, rtol=1e-12)


def test_terms_the_engine_cannot_write_in_place_are_refused_naming_them():
    spec = _spec("ude")
    robot = spec.robot
    terms = robot.workspace()
    terms.M = np.zeros((2, 2)).T.copy().T                 # a transposed (Fortran) view
    with pytest.raises(ValueError, match=r"TaskTerms\.M must be a C-contiguous float64"):
        robot.evaluate(spec.q0, np.zeros(2), out=terms)
    terms = robot.workspace()
    terms.J = np.zeros((2, 2), np.float32)
    with pytest.raises(ValueError, match=r"TaskTerms\.J must be a C-contiguous float64"):
        robot.evaluate(spec.q0, np.zeros(2), out=terms)


def test_mujoco_handles_pointing_outside_their_arrays_are_refused():
    pytest.importorskip("mujoco")
    from udetask.plant.base import plant_params

    spec = resolve(load("twolink.yaml", "simulation.duration=0.05", "plant.engine=mujoco",
                        "plant.uncertainty={type: inertial, mass_scale: 1.0}"))
    plant = spec.plant
    params, model = plant_params(plant, 2, "mujoco")
    with pytest.raises(ValueError, match="needs the owner"):
        core().Plant(params, 2, model)                   # no owner of mjModel / mjData
    handles = params.mujoco
    handles.qposadr = [0, 99]
    params.mujoco = handles
    with pytest.raises(ValueError, match=r"qposadr points outside MuJoCo's qpos"):
        core().Plant(params, 2, model, plant.engine_owner())
