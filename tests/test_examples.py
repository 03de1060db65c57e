"""Each example runs as a user runs it (``python examples/NAME.py``) and ends in the state the
README's Examples section describes; none writes anything it was not asked to write."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from conftest import ROOT

pytestmark = pytest.mark.slow

EXAMPLES = ROOT / "examples"


def example(name, *args, cwd):
    """(exit code, stdout, stderr) of ``python examples/NAME args`` run in ``cwd``."""
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=900)
    return proc.returncode, proc.stdout, proc.stderr


def test_api_run_sweeps_c2_and_every_run_is_ok(tmp_path):
    code, out, err = example("api_run.py", cwd=tmp_path)
    assert code == 0, err
    rows = re.findall(r"^c2=\s*(\d+): status\s+(\w+), RMS", out, re.M)
    assert rows == [("50", "ok"), ("100", "ok"), ("200", "ok")], out
    assert list(tmp_path.iterdir()) == []


def test_custom_controller_leaves_the_box_and_says_why(tmp_path):
    code, out, err = example("custom_controller.py", cwd=tmp_path)
    assert code == 0, err
    status = dict(re.findall(r"^  (task_pi \(this plugin\)|task_pi without τ_d|ude \(the "
                             r"paper's UDE\+NSDF\))\s+(\w+)", out, re.M))
    assert status == {"task_pi (this plugin)": "constraint_violated",
                      "task_pi without τ_d": "ok", "ude (the paper's UDE+NSDF)": "ok"}, out
    assert "first violation" in out
    clearance = float(re.search(r"passes ([\d.]+) mm from the box's edge", out).group(1))
    worst = float(re.search(r"errors\s+up\s+to\s+([\d.]+) mm", out).group(1))
    assert worst > clearance, out                  # the explanation holds for these numbers
    assert list(tmp_path.iterdir()) == []


def test_monte_carlo_runs_six_seeds_all_ok_inside_the_box(tmp_path):
    code, out, err = example("monte_carlo.py", cwd=tmp_path)
    assert code == 0, err
    assert len(re.findall(r"^seed\s+\d+:\s+ok,", out, re.M)) == 6, out
    assert re.search(r"^6/6 ok in [\d.]+ s; .*; 0 samples outside the box$", out, re.M), out
    assert list(tmp_path.iterdir()) == []


def test_data_reference_equals_the_expression_run(tmp_path):
    code, out, err = example("data_reference.py", cwd=tmp_path)
    assert code == 0, err
    statuses = re.findall(r"^(expressions of t|CSV, quintic spline|CSV played 25 % slower)"
                          r"\s+(\w+)\s+RMS", out, re.M)
    assert [s for _, s in statuses] == ["ok", "ok", "ok"], out
    difference = float(re.search(r"largest relative difference ([\d.e+-]+)", out).group(1))
    assert difference < 1e-6, out         # the CSV keeps 10 digits (README: 1e-8)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A real control sweep's folder, small: two controllers, two periods, no delay."""
    out = tmp_path_factory.mktemp("sweep") / "camp"
    grid = ("campaign={controllers: [ude, adaptive_nn], vary: {control.period: {grid: "
            "[0.001, 0.004]}, control.delay: {grid: [0.0]}}}")
    proc = subprocess.run(
        [sys.executable, "-m", "udetask", "campaign", str(ROOT / "configs" /
                                                           "twolink-control-sweep.yaml"),
         "--out", str(out), "--workers", "2", "--quiet", "--set", grid,
         "--set", "simulation.duration=0.6", "--set", "metrics.max_error_after=0.3"],
        capture_output=True, text=True, timeout=900)
    assert proc.returncode in (0, 1), proc.stderr
    assert (out / "summary.parquet").is_file(), proc.stderr
    return out


def test_control_sweep_figure_draws_and_says_none_when_no_period_kept_the_box(sweep,
                                                                             tmp_path):
    png = tmp_path / "sweep.png"
    code, out, err = example("control_sweep_figure.py", sweep, png, cwd=tmp_path)
    assert code == 0, err
    assert png.stat().st_size > 10_000
    kept = dict(re.findall(r"^(\w+)\s+delay\s+0 ms: largest period that keeps the box (.+)$",
                           out, re.M))
    assert kept == {"ude": "4 ms", "adaptive_nn": "none (no period kept it)"}, out
    assert "nan" not in out


def test_control_sweep_figure_never_replaces_a_file_without_force(sweep, tmp_path):
    png = tmp_path / "mine.png"
    png.write_bytes(b"not udetask's")
    code, _, err = example("control_sweep_figure.py", sweep, png, cwd=tmp_path)
    assert code == 2 and "--force" in err and len(err.strip().splitlines()) == 1, err
    assert png.read_bytes() == b"not udetask's"
    code, _, err = example("control_sweep_figure.py", sweep, png, "--force", cwd=tmp_path)
    assert code == 0, err
    assert png.read_bytes() != b"not udetask's"


def test_control_sweep_figure_needs_an_output_and_leaves_the_tracked_figure(sweep):
    tracked = ROOT / "docs" / "control-sweep.png"
    before = tracked.read_bytes()
    code, _, err = example("control_sweep_figure.py", sweep, cwd=ROOT)   # no output named
    assert code == 2 and "out" in err, err
    code, _, err = example("control_sweep_figure.py", sweep, tracked, cwd=ROOT)
    assert code == 2 and "--force" in err, err
    assert tracked.read_bytes() == before
