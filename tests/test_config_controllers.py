"""The config schema finds controllers through the lookup its caller passes (the registry by
default): the schema imports no controller, so it can validate against any set of them."""

from __future__ import annotations

import pytest
from conftest import CONFIGS
from pydantic import BaseModel, ConfigDict

from udetask.config import config_from_dict, load_config, read_yaml
from udetask.errors import ControllerError, UnknownParameterError


class ToyParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    gain: float = 1.0


class Toy:
    name = "toy"
    Params = ToyParams


def only_toy(name: str, field: str) -> type:
    if name != "toy":
        raise ControllerError(field, f"unknown controller {name!r}; available: toy")
    return Toy


def toy_data(**controller):
    data = read_yaml(CONFIGS / "twolink.yaml")
    data["controller"] = {"name": "toy", **controller}
    data["compare"] = {"controllers": ["toy"], "reference_controller": "toy"}
    return data


def test_validation_uses_the_lookup_it_is_given():
    cfg = config_from_dict(toy_data(gain=3), CONFIGS, controllers=only_toy)
    assert cfg.params_for("toy") == ToyParams(gain=3)
    with pytest.raises(UnknownParameterError) as info:
        config_from_dict(toy_data(gian=3), CONFIGS, controllers=only_toy)
    assert (info.value.field, info.value.detail) == (
        "controller.gian", "not a parameter of 'toy'; did you mean 'gain'?")


def test_a_name_the_lookup_does_not_know_names_its_field():
    data = toy_data()
    data["compare"] = {"controllers": ["toy", "ude"], "reference_controller": "toy"}
    with pytest.raises(ControllerError) as info:
        config_from_dict(data, CONFIGS, controllers=only_toy)
    assert info.value.field == "compare.controllers[1]"
    with pytest.raises(ControllerError) as later:       # params_for asks the same lookup
        config_from_dict(toy_data(), CONFIGS, controllers=only_toy).params_for("ude")
    assert later.value.field == "--controller"


def test_the_default_lookup_is_the_registry():
    cfg = load_config(CONFIGS / "twolink.yaml")
    assert type(cfg.params_for("ude")).__name__ == "UDEParams"
