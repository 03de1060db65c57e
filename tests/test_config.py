"""The config schema: controller parameters validated where they are written, with their true
field path; one definition of the simulation settings; the resolved dump reruns the run."""

from __future__ import annotations

import pytest
from conftest import CONFIGS, load

from udetask.config import read_yaml, set_dotted
from udetask.controllers import IDCSMCParams, UDEParams
from udetask.errors import ConfigError
from udetask.loading import config_from_dict, load_config
from udetask.settings import SimulationSettings


@pytest.mark.parametrize("override, field", [
    ("compare.params.idcsmc.Kp=-3", "compare.params.idcsmc.Kp"),
    ("compare.params.idcsmc.Kpp=3", "compare.params.idcsmc.Kpp"),
    ("compare.params.idcsmcx.Kp=3", "compare.params.idcsmcx"),
    ("compare.params.adaptive_nn.K1=[1, -1]", "compare.params.adaptive_nn.K1[1]"),
    ("controller.c1=-1", "controller.c1"),
    ("controller.c11=1", "controller.c11"),
    ("controller.name=nope", "controller.name"),
    ("compare.controllers=[ude, nope]", "compare.controllers[1]"),
    ("compare.params.ude.c1=3", "compare.params.ude"),
])
def test_parameter_errors_name_their_true_field(override, field):
    with pytest.raises(ConfigError) as info:
        load("twolink.yaml", override)
    assert info.value.field == field, str(info.value)
    assert "constrained" not in str(info.value)


def test_parameters_are_typed_once_validated():
    cfg = load("twolink.yaml", "compare.params.idcsmc.Kp=[100, 50]", "controller.c1=45")
    ude, idcsmc = cfg.params_for("ude"), cfg.params_for("idcsmc")
    assert isinstance(ude, UDEParams) and ude.c1 == 45
    assert isinstance(idcsmc, IDCSMCParams) and idcsmc.Kp == [100, 50] and idcsmc.Kd == 20


def test_one_definition_of_the_simulation_settings():
    cfg = load("twolink.yaml", "simulation.dt=5e-4")
    assert isinstance(cfg.simulation, SimulationSettings)
    assert cfg.simulation.steps == 40000 and cfg.simulation.log_stride == 20
    with pytest.raises(ConfigError, match="whole multiple"):
        load("twolink.yaml", "simulation.log_interval=0.0015")


def test_the_resolved_dump_reruns_the_same_run():
    cfg = load("twolink.yaml", "controller.c1=45", "compare.params.idcsmc.Kp=70")
    for name in ("ude", "idcsmc"):
        again = config_from_dict(cfg.dump_for(name), base_dir=cfg.base_dir)
        assert again.controller.name == name
        for other in ("ude", "idcsmc", "adaptive_nn"):
            assert again.params_for(other) == cfg.params_for(other), (name, other)


def test_internal_fields_cannot_be_set_from_a_file():
    data = read_yaml(CONFIGS / "twolink.yaml")
    set_dotted(data, "base_dir=/etc")
    with pytest.raises(ConfigError, match="base_dir: unknown key"):
        config_from_dict(data)


def test_relative_paths_are_relative_to_the_file():
    cfg = load_config(CONFIGS / "twolink.yaml")
    assert cfg.resolve(cfg.robot.urdf).resolve() == (CONFIGS.parent / "robots" /
                                                    "twolink.urdf").resolve()


@pytest.mark.parametrize("name, words", [
    ("Ａ", "reads as 'A' in an expression"),     # fullwidth: never usable, NFKC reads A
    ("sin", "taken by the expression grammar"),
    ("_a", "must be a plain identifier"),
])
def test_a_parameter_name_an_expression_cannot_use_is_refused(name, words):
    from udetask.errors import ConfigError

    with pytest.raises(ConfigError, match=words) as err:
        load_config(CONFIGS / "twolink.yaml", [f"parameters={{{name}: 1}}"])
    assert err.value.field == "parameters"


def test_a_config_over_the_size_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    """A sparse 1 GB file took 1.1 GB of memory before the refusal: its size is judged first."""
    from pathlib import Path

    big = tmp_path / "big.yaml"
    with open(big, "wb") as fh:
        fh.truncate(1 << 30)

    def never(self):
        raise AssertionError("read before its size was checked")

    monkeypatch.setattr(Path, "read_bytes", never)
    with pytest.raises(ConfigError, match="is larger than 1024 KiB") as err:
        read_yaml(big)
    assert err.value.field == str(big)


@pytest.mark.parametrize("overrides, field", [
    (["plant.mujoco.armature=0.5"], "plant.mujoco.armature"),      # Pinocchio's plant
    (["plant.mujoco={damping: 1, urdf_dynamics: true}"], "plant.mujoco.damping"),
    (["plant.engine=mujoco", "plant.mujoco.urdf_dynamics=true",
      "plant.friction.from_urdf=true"], "plant.friction.from_urdf"),   # <dynamics> twice
])
def test_plant_terms_that_would_change_nothing_or_count_twice_are_refused(overrides, field):
    with pytest.raises(ConfigError) as info:
        load("twolink.yaml", *overrides)
    assert info.value.field == field, str(info.value)


def test_the_mujoco_plants_own_terms_are_taken_with_its_engine():
    cfg = load("twolink.yaml", "plant.engine=mujoco", "plant.mujoco.armature=0.5",
               "plant.friction.from_urdf=true")
    assert cfg.plant.mujoco.armature == 0.5 and cfg.plant.friction.from_urdf


def test_plant_mujoco_values_of_zeros_are_the_default_whatever_their_shape():
    cfg = load("twolink.yaml", "plant.mujoco.damping=[0, 0]", "plant.mujoco.armature=0")
    assert cfg.plant.engine == "pinocchio"           # (changes nothing: not refused)
