"""Every moment of a run can be interrupted: Ctrl-C during start-up, validation, the run and
compare's workers, a second Ctrl-C, SIGTERM, and SIGKILL of compare's parent."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import CONFIGS

pytestmark = pytest.mark.slow


def _start(args, tmp_path):
    return subprocess.Popen([sys.executable, "-m", "udetask", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            cwd=tmp_path)


def _complete_or_absent(out):
    if out.exists():
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["status"] in ("interrupted", "ok"), metrics
        assert (out / "timeseries.csv").stat().st_size > 0
    partial = list(out.parent.glob(f".{out.name}.partial-*"))
    assert not partial, partial


# 0.15 s: the command's own imports (click, Pinocchio, numba: about a second); before that
# only the interpreter itself starts, where a Ctrl-C is Python's to report
@pytest.mark.parametrize("delay", [0.15, 0.4, 1.0, 1.5, 4.0])
def test_sigint_at_any_moment_of_run(tmp_path, delay):
    out = tmp_path / "run"
    proc = _start(["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=400",
                   "--out", str(out), "--quiet"], tmp_path)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)            # a second Ctrl-C changes nothing
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
    assert proc.returncode in (1, 130), (proc.returncode, err)
    assert len(err.strip().splitlines()) <= 2, err
    _complete_or_absent(out)
    if proc.returncode == 130 and "nothing" in err:
        assert not out.exists()


def test_sigterm_keeps_the_prefix(tmp_path):
    out = tmp_path / "run"
    # the Python loop: 400 s take half a second to validate and about 25 s to run
    proc = _start(["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=400",
                   "--set", "simulation.engine=python", "--out", str(out), "--quiet"],
                  tmp_path)
    time.sleep(6)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "Traceback" not in err, err
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"


@pytest.mark.parametrize("delay", [1.0, 3.0])
def test_sigint_while_compare_starts_its_workers(tmp_path, delay):
    out = tmp_path / "cmp"
    proc = _start(["compare", str(CONFIGS / "twolink.yaml"), "--set",
                   "simulation.duration=400", "--out", str(out), "--quiet"], tmp_path)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=180)
    assert "Traceback" not in err, err
    assert proc.returncode in (1, 130), (proc.returncode, err)
    if out.exists():
        runs = json.loads((out / "comparison.json").read_text())["runs"]
        assert runs and all(r["status"] in ("interrupted", "ok", "constraint_violated")
                            for r in runs.values())
    else:
        assert proc.returncode == 130 and "nothing" in err


def _children(pid):
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:     # a zombie is not running
        return fh.read().split()[2] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killing_compares_parent_leaves_no_worker(tmp_path):
    proc = _start(["compare", str(CONFIGS / "twolink.yaml"), "--set",
                   "simulation.duration=400", "--set", "simulation.engine=python", "--out",
                   str(tmp_path / "cmp"), "--quiet"], tmp_path)
    deadline = time.time() + 60
    workers = []
    while time.time() < deadline and len(workers) < 2:
        time.sleep(0.5)
        workers = _children(proc.pid)
    assert len(workers) >= 2, workers
    time.sleep(2.0)
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers), workers
