"""Campaigns trust nothing: one campaign per folder (a lock, a stale one never blocks),
resumed rows checked against the plan, plans checked before anything is written (by
`validate` too), typed summaries, a silent scheduler, and report figures with units and the
controllers' own colours."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT
from test_campaign import TWOLINK, small

from udetask import campaign
from udetask.campaign.report import figures, table, typed
from udetask.campaign.sampling import count, sample_at
from udetask.campaign.store import LOCK_FILE, REJECTED_FILE, FolderBusyError, FolderLock, Store
from udetask.config import CampaignConfig
from udetask.controllers.registry import get_controller
from udetask.errors import ConfigError

TINY = dict(runs=2, duration=0.2, controllers="[ude]")


def cli(*args, timeout=120, **kw):
    return subprocess.run([sys.executable, "-m", "udetask", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, **kw)


def sets(overrides):
    return [x for item in overrides for x in ("--set", item)]


def one_line(res, field):
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in res.stderr, res.stderr


# ----------------------------------------------------------------------------- the folder
def test_a_second_campaign_on_a_busy_folder_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "c"
    plan = campaign.plan(TWOLINK, small(**TINY))
    with Store(out, plan):
        res = cli("campaign", TWOLINK, "--out", out, "--quiet", *sets(small(**TINY)))
        one_line(res, "--out")
        assert f"pid {os.getpid()}" in res.stderr and "--wait" in res.stderr
        with pytest.raises(FolderBusyError):
            campaign.run(plan, out=out, workers=1)
    assert not (out / "runs.jsonl").exists()          # the refused ones wrote no row


def test_wait_queues_behind_the_holder(tmp_path):
    out = tmp_path / "c"
    plan = campaign.plan(TWOLINK, small(**TINY))
    store = Store(out, plan)
    proc = subprocess.Popen([sys.executable, "-m", "udetask", "campaign", str(TWOLINK),
                             "--out", str(out), "--quiet", "--wait", "--workers", "1",
                             *sets(small(**TINY))], cwd=ROOT, stderr=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()          # the readiness signal: it is waiting
        assert f"waiting for the campaign of pid {os.getpid()}" in first, first
        assert not (out / "runs.jsonl").exists()
    finally:
        store.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert len((out / "runs.jsonl").read_text().splitlines()) == 2


def test_the_lock_of_a_killed_process_never_blocks(tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\n"
                               "from pathlib import Path\n"
                               "from udetask.campaign.store import FolderLock\n"
                               f"FolderLock(Path({str(out / LOCK_FILE)!r}))\n"
                               "print('locked', flush=True)\ntime.sleep(600)"],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(FolderBusyError, match=f"pid {holder.pid}"):
        FolderLock(out / LOCK_FILE)
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=60)
    df = campaign.run(campaign.plan(TWOLINK, small(**TINY)), out=out, workers=1)
    assert df.attrs["complete"] and len(df) == 2


def test_resume_drops_foreign_duplicate_and_damaged_rows_and_keeps_them_aside(tmp_path):
    out = tmp_path / "c"
    plan = campaign.plan(TWOLINK, small(**TINY))
    first = campaign.run(plan, out=out, workers=1)
    rows_file = out / "runs.jsonl"
    good = rows_file.read_text().splitlines()
    r0, r1 = (json.loads(line) for line in good)
    foreign_seed = {**r1, "seed": r1["seed"] + 1}               # another campaign's run 1
    foreign_value = {**r0, "parameters.A": r0["parameters.A"] + 0.5}
    bad = [json.dumps(foreign_seed), good[0], json.dumps(foreign_value),
           json.dumps({**r0, "run": 2}), json.dumps({**r0, "run": -1}),
           json.dumps({**r0, "controller": "idcsmc"}), "not json", good[0][:40]]
    rows_file.write_text("\n".join([good[0], *bad]))           # r1 is only there as foreign
    with pytest.warns(UserWarning, match=f"dropped {len(bad)} rows") as said:
        df = campaign.run(plan, out=out, workers=1)
    assert sum("dropped" in str(w.message) for w in said) == 1     # said once
    assert df.attrs["complete"] and df.attrs["ran"] == 1 and df.attrs["rejected"] == len(bad)
    assert sorted(df["run"]) == [0, 1]
    cols = [c for c in first.columns if c not in ("wall_time_s", "run_wall_s")]
    assert df[cols].equals(first[cols])                  # run 1 computed again, the same
    rejected = [json.loads(line) for line in (out / REJECTED_FILE).read_text().splitlines()]
    assert [r["line"] for r in rejected] == bad                  # nothing thrown away
    assert {r["reason"].split(":")[0] for r in rejected} == {"foreign", "duplicate", "damaged"}
    on_disk = [json.loads(line) for line in rows_file.read_text().splitlines()]
    assert sorted((r["run"], r["seed"]) for r in on_disk) == [(0, r0["seed"]), (1, r1["seed"])]
    again = campaign.run(plan, out=out, workers=1)             # clean now: nothing said
    assert again.attrs["ran"] == 0 and again.attrs["rejected"] == 0


# ----------------------------------------------------------------------------- plans
def test_a_billion_point_grid_is_one_line_before_anything_is_written(tmp_path):
    values = "[" + ", ".join(str(10 + i) for i in range(1000)) + "]"
    item = (f"campaign={{controllers: [ude], vary: {{controller.c1: {{grid: {values}}}, "
            f"controller.c2: {{grid: {values}}}, controller.r1: {{grid: {values}}}}}}}")
    for command in ("campaign", "validate"):
        extra = ["--out", tmp_path / "c"] if command == "campaign" else ["--campaign"]
        res = cli(command, TWOLINK, *extra, "--set", item, timeout=60)
        one_line(res, "campaign:")
        assert "1,000,000,000 runs" in res.stderr
    assert not (tmp_path / "c").exists()


def test_samples_of_a_huge_grid_are_drawn_lazily():
    grid = list(range(1000))
    c = CampaignConfig.model_validate({"runs": 2, "vary": {
        "a": {"grid": grid}, "b": {"grid": grid}, "c": {"grid": grid}}})
    assert count(c) == 2 * 10**9
    last = sample_at(c, 2, 2, count(c) - 1)
    assert last.values == {"a": 999, "b": 999, "c": 999}
    assert sample_at(c, 2, 2, 2 * 1001).values == {"a": 0, "b": 1, "c": 1}


@pytest.mark.parametrize("item, field", [
    ("campaign={runs: 2, vary: {initial.position: {normal: {mean: [0.235, 0.205, 0.1], "
     "std: 0.001}, size: axes}}}", "campaign.vary.initial.position.normal.mean"),
    ("campaign={runs: 2, vary: {plant.uncertainty.inertia: {normal: {mean: 1.0, "
     "std: [0.1, 0.1, 0.1]}, size: 2}}}", "campaign.vary.plant.uncertainty.inertia.normal.std"),
    ("campaign={runs: 2, vary: {plant.torque_limit: {uniform: [[1, 2, 3], 20], "
     "size: joints}}}", "campaign.vary.plant.torque_limit.uniform[0]"),
    ("campaign={runs: 2, seed: -1}", "campaign.seed"),
    ("control.delay=1e300", "control.delay"),
    ("campaign={runs: 2, keep: {metric: max_eror}}", "campaign.keep.metric"),
    ("campaign={runs: 2, vary: {parameters.B: {uniform: [0, 1]}}}",
     "campaign.vary.parameters.B"),
    ("campaign={runs: 2, controllers: [idcsmc], vary: {controller.c1: {grid: [20, 40]}}}",
     "campaign.vary.controller.c1"),
    ("campaign={runs: 2, controllers: [ude], vary: {compare.params.idcsmc.Kp: "
     "{grid: [1, 2]}}}", "campaign.vary.compare.params.idcsmc.Kp"),
    ("campaign={runs: 2, vary: {compare.on_violation: {choice: [stop, continue]}}}",
     "campaign.vary.compare.on_violation"),
])
def test_a_plan_that_cannot_run_as_written_is_refused_by_campaign_and_validate(
        tmp_path, item, field):
    base = ["parameters={A: 1.0}", "plant.disturbance=['A*sin(t)', 'A*sin(t)']",
            "campaign={runs: 2}"]
    for command in ("campaign", "validate"):
        extra = ["--out", tmp_path / "c"] if command == "campaign" else ["--campaign"]
        res = cli(command, TWOLINK, *extra, *sets([*base, item]), timeout=60)
        one_line(res, field)
    assert not (tmp_path / "c").exists()
    # without --campaign, validate judges the config for `run`, which does not read the
    # campaign section: a warning line naming it, exit 0 (as for a compare-only problem)
    res = cli("validate", TWOLINK, *sets([*base, item]), timeout=60)
    if field in ("campaign.seed", "control.delay"):   # the config's schema: `run` refuses it
        one_line(res, field)
    else:
        assert res.returncode == 0, res.stderr
        assert f"warning: {field}: " in res.stderr and "campaign with a warning" in \
            res.stdout


def test_the_keep_metric_suggests_the_close_name():
    with pytest.raises(ConfigError, match="did you mean 'max_error'") as info:
        campaign.plan(TWOLINK, ["campaign={runs: 2, keep: {metric: max_eror}}"])
    assert info.value.field == "campaign.keep.metric"


@pytest.mark.parametrize("item", [
    # a parameter used only by expressions the campaign draws
    "campaign={runs: 2, vary: {parameters.B: {uniform: [0, 1]}, plant.disturbance: "
    "{choice: [['B*sin(t)', '0'], ['sin(t)', 'B']]}}}",
    "campaign={runs: 2, controllers: [ude, idcsmc], vary: {compare.params.idcsmc.Kp: "
    "{grid: [1, 2]}}}",
    "campaign={runs: 2, controllers: [idcsmc], vary: {controller.name: {choice: [idcsmc]}, "
    "controller.Kp: {grid: [1, 2]}}}",
])
def test_keys_that_reach_a_run_are_accepted(item):
    plan = campaign.plan(TWOLINK, [item])
    assert plan.total == plan.samples * len(plan.controllers) >= 2


def test_validate_checks_the_shipped_campaigns():
    for name in ("twolink-montecarlo.yaml", "twolink-control-sweep.yaml"):
        res = cli("validate", TWOLINK.parent / name, timeout=120)
        assert res.returncode == 0 and "campaign: " in res.stdout, res.stderr


def test_typed_columns_keep_integers_and_make_mixed_columns_text():
    assert str(typed([1, None, 3]).dtype) == "Int64" and typed([1, None, 3]).isna().tolist() \
        == [False, True, False]
    assert typed([1, 2.5, None]).dtype == np.float64
    assert str(typed([True, None]).dtype) == "boolean"
    mixed = typed([1, "one", None, [1, 2]])
    assert mixed.tolist()[:2] == ["1", "one"] and pd.isna(mixed[2]) and mixed[3] == "[1, 2]"
    df = table([{"run": 0, "controller": "ude", "seed": 1, "status": "ok",
                 "constraint_violations": 3, "t_end": 0.2},
                {"run": 1, "controller": "ude", "seed": 2, "status": "invalid"}])
    assert str(df["constraint_violations"].dtype) == "Int64"
    assert df["constraint_violations"].isna().tolist() == [False, True]


def test_a_summary_with_invalid_rows_and_mixed_values_is_typed_on_disk(tmp_path):
    out = tmp_path / "c"
    overrides = small(runs=4, duration=0.2, controllers="[ude]",
                      extra=", plant.torque_limit: {choice: [[15, 5], [-1, 5]]}, "
                      "controller.r1: {choice: [1, one]}")
    df = campaign.run(campaign.plan(TWOLINK, overrides), out=out, workers=1)
    assert df.attrs["complete"] and (df["status"] == "invalid").any() \
        and (df["status"] != "invalid").any()
    disk = pd.read_parquet(out / "summary.parquet")
    assert pd.api.types.is_integer_dtype(disk["constraint_violations"])
    assert pd.api.types.is_integer_dtype(disk["run"]) and pd.api.types.is_integer_dtype(
        disk["plant.torque_limit[0]"])
    invalid = disk["status"] == "invalid"
    assert disk.loc[invalid, "constraint_violations"].isna().all()
    assert disk.loc[~invalid, "constraint_violations"].notna().all()
    assert set(disk["controller.r1"].dropna()) <= {"1", "one"}


# ----------------------------------------------------------------------------- the scheduler
def test_a_scheduler_that_never_answers_is_one_line_and_exit_2(tmp_path):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted = []

    def accept():
        while True:
            try:
                accepted.append(server.accept()[0])      # and never answer
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    try:
        port = server.getsockname()[1]
        res = cli("campaign", TWOLINK, "--out", tmp_path / "c", "--quiet", "--scheduler",
                  f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "1",
                  *sets(small(**TINY)), timeout=120)
    finally:
        server.close()
    one_line(res, "--scheduler")
    assert "did not answer within 1 s" in res.stderr and accepted
    assert not (tmp_path / "c").exists()


# ----------------------------------------------------------------------------- figures
def test_campaign_figures_have_units_on_every_axis_and_the_controllers_colours():
    from matplotlib.colors import to_rgba

    overrides = [*small(runs=2, duration=0.2, controllers="[ude, idcsmc]")[:-1],
                 "campaign={controllers: [ude, idcsmc], vary: {control.period: "
                 "{grid: [0.001, 0.002]}, initial.position: {normal: {mean: [0.235, 0.205], "
                 "std: 0.001}}, controller.c1: {grid: [30, 40]}}}"]
    plan = campaign.plan(TWOLINK, overrides)
    df = campaign.run(plan, workers=1)
    figs = figures(df, plan)
    assert set(figs) == {"fig_distributions.png", "fig_metric_vs_values.png",
                         "fig_success_region.png"}
    colours = {c: to_rgba(get_controller(c).color) for c in plan.controllers}
    for name, fig in figs.items():
        for ax in fig.axes:
            if not ax.axison:                     # an unused panel of the grid
                continue
            if ax.get_label() == "<colorbar>":    # its one labelled axis
                labels = [ax.get_ylabel() or ax.get_xlabel()]
            else:
                labels = [ax.get_xlabel(), ax.get_ylabel()]
            for label in labels:
                assert label == "controller" or ("[" in label and label.endswith("]")), \
                    (name, label)
    assert figs["fig_success_region.png"].axes[0].get_xlabel() == "control.period [s]"
    rgb = {c: colours[c][:3] for c in plan.controllers}
    boxes = figs["fig_distributions.png"].axes[0].patches
    assert [tuple(b.get_facecolor()[:3]) for b in boxes] == [rgb[c] for c in plan.controllers]
    scatter = figs["fig_metric_vs_values.png"].axes[0].collections
    assert [tuple(s.get_facecolor()[0][:3]) for s in scatter] == [rgb[c]
                                                                  for c in plan.controllers]
    for fig in figs.values():
        fig.clf()


# ----------------------------------------------------------------------------- Ctrl-C
def test_ctrl_c_with_every_chunk_in_flight_stops_the_runs_and_exits_130(tmp_path):
    """Every chunk already submitted (4 runs of one each, --workers 2): Ctrl-C stops the runs
    in progress at their next step instead of waiting for them (before, all 4 rows came and
    exit 0), exits 130 sooner than the rest takes to compute, keeps the finished rows (none
    `interrupted`), and a resume computes exactly what was missing."""
    import time

    from conftest import wait_until

    overrides = ["simulation.duration=40", "simulation.on_violation=continue",
                 "campaign={runs: 2, seed: 7, controllers: [idcsmc, ude], vary: "
                 "{plant.uncertainty.inertia: {uniform: [0.8, 1.2]}}}"]
    plan = campaign.plan(TWOLINK, overrides)
    assert plan.total == 4
    out = tmp_path / "c"
    rows_file = out / "runs.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "udetask", "campaign", str(TWOLINK),
                             "--out", str(out), "--workers", "2", "--quiet",
                             *sets(overrides)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_until(lambda: rows_file.is_file() and rows_file.read_text().count("\n") >= 1,
                   "the first finished run")        # idcsmc's: the ude runs are in flight
        signalled = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=600)
        stopped_in = time.monotonic() - signalled
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert "interrupted" in err and "run the same command again" in err, err
    kept = [json.loads(line) for line in rows_file.read_text().splitlines()]
    assert 1 <= len(kept) < 4 and all(r["status"] == "ok" for r in kept), kept
    started = time.monotonic()
    df = campaign.run(plan, out=out, workers=2)
    assert df.attrs["complete"] and df.attrs["ran"] == 4 - len(kept)
    # the stop waited for no run in flight: sooner than computing what was left
    assert stopped_in < time.monotonic() - started, stopped_in


def test_interrupted_rows_are_not_done_on_resume(tmp_path):
    """A row of a run that did not finish (status `interrupted`, e.g. written by an older
    udetask) is set aside on resume and that run computed again."""
    out = tmp_path / "c"
    plan = campaign.plan(TWOLINK, small(**TINY))
    first = campaign.run(plan, out=out, workers=1)
    rows_file = out / "runs.jsonl"
    r0, r1 = (json.loads(line) for line in rows_file.read_text().splitlines())
    stopped = {**r1, "status": "interrupted", "reason": "interrupted at t = 0.1 s"}
    rows_file.write_text(json.dumps(r0) + "\n" + json.dumps(stopped) + "\n")
    with pytest.warns(UserWarning, match="1 interrupted"):
        df = campaign.run(plan, out=out, workers=1)
    assert df.attrs["complete"] and df.attrs["ran"] == 1
    assert list(df["status"]) == list(first["status"])
    on_disk = [json.loads(line) for line in rows_file.read_text().splitlines()]
    assert [r["status"] for r in on_disk] == list(first["status"])
    assert json.loads((out / REJECTED_FILE).read_text())["line"] == json.dumps(stopped)


@pytest.mark.parametrize("items", [
    ["campaign={runs: 2, vary: {plant.mujoco.armature: {uniform: [0, 0.05]}}}"],
    ["plant.engine=pinocchio", "campaign={runs: 2, vary: {plant.mujoco.damping: {grid: [0, 1]}}}"],
    ["plant.engine=mujoco", "plant.mujoco.armature=0.1", "plant.uncertainty={type: inertial}",
     "campaign={runs: 2, vary: {plant.engine: {choice: [pinocchio, mujoco]}}}"],
])
def test_varying_what_only_the_mujoco_plant_reads_on_pinocchios_is_refused(items):
    # each run would be refused (or, before, would all be the same run): said before any runs
    with pytest.raises(ConfigError, match=r"plant\.mujoco") as info:
        campaign.plan(TWOLINK, items)
    assert info.value.field.startswith(("campaign.vary.plant.mujoco.",
                                        "campaign.vary.plant.engine"))


def test_a_keep_metric_no_run_has_is_said_in_the_report(tmp_path):
    # (an outside tester: MAX over t > 2 s of runs that end before: the "worst" runs were
    # kept and listed by nothing, without a word)
    out = tmp_path / "c"
    res = cli("campaign", TWOLINK, "--out", out, "--workers", "1",
              *sets(["simulation.duration=0.3", "campaign={runs: 2, controllers: [ude], "
                     "keep: {worst: 1, failed: false}}"]), timeout=120)
    assert res.returncode == 0, res.stderr
    report = (out / "report.md").read_text()
    assert "No run has max_error (campaign.keep.metric: max_error is over t >" in report
    assert "(the first runs: no run has max_error)" in report
