"""Whole configs through the CLI, as a user runs them (slow: seconds each; run in CI)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import CONFIGS

from udetask.results import RunMetrics

pytestmark = pytest.mark.slow


def _run(tmp_path, *args):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "udetask", "run", *args, "--out", str(out),
                           "--quiet"], capture_output=True, text=True, timeout=600)
    metrics = (RunMetrics.from_json(json.loads((out / "metrics.json").read_text()))
               if out.exists() else None)
    return proc, metrics, out


def test_twolink_paper_case(tmp_path):
    proc, m, out = _run(tmp_path, str(CONFIGS / "twolink.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert m.status == "ok" and m.constraint_violations == 0
    assert m.tau_applied_max[0] <= 15 and m.tau_applied_max[1] <= 5
    # Table III's order of magnitude: RMS e31 ~ 1e-2, RMS e32 ~ 1e-4, MAX (t > 2 s) ~ 1e-4
    assert 1e-3 < m.rms_error[0] < 5e-2 and 1e-5 < m.rms_error[1] < 1e-3
    assert max(m.max_error) < 1e-3
    for f in ("metrics.json", "timeseries.csv", "config.yaml"):
        assert (out / f).stat().st_size > 0


def test_literal_ude_input_shows_the_wind_up_defect(tmp_path):
    proc, m, out = _run(tmp_path, str(CONFIGS / "twolink.yaml"), "--set",
                        "controller.ude_input=commanded")
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert m.status in ("diverged", "singular", "constraint_violated") and m.reason
    assert m.t_end < 1.0 and (out / "timeseries.csv").exists()


@pytest.mark.parametrize("arm", ["panda", "ur3", "ur5", "ur10", "z1", "so100", "so101"])
def test_other_arms(tmp_path, arm):
    proc, m, _ = _run(tmp_path, str(CONFIGS / f"{arm}.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert m.status == "ok" and m.constraint_violations == 0
    assert all(a <= lim + 1e-9 for a, lim in zip(m.tau_applied_max, m.torque_limit))
    assert max(m.max_error) < 1e-3
    assert m.joint_limit_samples("position") == 0
    assert m.joint_limit_samples("velocity") == 0, m.joint_limit_violations
    assert m.accuracy["max_local_error"] < m.accuracy["tolerance"]


def test_smaller_step_moves_table_iii_metrics_by_under_one_percent(tmp_path):
    from udetask.loading import load_config
    from udetask.spec import resolve

    coarse = resolve(load_config(CONFIGS / "twolink.yaml")).run().metrics()
    fine = resolve(load_config(CONFIGS / "twolink.yaml",
                                      ["simulation.dt=1e-4"])).run().metrics()
    for key in ("rms_error", "max_error"):
        for a, b in zip(getattr(coarse, key), getattr(fine, key)):
            assert abs(a - b) < 0.01 * abs(b), (key, a, b)
