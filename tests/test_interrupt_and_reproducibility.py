"""Ctrl-C keeps a readable prefix; the same config gives bit-identical results."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import CONFIGS

from udetask.config import load_config
from udetask.results import load_run
from udetask.spec import resolve


def _start(args):
    return subprocess.Popen([sys.executable, "-m", "udetask", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_progress(proc, seconds):
    deadline = time.time() + seconds
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()


@pytest.mark.slow
@pytest.mark.parametrize("config, overrides, engine", [
    # the Python loop: 400 s take half a second to validate and about 25 s to run
    ("twolink.yaml", ["simulation.duration=400", "simulation.engine=python"], "python"),
    # the compiled loop: the Panda's 1000 s take a few seconds to validate and 25-30 to run
    ("panda.yaml", ["simulation.duration=1000"], "compiled"),
])
def test_sigint_during_run_keeps_an_interrupted_prefix(tmp_path, config, overrides, engine):
    out = tmp_path / "run"
    sets = [x for o in overrides for x in ("--set", o)]
    proc = _start(["run", str(CONFIGS / config), *sets, "--out", str(out), "--quiet"])
    _wait_for_progress(proc, 10.0)
    os.killpg(proc.pid, signal.SIGINT)          # what a terminal's Ctrl-C sends
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and "interrupted" in metrics["reason"]
    assert metrics["engine"] == engine
    duration = float(overrides[0].split("=")[1])
    assert 0 < metrics["t_end"] < duration
    res = load_run(out)
    assert len(res.time) > 10 and np.all(np.isfinite(res.series["y"]))
    assert res.time[-1] <= metrics["t_end"] + 1e-9


@pytest.mark.slow
def test_sigint_during_compare_keeps_every_prefix(tmp_path):
    out = tmp_path / "cmp"
    # the Python loop: about 25 s per run, half a second to validate
    proc = _start(["compare", str(CONFIGS / "twolink.yaml"), "--set",
                   "simulation.duration=400", "--set", "simulation.engine=python", "--out",
                   str(out), "--quiet"])
    _wait_for_progress(proc, 8.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=180)
    assert "Traceback" not in err, err
    cmp = json.loads((out / "comparison.json").read_text())
    statuses = {n: r["status"] for n, r in cmp["runs"].items()}
    assert "interrupted" in statuses.values(), statuses
    assert proc.returncode == 1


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
