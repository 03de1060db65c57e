"""Campaigns: the samples as specified, the same table whatever executes them (1 worker, 2
workers, a real Dask cluster), rows appended and resumed after Ctrl-C, exceptions and invalid
samples as rows, and the folder's safety rules."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from conftest import CONFIGS, ROOT

from udetask import campaign
from udetask.campaign.sampling import grid_points, samples
from udetask.config import CampaignConfig
from udetask.errors import ConfigError

TWOLINK = CONFIGS / "twolink.yaml"
TIMING = ("wall_time_s", "run_wall_s")


def small(runs=4, duration=0.4, controllers="[ude, idcsmc]", extra=""):
    """Overrides making configs/twolink.yaml a small campaign."""
    return [f"simulation.duration={duration}", "simulation.on_violation=continue",
            "parameters={A: 1.0}", "plant.disturbance=['A*sin(t)', 'A*sin(t)']",
            f"campaign={{runs: {runs}, seed: 7, controllers: {controllers}, vary: "
            "{plant.uncertainty.inertia: {uniform: [0.8, 1.2]}, parameters.A: {normal: "
            f"{{mean: 1.0, std: 0.3}}}}{extra}}}, keep: {{worst: 1, failed: 2}}}}"]


def without_timing(df):
    return df.drop(columns=[c for c in TIMING if c in df.columns])


# ----------------------------------------------------------------------------- sampling
def test_grids_combine_as_a_product_and_random_entries_are_drawn_runs_times():
    c = CampaignConfig.model_validate({"runs": 3, "vary": {
        "a": {"grid": [1, 2]}, "b": {"grid": ["x", "y", "z"]}, "c": {"uniform": [0, 1]}}})
    assert grid_points(c) == [{"a": 1, "b": "x"}, {"a": 1, "b": "y"}, {"a": 1, "b": "z"},
                              {"a": 2, "b": "x"}, {"a": 2, "b": "y"}, {"a": 2, "b": "z"}]
    got = samples(c, joints=2, axes=2)
    assert len(got) == 18
    assert [(s.values["a"], s.values["b"]) for s in got[:4]] == [(1, "x")] * 3 + [(1, "y")]
    assert len({s.values["c"] for s in got}) == 18 and all(0 <= s.values["c"] <= 1 for s in got)


def test_per_element_draws_and_seeds_depend_on_the_campaign_seed_and_index_alone():
    c = CampaignConfig.model_validate({"runs": 50, "seed": 3, "vary": {
        "m": {"uniform": [0.5, 1.5], "size": "joints"},
        "p": {"uniform": [[0, 10], [1, 11]]},
        "q": {"normal": {"mean": [0.2, -0.2], "std": [0.0, 1e-3]}},
        "k": {"choice": ["ude", "idcsmc"]}}})
    every = samples(c, joints=7, axes=3)
    assert all(len(s.values["m"]) == 7 for s in every)
    m = np.array([s.values["m"] for s in every])
    assert m.min() >= 0.5 and m.max() <= 1.5 and np.corrcoef(m[:, 0], m[:, 1])[0, 1] < 0.5
    p = np.array([s.values["p"] for s in every])
    assert (p[:, 0] <= 1).all() and (p[:, 1] >= 10).all()
    q = np.array([s.values["q"] for s in every])
    assert (q[:, 0] == 0.2).all() and 0 < q[:, 1].std() < 3e-3
    assert {s.values["k"] for s in every} == {"ude", "idcsmc"}
    some = samples(c, 7, 3, [41, 7])          # any subset, in any order: the same samples
    assert [s.values for s in some] == [every[41].values, every[7].values]
    assert [s.seed for s in some] == [every[41].seed, every[7].seed]
    other = samples(CampaignConfig.model_validate({**c.model_dump(), "seed": 4}), 7, 3, [7])
    assert other[0].values != every[7].values


@pytest.mark.parametrize("bad", [{"a": {"uniform": [1, 0]}}, {"a": {}},
                                 {"a": {"uniform": [0, 1], "grid": [1]}},
                                 {"a": {"grid": [1, 2], "size": 3}}, {"1x": {"grid": [1]}},
                                 {"campaign.runs": {"grid": [1]}}])
def test_malformed_variations_are_refused(bad):
    with pytest.raises(ValueError):
        CampaignConfig.model_validate({"vary": bad})


# ----------------------------------------------------------------------------- executing
@pytest.mark.slow
def test_the_same_table_with_one_worker_two_workers_and_a_dask_cluster():
    from dask.distributed import Client, LocalCluster

    plan = campaign.plan(TWOLINK, small(runs=5))
    one = campaign.run(plan, workers=1)
    two = campaign.run(plan, workers=2)
    assert len(one) == 10 and one.attrs["complete"]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask = campaign.run(plan, executor=client.get_executor())
    for other in (two, dask):
        assert without_timing(other).equals(without_timing(one))   # bit-identical
    assert set(one["status"]) <= {"ok", "constraint_violated"}
    assert one["engine"].eq("compiled").all()




def _register_boom():
    from udetask.controllers import registry
    from udetask.controllers.idcsmc import IDCSMCController

    class BoomController(IDCSMCController):
        name = "boom"

        def compute(self, t, terms, ref, state, want_signals=False):
            if want_signals:        # in the run (the step-size check asks for no signals)
                raise RuntimeError("the plugin failed")
            return super().compute(t, terms, ref, state, want_signals)

    registry.register(BoomController)


def test_a_worker_exception_and_an_invalid_sample_become_rows(tmp_path):
    _register_boom()
    overrides = small(runs=2, controllers="[ude, boom]",
                      extra=", plant.torque_limit: {choice: [[15, 5], [-1, 5]]}")
    plan = campaign.plan(TWOLINK, overrides)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
        df = campaign.run(plan, executor=pool, out=tmp_path / "c")
    assert len(df) == 4 and df.attrs["complete"]
    boom = df[df["controller"] == "boom"]
    # the plugin's exception ends its run (status plugin_error, the prefix's metrics kept)
    assert set(boom["status"]) <= {"plugin_error", "invalid"}
    errors = boom[boom["status"] == "plugin_error"]
    assert all("raised RuntimeError: the plugin failed" in r for r in errors["reason"])
    invalid = df[df["status"] == "invalid"]
    assert all(r.startswith("plant.torque_limit") for r in invalid["reason"])
    assert len(errors) + len(invalid) >= 2
    on_disk = [json.loads(line) for line in (tmp_path / "c" / "runs.jsonl").read_text()
               .splitlines()]
    assert len(on_disk) == 4
    assert (tmp_path / "c" / "summary.parquet").is_file()
    report = (tmp_path / "c" / "report.md").read_text()
    for figure in ("fig_distributions.png", "fig_metric_vs_values.png"):
        path = tmp_path / "c" / figure
        assert figure in report and 10_000 < path.stat().st_size < 2_000_000, figure


def test_a_2d_grid_draws_its_success_region(tmp_path):
    overrides = [*small(runs=1, duration=0.3, controllers="[ude]")[:-1],
                 "campaign={controllers: [ude], vary: {controller.c1: {grid: [20, 40]}, "
                 "controller.c2: {grid: [50, 100]}}}"]
    df = campaign.run(campaign.plan(TWOLINK, overrides), out=tmp_path / "g", workers=1)
    assert len(df) == 4 and sorted(zip(df["controller.c1"], df["controller.c2"])) == [
        (20, 50), (20, 100), (40, 50), (40, 100)]
    path = tmp_path / "g" / "fig_success_region.png"
    assert 10_000 < path.stat().st_size < 2_000_000


def _started_campaign(out, overrides, rows=3):
    """`udetask campaign` in its own process group, once ``rows`` runs are on disk."""
    args = [sys.executable, "-m", "udetask", "campaign", str(TWOLINK), "--out", str(out),
            "--workers", "2", "--quiet"]
    for item in overrides:
        args += ["--set", item]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    rows_file = out / "runs.jsonl"
    deadline = time.time() + 60
    while time.time() < deadline and (not rows_file.is_file()
                                      or len(rows_file.read_text().splitlines()) < rows):
        time.sleep(0.1)
    return proc, rows_file


@pytest.mark.slow
def test_ctrl_c_keeps_every_finished_run_and_the_same_command_resumes(tmp_path):
    out = tmp_path / "camp"
    proc, rows_file = _started_campaign(out, small(runs=40, duration=2.0, controllers="[ude]"))
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    done = len(rows_file.read_text().splitlines())
    assert 3 <= done < 40, done
    plan = campaign.plan(TWOLINK, small(runs=40, duration=2.0, controllers="[ude]"))
    df = campaign.run(plan, out=out, workers=2)
    assert df.attrs["complete"] and df.attrs["ran"] == 40 - done      # only what was missing
    assert sorted(df["run"]) == list(range(40))
    reference = campaign.run(plan, workers=2)
    assert without_timing(df).equals(without_timing(reference))


def test_another_campaign_in_the_same_folder_is_refused_unless_forced(tmp_path):
    out = tmp_path / "c"
    campaign.run(campaign.plan(TWOLINK, small(runs=1, duration=0.2, controllers="[ude]")),
                 out=out, workers=1)
    changed = campaign.plan(TWOLINK, small(runs=1, duration=0.3, controllers="[ude]"))
    with pytest.raises(ConfigError, match="another campaign") as info:
        campaign.run(changed, out=out, workers=1)
    assert info.value.field == "--out"
    df = campaign.run(changed, out=out, workers=1, force=True)
    assert len(df) == 1 and df.attrs["ran"] == 1
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a udetask results folder"):
        campaign.run(changed, out=mine, workers=1, force=True)
    assert (mine / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("overrides, field", [
    (["campaign={runs: 2, vary: {plant.uncertainty.inertai: {uniform: [0.8, 1.2]}}}"],
     "campaign.vary.plant.uncertainty.inertai"),
    (["campaign={runs: 2, controllers: [udee]}"], "campaign.controllers"),
    (["campaign={runs: 0}"], "campaign.runs"),
    ([], "campaign"),
])
def test_a_bad_campaign_is_one_line_and_exit_2(tmp_path, overrides, field):
    args = [sys.executable, "-m", "udetask", "campaign", str(TWOLINK), "--out",
            str(tmp_path / "c")]
    for item in overrides:
        args += ["--set", item]
    res = subprocess.run(args, cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and field in res.stderr, res.stderr
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process table")
def test_a_killed_worker_keeps_every_finished_run(tmp_path):
    out = tmp_path / "camp"
    overrides = small(runs=30, duration=2.0, controllers="[ude]")
    proc, rows_file = _started_campaign(out, overrides)
    # the pool's workers (forked: the parent's command line), not the derivative cache's
    # sympy process (`python -c ... _serve`), which a cold cache starts first
    listed = subprocess.run(["ps", "-o", "pid=,args=", "--ppid", str(proc.pid)],
                            capture_output=True, text=True).stdout.splitlines()
    children = [line.split(None, 1)[0] for line in listed if "_serve" not in line]
    assert children, f"no worker process: {listed}"
    os.kill(int(children[0]), signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "Traceback" not in err, err
    assert "worker" in err and "run the same command again" in err, err
    done = len(rows_file.read_text().splitlines())
    assert 3 <= done < 30
    df = campaign.run(campaign.plan(TWOLINK, overrides), out=out, workers=2)
    assert df.attrs["complete"] and df.attrs["ran"] == 30 - done


def test_a_worker_that_dies_mid_chunk_keeps_the_chunks_finished_runs(tmp_path, monkeypatch):
    """A chunk's rows came back only with the whole chunk: a worker that died after some of
    its runs (os._exit in a plugin, the OOM killer) lost them.  Its spooled rows are kept."""
    from udetask.controllers import registry
    from udetask.controllers.idcsmc import IDCSMCController

    class Dies(IDCSMCController):
        name = "test_dies"

        def compute(self, t, terms, ref, state, want_signals=False):
            if want_signals:                  # in its run (not in the step-size check)
                os._exit(7)
            return super().compute(t, terms, ref, state, want_signals)

    import importlib
    import tempfile

    execute_module = importlib.import_module("udetask.campaign.execute")
    made, real = [], tempfile.mkdtemp

    def mkdtemp(*args, **kwargs):
        path = real(*args, **kwargs)
        if kwargs.get("prefix") == "udetask-campaign-":
            made.append(path)
        return path

    monkeypatch.setattr(execute_module.tempfile, "mkdtemp", mkdtemp)
    registry.register(Dies)
    overrides = small(runs=3, duration=0.1, controllers="[ude, test_dies]")
    plan = campaign.plan(TWOLINK, overrides)
    assert execute_module.chunk_size(plan) >= 4           # the whole campaign is one chunk
    df = campaign.run(plan, out=tmp_path / "c", workers=1)
    assert not df.attrs["complete"]
    kept = [json.loads(line) for line in (tmp_path / "c" / "runs.jsonl").read_text()
            .splitlines()]
    # sample 0: ude finished before test_dies killed the worker; nothing after it ran
    assert [(r["run"], r["controller"], r["status"]) for r in kept] == [(0, "ude", "ok")]
    assert len(made) == 1 and not os.path.exists(made[0])   # its spool folder is removed


def test_a_pool_broken_while_chunks_are_submitted_keeps_the_finished_runs(monkeypatch):
    # (CI once: a worker killed while the parent submitted more chunks; submit raised
    # BrokenProcessPool outside the handling of a lost worker, a traceback) an executor whose
    # third submit finds the pool broken: the two chunks before it are kept, the rest missing
    import importlib
    from concurrent.futures import ThreadPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    execute_module = importlib.import_module("udetask.campaign.execute")
    monkeypatch.setattr(execute_module, "chunk_size", lambda plan_: 1)   # a run per chunk

    class BreaksAtTheThirdSubmit(ThreadPoolExecutor):
        submitted = 0

        def submit(self, *args, **kwargs):
            self.submitted += 1
            if self.submitted == 3:
                raise BrokenProcessPool("A child process terminated abruptly")
            return super().submit(*args, **kwargs)

    plan = campaign.plan(TWOLINK, small(runs=5, duration=0.2, controllers="[ude]"))
    with BreaksAtTheThirdSubmit(max_workers=1) as pool:
        outcome = execute_module.execute(plan, pool)
    assert outcome.stopped.startswith("a worker or the scheduler failed (BrokenProcessPool")
    assert 1 <= len(outcome.rows) < 5 and outcome.missing == 5 - len(outcome.rows)
