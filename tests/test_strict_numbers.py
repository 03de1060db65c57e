"""A number in a config is a number (udetask.strict_numbers): YAML booleans and quoted text are
refused naming the entry, in every schema (config sections, simulation settings, controller
parameters, campaign draws), while fields that take text or booleans keep taking them."""

from __future__ import annotations

from typing import Annotated

import pytest
from click.testing import CliRunner
from conftest import CONFIGS, load
from pydantic import Field, ValidationError

from udetask.cli import main
from udetask.errors import ConfigError
from udetask.loading import load_config
from udetask.strict_numbers import NumbersAreNumbers

REFUSED = [
    ("simulation.duration=true", "simulation.duration", "is true, a boolean"),
    ("simulation.dt='0.001'", "simulation.dt", "is text ('0.001')"),
    ("plant.torque_limit=[true, 5.0]", "plant.torque_limit[0]", "is true, a boolean"),
    ("initial.seed=[0.1, false]", "initial.seed[1]", "is false, a boolean"),
    # YAML 1.2 (udetask.yamlsafe): yes, no, on, off are text, refused as text
    ("plant.torque_limit=[yes, 5.0]", "plant.torque_limit[0]", "is text ('yes')"),
    ("controller.c1=on", "controller.c1", "is text ('on')"),
    ("controller.K='1.5'", "controller.K", "is text"),
    ("robot.locked_joints={joint2: False}", "robot.locked_joints.joint2", "is false"),
    ("robot.locked_joints={joint2: off}", "robot.locked_joints.joint2", "is text ('off')"),
    ("reference.desired=[true, '0.1*sin(t)']", "reference.desired[0]", "is true"),
    ("plant.uncertainty={type: scaled, inertia: true}", "plant.uncertainty.inertia", "is true"),
]


@pytest.mark.parametrize("assignment,field,said", REFUSED, ids=[r[0] for r in REFUSED])
def test_a_boolean_or_text_for_a_number_is_refused_naming_the_entry(assignment, field, said):
    with pytest.raises(ConfigError) as caught:
        load("twolink.yaml", assignment)
    assert caught.value.field == field, str(caught.value)
    assert said in caught.value.detail


def test_what_takes_text_or_booleans_still_does():
    cfg = load("twolink.yaml", "reference.desired=['0.1*sin(t)', 0.2]",
               "simulation.check_step=false", "simulation.duration=2",   # an int for a float
               "plant.torque_limit=[15, 5.0]")
    assert cfg.simulation.check_step is False
    assert cfg.simulation.duration == 2.0 and isinstance(cfg.simulation.duration, float)
    assert list(cfg.reference.desired[:1]) == ["0.1*sin(t)"]


def test_the_command_line_says_it_in_one_line(tmp_path):
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--set",
                                    "simulation.duration=true", "--out", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    assert res.stderr.strip().splitlines() == [
        "error: simulation.duration: is true, a boolean; give a number"]
    assert not (tmp_path / "out").exists()


def test_the_rule_follows_the_annotation():
    class Model(NumbersAreNumbers):
        gain: Annotated[float, Field(gt=0)] = 1.0
        either: str | float = 0.0
        table: dict[str, list[float]] = Field(default_factory=dict)
        flag: bool = False

    assert Model(gain=2, either="x", table={"a": [1, 2.5]}, flag=True).gain == 2.0
    for bad, where in (({"gain": False}, "gain"), ({"table": {"a": [1.0, "2"]}}, "table.a[1]"),
                       ({"either": True}, "either")):
        with pytest.raises(ValidationError) as caught:
            Model(**bad)
        assert caught.value.errors()[0]["ctx"]["where"] == where


@pytest.mark.parametrize("item, field", [
    ("simulation.check_step=off", "simulation.check_step"),    # YAML 1.2: text
    ("simulation.check_step=yes", "simulation.check_step"),
    ("simulation.check_step=1", "simulation.check_step"),      # pydantic took 1 as True
    ("simulation.check_step='false'", "simulation.check_step"),
    ("campaign={runs: 2, keep: {failed: yes}}", "campaign.keep.failed"),
])
def test_a_flag_is_true_or_false_only(item, field):
    with pytest.raises(ConfigError, match="give true or false") as err:
        load_config(CONFIGS / "twolink.yaml", [item])
    assert err.value.field == field


def test_flags_and_a_count_in_a_flag_or_count_field_are_taken():
    cfg = load_config(CONFIGS / "twolink.yaml", ["simulation.check_step=false",
                                                 "campaign={runs: 2, keep: {failed: 3}}"])
    assert cfg.simulation.check_step is False and cfg.campaign.keep.failed == 3
