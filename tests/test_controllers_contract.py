"""The controller contract, checked on every registered controller (the way pink and mink test
every task), and the plugin mechanism: entry points, names, a broken plugin."""

from __future__ import annotations

from importlib import metadata

import numpy as np
import pytest
from conftest import load

from udetask.controllers import available_controllers, get_controller, registry
from udetask.errors import ControllerError
from udetask.references import ReferenceSample
from udetask.spec import resolve

BUILT_IN = ["ude", "adaptive_nn", "idcsmc"]
EVERY = available_controllers()
CASES = [("twolink.yaml", "2 joints, 2 axes"), ("panda.yaml", "7 joints, 3 axes")]


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def case(request):
    return request.param[0]


def _feasible_state(spec, rng):
    """A random state near the start whose output is strictly inside its box at time t."""
    robot = spec.robot
    for scale in (0.05, 0.02, 0.005, 0.0):
        angles = robot.joint_angles(spec.q0) + scale * rng.standard_normal(robot.n)
        q = robot.configuration(angles)
        v = 0.3 * rng.standard_normal(robot.n)
        t = float(rng.uniform(0, 0.02))   # near the start, whose output is inside its box
        ref = spec.reference.at(t)
        y = robot.task_position(q)
        if np.all(y > -ref.lower + 1e-3) and np.all(y < ref.upper - 1e-3):
            return q, v, t, ref
    raise AssertionError("no feasible state found")


@pytest.mark.parametrize("name", EVERY)
def test_the_contract_holds(case, name):
    spec = resolve(load(case, "simulation.duration=1"), name)
    ctrl = spec.controller
    cls = type(ctrl)
    assert cls.name == name and cls.label and cls.color, "label and colour are declared"
    assert cls.Params().model_dump() is not None        # defaults are valid parameters
    rng = np.random.default_rng(7)
    terms = spec.robot.workspace()
    q, v, t, ref = _feasible_state(spec, rng)
    spec.robot.evaluate(q, v, terms)
    z0 = ctrl.initial_state(terms, ReferenceSample(spec.reference.table(np.array([t])).values[0]))
    assert z0.shape == (ctrl.state_size(),) == (ctrl.state_layout.size,)
    z = z0 + 1e-3 * rng.standard_normal(z0.shape)
    out = ctrl.compute(t, terms, ref, z, False)
    assert out.torque.shape == (spec.robot.n,) and np.all(np.isfinite(out.torque))
    assert out.state_derivative.shape == z.shape and np.all(np.isfinite(out.state_derivative))
    assert out.signals is None
    logged = ctrl.compute(t, terms, ref, z, True)
    assert set(logged.signals) == set(ctrl.signal_names())
    for key, width in ctrl.signal_names().items():
        value = np.atleast_1d(logged.signals[key])
        assert value.shape == (width,), key
        assert np.all(np.isfinite(value)), key
    np.testing.assert_array_equal(logged.torque, out.torque)   # logging changes no answer


@pytest.mark.parametrize("name", EVERY)
def test_every_parameter_is_documented(name):
    cls = get_controller(name)
    assert cls.__doc__ and cls.Params.__doc__
    for field, info in cls.Params.model_fields.items():
        assert info.description, f"{name}.{field} has no description"


def test_built_in_controllers_are_declared_as_entry_points():
    eps = {ep.name: ep.value for ep in metadata.entry_points(group="udetask.controllers")}
    for name in BUILT_IN:
        assert name in eps
        assert get_controller(name).__module__ in eps[name]
    assert set(BUILT_IN) <= set(available_controllers())


def test_unknown_controller_suggests_the_closest_name():
    with pytest.raises(ControllerError, match="did you mean 'idcsmc'"):
        get_controller("idcsm")


def test_a_broken_plugin_is_reported_and_does_not_break_the_others(monkeypatch):
    class BrokenEntryPoint:
        name, value = "broken_ctrl", "nowhere.module:Missing"

        def load(self):
            raise ImportError("No module named 'nowhere'")

    class NotAController(BrokenEntryPoint):
        name, value = "not_a_ctrl", "builtins:dict"

        def load(self):
            return dict

    real = metadata.entry_points
    monkeypatch.setattr(registry.metadata, "entry_points",
                        lambda group: [*real(group=group), BrokenEntryPoint(), NotAController()])
    monkeypatch.setattr(registry, "_LOADED", [False])
    monkeypatch.setattr(registry, "_BROKEN", {})
    assert set(BUILT_IN) <= set(available_controllers())
    assert {"broken_ctrl", "not_a_ctrl"} == set(registry.broken_plugins())
    with pytest.raises(ControllerError, match=r"failed to load.*nowhere") as info:
        get_controller("broken_ctrl")
    assert info.value.field == "controller.name"
    assert get_controller("ude").name == "ude"
