"""The config schema finds controllers through the lookup its caller must pass: the schema
imports no controller (nor the integrator), so it validates against any set of them;
:mod:`udetask.loading` binds udetask's registry for the callers above both."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import CONFIGS, ROOT
from pydantic import BaseModel, ConfigDict

from udetask import loading
from udetask.config import Config, config_from_dict, load_config, read_yaml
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


def test_the_schema_has_no_default_lookup():
    """Without a lookup the schema refuses to validate (it never falls back on the
    registry), whichever entry point is used."""
    with pytest.raises(TypeError):
        load_config(CONFIGS / "twolink.yaml")
    with pytest.raises(TypeError, match="controller lookup"):
        config_from_dict(toy_data(), CONFIGS, controllers=None)
    with pytest.raises(TypeError, match="controller lookup"):
        Config.model_validate(read_yaml(CONFIGS / "twolink.yaml"))


def test_loading_binds_the_registry():
    cfg = loading.load_config(CONFIGS / "twolink.yaml", ["controller.c2=7"])
    assert type(cfg.params_for("ude")).__name__ == "UDEParams"
    assert cfg.params_for("ude").c2 == 7
    assert type(cfg.params_for("idcsmc")).__name__ == "IDCSMCParams"
    data = toy_data(gain=2)
    assert loading.config_from_dict(data, CONFIGS, controllers=only_toy).params_for("toy").gain == 2
    with pytest.raises(ControllerError):       # the registry has no toy
        loading.config_from_dict(data, CONFIGS)


def test_validating_a_config_loads_neither_controllers_nor_the_integrator():
    """At run time too (the architecture test reads the imports): validating a config with a
    lookup of its own imports no module of udetask.controllers or udetask.sim."""
    code = (
        "import sys\n"
        "from udetask.config import config_from_dict, read_yaml\n"
        "class P:\n"
        "    @staticmethod\n"
        "    def model_validate(v):\n"
        "        return v\n"
        "class T:\n"
        "    Params = P\n"
        f"data = read_yaml({str(CONFIGS / 'twolink.yaml')!r})\n"
        "data['controller'] = {'name': 'toy'}\n"
        "data['compare'] = {'controllers': ['toy'], 'reference_controller': 'toy'}\n"
        f"config_from_dict(data, {str(CONFIGS)!r}, controllers=lambda name, field: T)\n"
        "print(sorted(m for m in sys.modules\n"
        "             if m.startswith(('udetask.controllers', 'udetask.sim'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("override, field", [
    ("controller.r1=1e-300", "controller.r1"),              # 1/(2 r1²) was infinite
    ("controller={name: idcsmc, epsilon: 1e-320}", "controller.epsilon"),
    ("controller={name: adaptive_nn, nn_width: 1e-200}", "controller.nn_width"),
    ("controller={name: adaptive_nn, Mx_bar: 1e-60}", "controller.Mx_bar"),
    ("compare.params={idcsmc: {epsilon: 1e-320}}", "compare.params.idcsmc.epsilon"),
    ("controller.c1=1e60", "controller.c1"),
])
def test_a_parameter_whose_reciprocal_or_powers_overflow_is_refused_naming_it(override, field):
    """Tiny positive gains passed gt=0 and crashed the run (ZeroDivisionError, an infinite
    engine constant): exit 3 with a traceback, and validate and run disagreed."""
    from udetask.errors import ConfigError

    with pytest.raises(ConfigError, match="outside the magnitudes") as err:
        loading.load_config(CONFIGS / "twolink.yaml", [override])
    assert err.value.field == field


def test_parameters_at_the_edges_of_the_range_are_taken():
    cfg = loading.load_config(CONFIGS / "twolink.yaml", ["controller.r1=1e-50",
                                                         "controller.c1=1e50"])
    assert cfg.params_for("ude").r1 == 1e-50 and cfg.params_for("ude").c1 == 1e50
