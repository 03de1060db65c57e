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
def test_sigint_during_run_keeps_an_interrupted_prefix(tmp_path):
    out = tmp_path / "run"
    # 3000 s: about 4 s to validate, then mid-run after the wait in either loop (the compiled
    # one simulates 400 s in about 4 s)
    proc = _start(["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=3000",
                   "--out", str(out), "--quiet"])
    _wait_for_progress(proc, 8.0)
    os.killpg(proc.pid, signal.SIGINT)          # what a terminal's Ctrl-C sends
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and "interrupted" in metrics["reason"]
    assert 0 < metrics["t_end"] < 3000
    res = load_run(out)
    assert len(res.time) > 10 and np.all(np.isfinite(res.series["y"]))
    assert res.time[-1] <= metrics["t_end"] + 1e-9


@pytest.mark.slow
def test_sigint_during_compare_keeps_every_prefix(tmp_path):
    out = tmp_path / "cmp"
    proc = _start(["compare", str(CONFIGS / "twolink.yaml"), "--set",
                   "simulation.duration=3000", "--out", str(out), "--quiet"])
    _wait_for_progress(proc, 10.0)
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
