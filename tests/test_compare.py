"""`udetask compare`: identical plants for every controller, and the files it promises."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest
import yaml
from conftest import CONFIGS

from udetask.compare import run_comparison
from udetask.loading import load_config
from udetask.results import load_run


def test_comparison_runs_every_controller_on_an_identical_plant(tmp_path):
    out = tmp_path / "cmp"
    cfg = load_config(CONFIGS / "twolink.yaml", ["simulation.duration=2.5"])
    cmp_ = run_comparison(cfg, CONFIGS / "twolink.yaml", None, out, jobs=2)
    names = cmp_.controllers
    assert names == ["ude", "adaptive_nn", "idcsmc"]
    configs = {n: yaml.safe_load((out / n / "config.yaml").read_text()) for n in names}
    for n in names:
        assert configs[n]["controller"]["name"] == n
        for section in ("robot", "task", "reference", "initial", "plant", "simulation"):
            assert configs[n][section] == configs[names[0]][section], (n, section)
    runs = {n: load_run(out / n) for n in names}
    base = runs[names[0]]
    for n in names[1:]:
        r = runs[n]
        k = min(len(r.time), len(base.time))
        np.testing.assert_array_equal(r.time[:k], base.time[:k])
        for col in ("yd", "bound_lower", "bound_upper"):
            np.testing.assert_array_equal(r.series[col][:k], base.series[col][:k])
        np.testing.assert_array_equal(r.series["q"][0], base.series["q"][0])
        np.testing.assert_array_equal(r.series["dq"][0], base.series["dq"][0])
    cmp = json.loads((out / "comparison.json").read_text())
    assert set(cmp["improvement_percent"]) == {"adaptive_nn", "idcsmc"}
    for fig in ("fig1_outputs.png", "fig2_errors.png", "fig3_inputs.png",
                "fig4_disturbance.png"):
        assert (out / fig).stat().st_size > 10_000, fig
    report = (out / "report.md").read_text()
    assert "fig4_disturbance.png" in report and "Table III" in report
    # every row of the report's tables has its header's cells (an outside tester: the |τ|
    # of "peak |τ| cmd" split the header, and no Markdown reader drew the table)
    import re

    table = [ln for ln in report.splitlines() if ln.startswith("|")]
    cells = {len(re.split(r"(?<!\\)\|", ln)) for ln in table[:2 + len(names) + 2]}
    assert len(cells) == 1, table
    from udetask.errors import ResultsError

    with pytest.raises(ResultsError, match="is a comparison's folder; give one of its runs"):
        load_run(out)       # (view of the comparison itself names its runs)
    for n in names:         # each run folder as `udetask run` writes it
        written = json.loads((out / n / "metrics.json").read_text())
        assert written["controller_label"] and written["controller_color"]
    assert not list(tmp_path.glob(".cmp.partial-*"))
    # what was printed and tabulated is what was written: the same numbers, from memory
    for n in names:
        assert cmp_.metrics[n].to_json()["rms_error"] == cmp["runs"][n]["rms_error"]


def test_a_run_interrupted_before_its_first_step_still_tabulates(tmp_path):
    """A run with only its initial row (NaN MAX, say) must print and tabulate as "-"."""
    import math

    from udetask.compare import Comparison, print_comparison
    from udetask.spec import resolve

    cfg = load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.01"])
    res = resolve(cfg).run()
    res.time, res.series = res.time[:1], {k: v[:1] for k, v in res.series.items()}
    res.status = "interrupted"
    cmp_ = Comparison("x.yaml", [], ["ude"], "ude", 2.0, {"ude": res}, {"ude": res.metrics()})
    assert math.isnan(cmp_.row("ude")[-1])
    print_comparison(cmp_, tmp_path)
    assert "null" not in json.dumps(cmp_.to_json()["runs"]["ude"]["status"])


def _tabulated(names: list[str], axes: str, joints: int):
    """A comparison of ``names`` with results on ``axes`` and ``joints``, as tabulated (the
    numbers are placeholders: only the layout is under test)."""
    from udetask.compare import Comparison
    from udetask.results.metrics import RunMetrics
    from udetask.results.result import SimResult

    m, n = len(axes), joints
    cmp_ = Comparison("x.yaml", [], names, names[0], 2.0)
    for name in names:
        cmp_.results[name] = SimResult(np.zeros(1), {}, list(axes),
                                       [f"joint{j}" for j in range(n)], np.ones(n), name)
        cmp_.metrics[name] = RunMetrics(
            status="constraint_violated", reason="", controller=name, t_end=20.0,
            samples=2001, rms_error=[0.0123456] * m, max_error=[0.00123456] * m,
            max_error_after=2.0, constraint_violations=12345, min_constraint_margin=-0.0123,
            tau_commanded_max=[123.4] * n, tau_applied_max=[87.0] * n, torque_limit=[87.0] * n,
            saturated_fraction=[0.123] * n, wall_time_s=1.0, axes=tuple(axes),
            joints=tuple(f"joint{j}" for j in range(n)), dt=1e-3, log_interval=0.01,
            duration=20.0)
    return cmp_


def test_the_tables_keep_every_name_whole_on_an_80_column_terminal(monkeypatch, capsys):
    """The paper's three controllers on a 7-joint arm with three task axes (the widest
    built-in case): printed at 80 columns, every controller name, improvement row and status
    is on one line, whole, and no number loses digits to an ellipsis."""
    from udetask.compare import print_comparison

    monkeypatch.setenv("COLUMNS", "80")
    names = ["ude", "adaptive_nn", "idcsmc"]
    print_comparison(_tabulated(names, "xyz", 7), "out")
    lines = capsys.readouterr().out.splitlines()
    assert lines and max(len(line) for line in lines) <= 80
    whole = [*names, "ude vs adaptive_nn", "ude vs idcsmc", "constraint_violated", "12345"]
    for text in whole:
        assert any(text in line for line in lines), (text, "\n".join(lines))
    assert "…" not in "\n".join(lines)
    assert any("0.012346" in line for line in lines)


def _compare(tmp_path, *args):
    from click.testing import CliRunner

    from udetask.cli import main

    out = tmp_path / "cmp"
    res = CliRunner().invoke(main, ["compare", str(CONFIGS / "twolink.yaml"), "--out",
                                    str(out), "--quiet", *args])
    assert res.exit_code == 2, (res.exit_code, res.stderr)
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in res.output + res.stderr, err
    assert not out.exists() and not list(tmp_path.glob(".cmp.partial-*"))
    return err


def test_controllers_option_errors_name_the_option(tmp_path):
    """What --controllers gets wrong is refused naming --controllers, before anything runs."""
    assert _compare(tmp_path, "--controllers", "ude,idcsmc,ude").startswith(
        "error: --controllers: 'ude' is listed twice")
    err = _compare(tmp_path, "--controllers", "ude,idcmsc")
    assert err.startswith("error: --controllers: unknown controller 'idcmsc'"), err
    assert "did you mean 'idcsmc'" in err
    assert _compare(tmp_path, "--controllers", "ude,").startswith(
        "error: --controllers: an empty controller name")
    assert _compare(tmp_path, "--controllers", "").startswith(      # not "all of them"
        "error: --controllers: an empty controller name")
    # the improvement rows need their reference: it may not be left out
    err = _compare(tmp_path, "--controllers", "adaptive_nn,idcsmc")
    assert err.startswith("error: --controllers: leaves out compare.reference_controller "
                          "'ude'"), err


def test_config_errors_of_compare_name_the_config_field(tmp_path):
    """A duplicate in compare.controllers (never given as --controllers) names the field."""
    err = _compare(tmp_path, "--set", "compare.controllers=[ude, idcsmc, ude]")
    assert err.startswith("error: compare.controllers[2]: 'ude' is listed twice"), err
    err = _compare(tmp_path, "--set", "compare.reference_controller=udee")
    assert err.startswith("error: compare.reference_controller: 'udee' is not one of "
                          "compare.controllers"), err
    assert "did you mean 'ude'" in err


def test_a_reference_among_the_controllers_option_keeps_the_improvement_rows():
    from udetask.compare import compared_controllers

    cfg = load_config(CONFIGS / "twolink.yaml", ["compare.reference_controller=idcsmc"])
    assert compared_controllers(cfg, ["idcsmc", "ude"]) == ["idcsmc", "ude"]
    assert compared_controllers(cfg, None) == ["ude", "adaptive_nn", "idcsmc"]


def test_no_improvement_is_computed_against_a_run_that_stopped_early():
    """A diverged baseline's RMS is over its prefix: an improvement of the reference over it
    (or of a stopped reference) compares unlike things and is NaN, shown as a dash."""
    import dataclasses

    cmp_ = _tabulated(["ude", "adaptive_nn", "idcsmc"], "xz", 2)
    assert all(np.isfinite(v).all() for v in cmp_.improvements().values())
    cmp_.metrics["idcsmc"] = dataclasses.replace(cmp_.metrics["idcsmc"], status="diverged",
                                                 t_end=0.5, rms_error=[0.5, 0.5])
    got = cmp_.improvements()
    assert np.isnan(got["idcsmc"]).all() and np.isfinite(got["adaptive_nn"]).all()
    cmp_.metrics["ude"] = dataclasses.replace(cmp_.metrics["ude"], status="plugin_error")
    assert all(np.isnan(v).all() for v in cmp_.improvements().values())
    # a status that may run on (a box left), but stopped before the end (the UDE's barrier
    # stops its run even under on_violation: continue): a prefix too, and a failed compare
    # (an outside tester: exit 0 and -6752 % against a reference stopped at 0.225 s of 20)
    cmp_ = _tabulated(["ude", "adaptive_nn", "idcsmc"], "xz", 2)
    assert not cmp_.failed
    m = cmp_.metrics["ude"]
    cmp_.metrics["ude"] = dataclasses.replace(m, status="constraint_violated",
                                              t_end=m.duration / 10)
    assert all(np.isnan(v).all() for v in cmp_.improvements().values()) and cmp_.failed
    cmp_.metrics["ude"] = dataclasses.replace(m, status="constraint_violated")   # ran on
    assert all(np.isfinite(v).all() for v in cmp_.improvements().values())
    assert not cmp_.failed


class _Run:
    """A stand-in run: its result, or its process killed, or an exception."""

    def __init__(self, name, end="ok"):
        self.controller_name, self.end = name, end

    def run(self):
        if self.end == "killed":
            os.kill(os.getpid(), signal.SIGKILL)      # as the out-of-memory killer would
        if self.end == "raises":
            raise RuntimeError("a bug")
        return {"run": self.controller_name, "pid": os.getpid()}


def test_a_run_whose_process_dies_did_not_run_and_the_others_are_collected():
    # (an outside tester: a SIGKILLed worker left the pool's other worker blocked on its
    # pipe and the command waiting for ever)
    from udetask.compare import _run_all

    runs = [_Run("a"), _Run("b", "killed"), _Run("c", "raises"), _Run("d")]
    results, failed = _run_all(runs, 2)          # two at a time: the queue goes on
    assert sorted(results) == ["a", "d"] and results["a"]["pid"] != os.getpid()
    assert failed == {"b": "its process was killed by SIGKILL", "c": "RuntimeError: a bug"}
    results, failed = _run_all([_Run("a"), _Run("d")], 1)       # --jobs 1: this process
    assert {r["pid"] for r in results.values()} == {os.getpid()} and not failed


class _CtrlC(_Run):
    """A stand-in run during which Ctrl-C comes (it sets the stop flag, as a real run's
    handler does, and finishes)."""

    def run(self):
        os.kill(os.getpid(), signal.SIGINT)
        return super().run()


def test_a_ctrl_c_in_one_process_compare_stops_the_later_runs_and_keeps_the_finished():
    # (an outside review: with --jobs 1 a Ctrl-C between runs lost the finished ones, and
    # one during a run let the later runs go to their end)
    from udetask.compare import _run_all
    from udetask.interrupts import clear

    try:
        results, failed = _run_all([_Run("a"), _CtrlC("b"), _Run("c")], 1)
    finally:
        clear()
    assert sorted(results) == ["a", "b"] and failed == {"c": "interrupted before it started"}


def test_a_ctrl_c_as_a_runs_process_starts_loses_no_run(monkeypatch):
    # (an outside review: a Ctrl-C landing while a run's process was being started was
    # raised before the run was on the books: it was neither run nor "did not run")
    import multiprocessing.context

    from udetask.compare import _run_all

    start = multiprocessing.context.ForkProcess.start
    calls = []

    def start_under_ctrl_c(self):
        calls.append(self.name)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)     # held back: the run is recorded first
        return start(self)

    monkeypatch.setattr(multiprocessing.context.ForkProcess, "start", start_under_ctrl_c)
    results, failed = _run_all([_Run("a"), _Run("b"), _Run("c"), _Run("d")], 3)
    assert sorted(results) == ["a", "b"], (results, failed)
    assert failed == {"c": "interrupted before it started", "d": "interrupted before it started"}
