"""Ctrl-C keeps a readable prefix; the same config gives bit-identical results."""

from __future__ import annotations

import json
import signal
import sys

import numpy as np
import pytest
from conftest import CONFIGS, ready_workers, wait_until

from udetask.loading import load_config
from udetask.results import load_run
from udetask.spec import resolve

#: a run far longer than any test waits (1e8 steps of the engine): a Ctrl-C sent once its loop
#: is under way always finds it running; it ends at the interrupt, not at the duration
LONG = "simulation.duration=1e5"


@pytest.mark.slow
@pytest.mark.parametrize("config, overrides", [
    ("twolink.yaml", [LONG]),
    ("panda.yaml", ["simulation.duration=1000"]),
])
def test_sigint_during_run_keeps_an_interrupted_prefix(tmp_path, udetask_command, config,
                                                       overrides):
    out = tmp_path / "run"
    sets = [x for o in overrides for x in ("--set", o)]
    cmd = udetask_command("run", str(CONFIGS / config), *sets, "--out", str(out))
    cmd.wait_for_run()                      # the loop is under way, however long start-up took
    cmd.signal(signal.SIGINT)               # what a terminal's Ctrl-C sends
    code, err = cmd.finish()
    assert code == 1, err
    assert "Traceback" not in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and "interrupted" in metrics["reason"]
    assert metrics["engine"] == "compiled"
    duration = float(overrides[0].split("=")[1])
    assert 0 < metrics["t_end"] < duration
    res = load_run(out)
    assert len(res.time) > 10 and np.all(np.isfinite(res.series["y"]))
    assert res.time[-1] <= metrics["t_end"] + 1e-9


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigint_during_compare_keeps_every_prefix(tmp_path, udetask_command):
    out = tmp_path / "cmp"
    cmd = udetask_command("compare", str(CONFIGS / "twolink.yaml"), "--set", LONG,
                          "--out", str(out), "--quiet")
    # one worker per controller, each ready to stop its run at the Ctrl-C
    wait_until(lambda: len(ready_workers(cmd.pid)) >= 3, "three ready workers")
    cmd.signal(signal.SIGINT)
    code, err = cmd.finish()
    assert "Traceback" not in err, err
    assert (out / "comparison.json").is_file(), (code, err)
    cmp = json.loads((out / "comparison.json").read_text())
    statuses = {n: r["status"] for n, r in cmp["runs"].items()}
    assert set(statuses.values()) == {"interrupted"}, statuses
    assert code == 1


def _series(cfg_overrides):
    res = resolve(load_config(CONFIGS / "twolink.yaml", cfg_overrides)).run()
    return res.columns()[1]


def test_same_config_twice_gives_identical_time_series():
    a = _series(["simulation.duration=1"])
    b = _series(["simulation.duration=1"])
    assert a.tobytes() == b.tobytes()


def test_random_perturbation_follows_the_seed():
    spread = ["simulation.duration=0.5",
              "plant.uncertainty={type: inertial, mass_scale: 0.9, mass_spread: 0.2}"]
    a = _series([*spread, "seed=3"])
    b = _series([*spread, "seed=3"])
    c = _series([*spread, "seed=4"])
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, c)


def test_metrics_record_versions(tmp_path):
    from click.testing import CliRunner

    from udetask.cli import main

    out = tmp_path / "r"
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--set",
                                    "simulation.duration=0.05", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.stderr
    versions = json.loads((out / "metrics.json").read_text())["versions"]
    assert {"udetask", "pinocchio", "numpy"} <= set(versions)
