"""The plugin mechanism: entry points, names, documented parameters."""

from __future__ import annotations

from importlib import metadata

import pytest

from udetask.controllers import available_controllers, get_controller
from udetask.errors import ControllerError

BUILT_IN = ["ude", "adaptive_nn", "idcsmc"]


def test_built_in_controllers_are_declared_as_entry_points():
    eps = {ep.name: ep.value for ep in metadata.entry_points(group="udetask.controllers")}
    for name in BUILT_IN:
        assert name in eps
        assert get_controller(name).__module__ in eps[name]
    assert set(BUILT_IN) <= set(available_controllers())


def test_unknown_controller_suggests_the_closest_name():
    with pytest.raises(ControllerError, match="did you mean 'idcsmc'"):
        get_controller("idcsm")


@pytest.mark.parametrize("name", BUILT_IN)
def test_every_parameter_is_documented(name):
    cls = get_controller(name)
    assert cls.__doc__ and cls.Params.__doc__
    for field, info in cls.Params.model_fields.items():
        assert info.description, f"{name}.{field} has no description"
