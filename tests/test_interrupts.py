"""Every moment of a run can be interrupted: Ctrl-C during start-up, validation, the run and
compare's workers, a second Ctrl-C, SIGTERM, and SIGKILL of compare's parent.

No test waits a fixed time: each synchronises on the moment it targets (a module's import
finishing, the run's progress bar, a worker having installed its handlers), through
:class:`conftest.Command`, so a loaded machine only makes them slower."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
import yaml
from conftest import CONFIGS, children, imported, ready_workers, wait_until

pytestmark = pytest.mark.slow

RUN_400_S = ["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=400"]
#: a run far longer than any test waits (1e8 steps of the engine): a signal sent once its loop
#: is under way always finds it running
LONG_S = 1e5
RUN_LONG = ["run", str(CONFIGS / "twolink.yaml"), "--set", f"simulation.duration={LONG_S:g}"]


def _complete_or_absent(out):
    if out.exists():
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["status"] in ("interrupted", "ok"), metrics
        assert (out / "timeseries.csv").stat().st_size > 0
    partial = list(out.parent.glob(f".{out.name}.partial-*"))
    assert not partial, partial


#: the moments of ``udetask run`` before its loop, each marked by the import that ends it:
#: the command's own imports (its Ctrl-C handler is installed first), reading the config,
#: and validating it (the URDF check is imported while the robot is resolved)
START_UP = {"importing the command": "udetask.interrupts", "reading the config": "udetask.config",
            "validating": "udetask.robot.urdf_check"}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("moment", list(START_UP))
def test_sigint_during_start_up_exits_130_with_nothing_written(tmp_path, udetask_command,
                                                               moment, sig):
    # (SIGTERM's default action killed the process without a word: exit -15)
    for attempt in range(3):
        out = tmp_path / f"run{attempt}"
        cmd = udetask_command(*RUN_400_S, "--out", str(out), cwd=tmp_path)
        cmd.wait_for(imported(START_UP[moment]), moment)
        cmd.signal(sig)
        cmd.signal(sig)                             # a second one changes nothing
        code, err = cmd.finish()
        if code == 1 and out.exists() and json.loads(
                (out / "metrics.json").read_text())["status"] == "interrupted":
            _complete_or_absent(out)   # the signal came late on a loaded machine: the run
            continue                   # had begun, and kept its prefix; try that moment again
        break
    assert code == 130, (code, err)
    assert "Traceback" not in err and "nothing" in err, err
    assert len(err.splitlines()) == 1, err
    assert not out.exists()
    _complete_or_absent(out)


def test_sigint_during_the_run_keeps_its_prefix(tmp_path, udetask_command):
    out = tmp_path / "run"
    cmd = udetask_command(*RUN_400_S, "--out", str(out), cwd=tmp_path)
    cmd.wait_for_run()
    cmd.signal(signal.SIGINT)
    cmd.signal(signal.SIGINT)                   # a second Ctrl-C changes nothing
    code, err = cmd.finish()
    assert code == 1, (code, err)
    assert "Traceback" not in err, err
    assert len(err.splitlines()) <= 2, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and 0 < metrics["t_end"] < 400
    _complete_or_absent(out)


def test_sigterm_keeps_the_prefix(tmp_path, udetask_command):
    out = tmp_path / "run"
    cmd = udetask_command(*RUN_LONG, "--out", str(out), cwd=tmp_path)
    cmd.wait_for_run()
    cmd.signal(signal.SIGTERM, group=False)
    code, err = cmd.finish()
    assert code == 1 and "Traceback" not in err, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and 0 < metrics["t_end"] < LONG_S


COMPARE_400_S = ["compare", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=400",
                 "--quiet"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("moment", ["validating", "starting its workers"])
def test_sigint_while_compare_starts_its_workers(tmp_path, udetask_command, moment):
    out = tmp_path / "cmp"
    cmd = udetask_command(*COMPARE_400_S, "--out", str(out), cwd=tmp_path)
    if moment == "validating":
        cmd.wait_for(imported("udetask.robot.urdf_check"), moment)
    else:
        wait_until(lambda: children(cmd.pid), "a worker process")
    cmd.signal(signal.SIGINT)
    code, err = cmd.finish()
    assert "Traceback" not in err, err
    if moment == "validating":
        assert code == 130 and "nothing" in err, (code, err)
    assert code in (1, 130), (code, err)
    if out.exists():
        runs = json.loads((out / "comparison.json").read_text())["runs"]
        assert runs and all(r["status"] in ("interrupted", "ok", "constraint_violated")
                            for r in runs.values())
    else:
        assert code == 130 and "nothing" in err


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_to_compares_process_alone_stops_its_runs(tmp_path, udetask_command, sig):
    # (an outside tester: `kill PID`, as a scheduler sends it, reached the parent only; the
    # runs went on to their end and the command exited 0) runs far longer than any test
    # waits: only a stop ends them
    out = tmp_path / "cmp"
    cmd = udetask_command(*COMPARE_400_S, "--set", f"simulation.duration={LONG_S:g}",
                          "--out", str(out), cwd=tmp_path)
    wait_until(lambda: len(ready_workers(cmd.pid)) >= 3, "the three workers' handlers")
    cmd.signal(sig, group=False)
    code, err = cmd.finish()
    assert code == 1 and "Traceback" not in err, (code, err)
    runs = json.loads((out / "comparison.json").read_text())["runs"]
    assert sorted(r["status"] for r in runs.values()) == ["interrupted"] * 3, runs


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:     # a zombie is not running
            return fh.read().split()[2] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killing_compares_parent_leaves_no_worker(tmp_path, udetask_command):
    cmd = udetask_command(*COMPARE_400_S, "--set", f"simulation.duration={LONG_S:g}",
                          "--out", str(tmp_path / "cmp"), cwd=tmp_path)
    def three_ready():
        workers = ready_workers(cmd.pid)
        return workers if len(workers) >= 3 else []

    workers = wait_until(three_ready, "three ready workers")
    others = children(cmd.pid)            # the workers and multiprocessing's helpers
    cmd.proc.kill()
    cmd.proc.wait(timeout=60)
    try:
        wait_until(lambda: not any(_alive(w) for w in others), "every worker gone", 120)
    except AssertionError:
        survivors = [w for w in others if _alive(w)]
        for w in survivors:                   # started by this test: do not leave them
            os.kill(w, signal.SIGKILL)
        pytest.fail(f"workers outlived compare: {survivors} (of {workers})")


UNRAISABLE = """
import signal, sys
from udetask import interrupts
interrupts.STANDALONE[0] = True
signal.signal(signal.SIGINT, interrupts.standalone_handler)
sys.unraisablehook = interrupts.interrupt_again

class Finaliser:      # a KeyboardInterrupt where Python cannot raise it (a finaliser)
    def __del__(self):
        raise KeyboardInterrupt

import time
try:
    Finaliser()
    deadline = time.monotonic() + 60     # the work that goes on after it
    while time.monotonic() < deadline:
        pass
    print("not interrupted")
except KeyboardInterrupt:
    print("interrupted")
"""


def test_a_ctrl_c_that_lands_in_a_finaliser_is_raised_again_not_printed_and_lost():
    done = subprocess.run([sys.executable, "-c", UNRAISABLE], capture_output=True, text=True,
                          timeout=120)
    assert done.stdout.strip() == "interrupted", (done.stdout, done.stderr)
    assert "Exception ignored" not in done.stderr and "Traceback" not in done.stderr


def test_a_ctrl_c_between_the_runs_end_and_its_writing_keeps_the_run(tmp_path, monkeypatch):
    # (CI saw it once: a second Ctrl-C landed after the run's own flag handling had ended and
    # before the folder's; the command's handler raised there and the run was lost)
    from click.testing import CliRunner

    from udetask import cli

    clear = cli.clear

    def ctrl_c_right_after_the_run():
        clear()
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(cli, "clear", ctrl_c_right_after_the_run)
    out = tmp_path / "run"
    res = CliRunner().invoke(cli.main, ["run", str(CONFIGS / "twolink.yaml"), "--set",
                                        "simulation.duration=0.2", "--out", str(out),
                                        "--quiet"])
    assert res.exit_code == 130, (res.exit_code, res.stderr)
    assert "the finished results are complete" in res.stderr, res.stderr
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


def test_a_ctrl_c_while_a_campaign_writes_its_report_completes_it(tmp_path, monkeypatch):
    # (an outside tester: a Ctrl-C while the summary, kept runs and report were written said
    # "nothing written" and left no report, though every row was kept)
    from click.testing import CliRunner

    import udetask.campaign as campaign_package
    from udetask import cli

    finish = campaign_package.finish

    def ctrl_c_as_it_writes(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)      # handled before the next line
        os.kill(os.getpid(), signal.SIGTERM)     # and a SIGTERM too: neither stops it
        return finish(*args, **kwargs)

    monkeypatch.setattr(campaign_package, "finish", ctrl_c_as_it_writes)
    out = tmp_path / "camp"
    res = CliRunner().invoke(cli.main, ["campaign", str(CONFIGS / "twolink-montecarlo.yaml"),
                                        "--runs", "2", "--workers", "1", "--out", str(out),
                                        "--quiet", "--set", "simulation.duration=0.2"])
    assert res.exit_code == 130, (res.exit_code, res.stderr)
    # 2 samples x the 3 controllers of the config: every row kept, the report written
    assert f"interrupted: 6 of 6 runs are in {str(out)!r}" in res.stderr, res.stderr
    assert (out / "report.md").is_file() and (out / "summary.parquet").is_file()


def test_a_ctrl_c_during_a_tune_keeps_its_trials_and_writes_its_report(tmp_path, monkeypatch):
    # the cut trial is told as interrupted (not failed, not running: a later call redoes it);
    # the report is written without running more plants; exit 130 naming the folder
    from udetask.tune.study import Tuner

    trial = _cutting(monkeypatch, 2)
    out = tmp_path / "tune"
    res = _tune(out, "--trials", "4")
    assert res.exit_code == 130, (res.exit_code, res.stderr)
    assert f"the report is in {str(out)!r}" in res.stderr, res.stderr
    import pandas as pd

    states = pd.read_parquet(out / "trials.parquet")["state"].tolist()
    assert states[:2] != ["FAIL", "FAIL"] and states[2] == "INTERRUPTED", states
    assert "it was interrupted, and the trial it cut is run again" in \
        (out / "report.md").read_text()
    monkeypatch.setattr(Tuner, "_trial", trial)           # a later call redoes trial 2
    again = _tune(out, "--trials", "3")
    assert again.exit_code == 0, again.stderr
    states = pd.read_parquet(out / "trials.parquet")["state"].tolist()
    assert states.count("INTERRUPTED") == 1 and len([s for s in states if s != "INTERRUPTED"
                                                     ]) == 3, states


def _tune(out, *extra):
    from click.testing import CliRunner
    from test_tune import TUNE, short

    from udetask import cli

    return CliRunner().invoke(cli.main, ["tune", str(TUNE), "--workers", "1", "--out",
                                         str(out), "--quiet", *extra,
                                         *(a for o in short() for a in ("--set", o))])


def _cutting(monkeypatch, number):
    """Make trial ``number`` of a tune cut by Ctrl-C; returns the real ``Tuner._trial``."""
    from udetask.tune.study import Tuner

    trial = Tuner._trial

    def cut(self, t, reference):
        if t.number == number:
            raise KeyboardInterrupt
        return trial(self, t, reference)

    monkeypatch.setattr(Tuner, "_trial", cut)
    return trial


def _states(out):
    import pandas as pd

    return pd.read_parquet(out / "trials.parquet")


def test_a_ctrl_c_inside_optunas_storage_waits_for_the_call_and_leaves_no_trial_running(
        tmp_path, monkeypatch):
    # (an outside tester: a Ctrl-C landing inside Optuna's SQLite session left the database
    # locked or a trial told twice: a traceback, exit 3, and a trial RUNNING forever)
    import optuna

    tell, ask = optuna.Study.tell, optuna.Study.ask
    calls = {"tell": 0, "ask": 0}

    def tell_under_ctrl_c(self, *args, **kwargs):
        calls["tell"] += 1
        if calls["tell"] == 2:
            os.kill(os.getpid(), signal.SIGINT)      # lands mid-call
        return tell(self, *args, **kwargs)

    monkeypatch.setattr(optuna.Study, "tell", tell_under_ctrl_c)
    out = tmp_path / "tune"
    res = _tune(out, "--trials", "4")
    assert res.exit_code == 130 and "Traceback" not in res.output, (res.exit_code, res.output)
    trials = _states(out)
    assert trials["state"].tolist()[:2] == ["COMPLETE", "COMPLETE"], trials["state"].tolist()
    assert "RUNNING" not in trials["state"].tolist()
    monkeypatch.setattr(optuna.Study, "tell", tell)

    def ask_under_ctrl_c(self, *args, **kwargs):
        calls["ask"] += 1
        if calls["ask"] == 1:
            os.kill(os.getpid(), signal.SIGINT)
        return ask(self, *args, **kwargs)

    monkeypatch.setattr(optuna.Study, "ask", ask_under_ctrl_c)
    res = _tune(out, "--trials", "4")     # the trial asked under Ctrl-C: told, marked cut
    assert res.exit_code == 130, (res.exit_code, res.output)
    states = _states(out)["state"].tolist()
    assert states[-1] == "INTERRUPTED" and "RUNNING" not in states, states
    monkeypatch.setattr(optuna.Study, "ask", ask)
    assert _tune(out, "--trials", "4").exit_code == 0
    states = _states(out)["state"].tolist()
    assert "RUNNING" not in states and len([s for s in states if s != "INTERRUPTED"]) == 4


def test_the_own_gains_cut_in_the_first_trial_are_run_again(tmp_path, monkeypatch):
    # (an outside tester: the config's own gains, the reference the best is never worse
    # than, never became a trial once their first trial was cut)
    from udetask.tune.study import Tuner

    trial = _cutting(monkeypatch, 0)
    out = tmp_path / "tune"
    assert _tune(out, "--trials", "2").exit_code == 130
    monkeypatch.setattr(Tuner, "_trial", trial)
    assert _tune(out, "--trials", "2").exit_code == 0
    trials = _states(out)
    own = yaml.safe_load((CONFIGS / "twolink-tune.yaml").read_text())["controller"]["K"]
    assert trials["state"].tolist()[:2] == ["INTERRUPTED", "COMPLETE"], trials
    assert trials["controller.K"].tolist()[:2] == [own, own]
