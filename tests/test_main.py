"""The ``udetask`` program (udetask.__main__.command): it leaves without Python's finalisation
once the work is written, yet keeps the exit code, runs the exit handlers, and waits for a
non-daemon thread; BLAS gets one thread unless the environment says otherwise; an output
that cannot be written is one line, not a traceback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIGS, ROOT

PROGRAM = ("import atexit, sys\n"
           "atexit.register(lambda: print('exit handlers ran', flush=True))\n"
           "sys.argv = ['udetask'] + sys.argv[1:]\n"
           "{before}\n"
           "from udetask.__main__ import command\n"
           "command()\n"
           "print('not reached')\n")


def _program(tmp_path, *args, before="", env=None):
    return subprocess.run([sys.executable, "-c", PROGRAM.format(before=before), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=300,
                          env={**os.environ, **(env or {})})


def test_a_run_keeps_its_files_exit_code_and_exit_handlers(tmp_path):
    out = tmp_path / "run"
    done = _program(tmp_path, "run", str(CONFIGS / "twolink.yaml"), "--set",
                    "simulation.duration=0.2", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["exit handlers ran"]
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 21 and rows[-1].count(",") == rows[0].count(",")   # complete


def test_bad_input_still_exits_2_and_a_failed_run_1(tmp_path):
    bad = _program(tmp_path, "run", str(tmp_path / "missing.yaml"), "--out",
                   str(tmp_path / "a"))
    assert bad.returncode == 2 and bad.stderr.startswith("error:"), bad.stderr
    assert "exit handlers ran" in bad.stdout and not (tmp_path / "a").exists()
    failed = _program(tmp_path, "run", str(CONFIGS / "twolink.yaml"), "--set",
                      "simulation.duration=0.2", "--set", "simulation.max_torque=1e-3",
                      "--out", str(tmp_path / "b"), "--quiet")
    assert failed.returncode == 1, failed.stderr
    assert (tmp_path / "b" / "metrics.json").is_file()


def test_a_live_non_daemon_thread_is_waited_for(tmp_path):
    mark = tmp_path / "thread-finished"
    # the thread writes once the main thread has ended (Python's ordinary exit marks it so
    # before it joins the other threads): only a process that waited for it has the file
    before = ("import threading, time\n"
              "def late():\n"
              "    deadline = time.monotonic() + 120\n"
              "    while threading.main_thread().is_alive() and time.monotonic() < deadline:\n"
              "        time.sleep(0.01)\n"
              f"    open({str(mark)!r}, 'w').write('done')\n"
              "threading.Thread(target=late).start()")
    done = _program(tmp_path, "--version", before=before)
    assert done.returncode == 0, done.stderr
    assert mark.read_text() == "done"


def test_blas_gets_one_thread_unless_the_environment_says_otherwise(tmp_path):
    said = ("import os\n"
            "atexit.register(lambda: print('BLAS', os.environ.get('OPENBLAS_NUM_THREADS')))")
    counts = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS", "GOTO_NUM_THREADS")
    env = {k: v for k, v in os.environ.items() if k not in counts}
    mine = subprocess.run([sys.executable, "-c", PROGRAM.format(before=said), "--version"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300, env=env)
    assert "BLAS 1" in mine.stdout, mine.stdout + mine.stderr
    theirs = subprocess.run([sys.executable, "-c", PROGRAM.format(before=said), "--version"],
                            capture_output=True, text=True, cwd=ROOT, timeout=300,
                            env={**env, "OPENBLAS_NUM_THREADS": "2"})
    assert "BLAS 2" in theirs.stdout, theirs.stdout + theirs.stderr
    omp = subprocess.run([sys.executable, "-c", PROGRAM.format(before=said), "--version"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300,
                         env={**env, "OMP_NUM_THREADS": "3"})
    assert "BLAS None" in omp.stdout, omp.stdout + omp.stderr      # theirs: left alone


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_an_output_that_cannot_be_written_is_one_line_and_keeps_the_results(tmp_path):
    out = tmp_path / "run"
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "udetask", "run",
                               str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=0.1",
                               "--out", str(out)], stdout=full, stderr=subprocess.PIPE,
                              text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 3, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0], done.stderr
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


def test_an_ascii_terminal_gets_escapes_not_a_traceback(tmp_path):
    """PYTHONIOENCODING=ascii: run's table (τ, …) was a UnicodeEncodeError after the folder
    was complete; a key with a line break split the one-line error."""
    env = {**os.environ, "PYTHONIOENCODING": "ascii", "UDETASK_CACHE_DIR": str(tmp_path)}
    res = subprocess.run([sys.executable, "-m", "udetask", "run", str(CONFIGS / "twolink.yaml"),
                          "--out", str(tmp_path / "out"), "--set", "simulation.duration=0.05"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    assert "\\u03c4" in res.stdout                     # τ, escaped
    res = subprocess.run([sys.executable, "-m", "udetask", "validate",
                          str(CONFIGS / "twolink.yaml"), "--set", "simulation.dura\ntion=1"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "simulation.dura\\ntion" in res.stderr


def test_an_empty_controller_option_is_refused_not_ignored(tmp_path):
    from click.testing import CliRunner

    from udetask.cli import main

    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--controller", " ",
                                    "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and "error: --controller: is empty" in res.stderr, res.output
    assert not (tmp_path / "out").exists()
