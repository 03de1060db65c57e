"""Errors are classified by type, never by a substring of their message: a key the schema
does not have is an :class:`~udetask.errors.UnknownKeyError` wherever it is made."""

from __future__ import annotations

import pytest
from conftest import CONFIGS, load

from udetask.config import set_value
from udetask.errors import (
    ConfigError,
    ControllerError,
    UnknownKeyError,
    UnknownParameterError,
)

TWOLINK = CONFIGS / "twolink.yaml"


def test_an_unknown_key_is_its_own_type_with_the_same_message():
    with pytest.raises(UnknownKeyError) as info:
        load("twolink.yaml", "plant.uncertainty.inertai=1.1")
    assert info.value.field == "plant.uncertainty.inertai"
    assert info.value.detail == "unknown key; did you mean 'inertia'?"


def test_a_bad_value_is_not_an_unknown_key():
    with pytest.raises(ConfigError) as info:
        load("twolink.yaml", "simulation.dt=-1")
    assert not isinstance(info.value, UnknownKeyError)


def test_an_unknown_controller_parameter_is_its_own_controller_error():
    with pytest.raises(UnknownParameterError) as info:
        load("twolink.yaml", "controller.c11=1")
    assert isinstance(info.value, ControllerError)
    assert not isinstance(info.value, UnknownKeyError)    # it depends on the controller
    assert info.value.field == "controller.c11"
    assert info.value.detail.startswith("not a parameter of 'ude'; did you mean")
    with pytest.raises(ControllerError) as bad_value:
        load("twolink.yaml", "controller.c1=-1")
    assert not isinstance(bad_value.value, (UnknownKeyError, UnknownParameterError))


def test_a_key_under_something_that_is_not_a_section_is_an_unknown_key():
    data = {"seed": 3}
    with pytest.raises(UnknownKeyError) as info:
        set_value(data, "seed.x", 1, "--set")
    assert (info.value.field, info.value.detail) == ("--set", "seed is not a section")


def test_a_campaign_refuses_a_varied_key_under_a_section_that_does_not_exist():
    from udetask import campaign

    with pytest.raises(UnknownKeyError) as info:
        campaign.plan(TWOLINK, ["campaign={runs: 2, vary: {plnat.torque_limit: "
                                "{grid: [10, 20]}}}"])
    assert info.value.field == "campaign.vary.plnat.torque_limit"
    assert "cannot be set (plnat: unknown key" in info.value.detail


def test_a_bug_keeps_its_traceback_and_exits_3(monkeypatch):
    # anything but a udetask error is a bug in udetask: its traceback, one line saying so,
    # exit 3 (not Python's 1, which means "a run ended otherwise")
    from click.testing import CliRunner

    import udetask.cli
    from udetask.cli import main

    def broken(*args, **kwargs):
        raise RuntimeError("an internal invariant broke")

    monkeypatch.setattr(udetask.cli, "load_config", broken, raising=False)
    monkeypatch.setattr("udetask.loading.load_config", broken)
    res = CliRunner().invoke(main, ["validate", str(TWOLINK)])
    assert res.exit_code == 3, (res.exit_code, res.output, res.stderr)
    assert "Traceback" in res.stderr and "an internal invariant broke" in res.stderr
    assert res.stderr.strip().splitlines()[-1] == (
        "error: a bug in udetask (the traceback above); please report it with the command "
        "that gave it")
