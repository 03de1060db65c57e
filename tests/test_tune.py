"""Tuning: the refusals (one line, exit 2, nothing written), the objectives' priority order,
failed and pruned trials, resume, results that run, and two processes sharing one study."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
import yaml
from click.testing import CliRunner
from conftest import CONFIGS, ROOT

from udetask import tune
from udetask.cli import main
from udetask.config import TuneObjective
from udetask.errors import ConfigError
from udetask.loading import load_config
from udetask.tune.evaluate import rounds
from udetask.tune.folder import default_storage, prepare
from udetask.tune.objective import Objectives, objectives_of, ok_rate_bound, run_value
from udetask.tune.study import open_study, storage_of

TUNE = CONFIGS / "twolink-tune.yaml"
#: starts 1 mm from the upper x bound, then the paper's: with K >= 0.01 the first is refused
#: by the step-size check (its NSDF mode is too fast for dt), with K = 0.002 every one runs
STARTS = "[[0.239, 0.205], [0.235, 0.205], [0.2352, 0.2048]]"


def short(*extra: str) -> list[str]:
    """Overrides making the example a tune of 0.3 s runs on 3 plants."""
    return ["simulation.duration=0.3", "metrics.max_error_after=0.1",
            "tune.params={controller.K: {low: 0.0003, high: 0.6, log: true}}",
            f"tune.plants={{runs: 1, vary: {{initial.position: {{grid: {STARTS}}}}}}}",
            "tune.constraints={}", "tune.rounds=3", *extra]


# ----------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("override, field", [
    ("tune.params={controller.c1: {low: 50, high: 5}}", "tune.params.controller.c1"),
    ("tune.params={controller.c1: {low: 5, high: 5}}", "tune.params.controller.c1"),
    ("tune.params={controller.c1: {low: 0, high: 5, log: true}}", "tune.params.controller.c1"),
    ("tune.params={controller.c9: {low: 1, high: 5}}", "tune.params.controller.c9"),
    ("tune.params={plant.uncertainty.mas: {low: 1, high: 5}}", "tune.params.plant.uncertainty.mas"),
    ("tune.params={parameters.B: {low: 1, high: 5}}", "tune.params.parameters.B"),
    ("tune.params={parameters.A: {low: 1, high: 5}}", "tune.params.parameters.A"),
    # a key that takes no number (every trial would fail: an outside review)
    ("tune.params={controller.ude_input: {low: 1, high: 5}}",
     "tune.params.controller.ude_input"),
    ("tune.objective=[{maximize: ok_rat}]", "tune.objective[0].maximize"),
    ("tune.objective=[{minimize: max_error.q150}]", "tune.objective[0].minimize"),
    ("tune.objective=[{minimize: max_error.p95}]", "tune.objective[0].minimize"),
    ("tune.objective=[{minimize: max_error, maximize: ok_rate}]", "tune.objective[0]"),
    ("tune.constraints={tau_comanded_max: 100}", "tune.constraints.tau_comanded_max"),
    ("tune.plants={runs: 2, vary: {plant.uncertainty.mas: {uniform: [0.5, 1]}}}",
     "tune.plants.vary.plant.uncertainty.mas"),
    ("tune.pruner=bound", "tune.pruner"),
    ("tune.sampler=annealing", "tune.sampler"),
    ("tune=null", "tune"),
    ("tune.params={controller.K: {low: 0.5, high: 2.5, integer: true}}",
     "tune.params.controller.K"),
    # MAX over t > 1000 s of 10 s runs: NaN on every trial (an outside tester)
    ("metrics.max_error_after=1000", "metrics.max_error_after"),
])
def test_a_bad_tune_section_is_one_line_exit_2_before_anything_runs(tmp_path, override, field):
    extra = ["--set", "tune.objective=[{minimize: max_error.q95}]"] \
        if override == "tune.pruner=bound" else []
    out = tmp_path / "t"
    res = CliRunner().invoke(main, ["tune", str(TUNE), "--out", str(out), *extra,
                                    "--set", override])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}:"), res.output
    assert not out.exists()


def test_nsga2_cannot_prune_and_a_key_is_tuned_or_varied_not_both():
    with pytest.raises(ConfigError, match=r"tune\.pruner"):
        tune.plan(TUNE, ["tune.sampler=nsga2", "tune.pruner=median"])
    with pytest.raises(ConfigError) as exc:
        tune.plan(TUNE, ["tune.params={parameters.A: {low: 0, high: 1}}"])
    assert exc.value.field == "tune.params.parameters.A" and "also varied" in exc.value.detail


# ----------------------------------------------------------------------------- objectives
def _rows(ok: int, errors: list[float], n: int) -> list[dict]:
    rows = [{"run": i, "status": "ok", "max_error_x": e, "max_error_z": e / 2}
            for i, e in enumerate(errors[:ok])]
    return rows + [{"run": i, "status": "diverged", "max_error_x": 0.0}
                   for i in range(ok, n)]


def test_the_objectives_are_ranked_in_their_listed_order():
    ok_first = Objectives(tuple(objectives_of([TuneObjective(maximize="ok_rate"),
                                               TuneObjective(minimize="max_error.q95")])), ())
    error_first = Objectives(tuple(objectives_of([TuneObjective(minimize="max_error.q95"),
                                                  TuneObjective(maximize="ok_rate")])), ())
    many_ok = _rows(10, [1e-3] * 10, 10)            # every plant ok, larger error
    few_ok = _rows(9, [1e-4] * 9, 10)               # one plant fails, smaller error
    assert run_value(many_ok[0], "max_error") == 1e-3           # the max over the axes
    for objectives, winner in ((ok_first, many_ok), (error_first, few_ok)):
        a, b = objectives.judge(many_ok), objectives.judge(few_ok)
        best = min((a, b), key=objectives.key)
        assert best == objectives.judge(winner)
        ref = objectives.judge(many_ok).values
        sa, sb = (objectives.scalar(j, ref, 10, penalty=False) for j in (a, b))
        assert (sa < sb) == (winner is many_ok)      # the scalar keeps the order


def test_the_scalar_never_trades_ok_rate_for_a_later_objective():
    objectives = Objectives(tuple(objectives_of([TuneObjective(maximize="ok_rate"),
                                                 TuneObjective(minimize="max_error.q95")])), ())
    n = 20
    ref = {"max_error.q95": 1e-3}
    worst_error_more_ok = objectives.judge(_rows(n, [1e9] * n, n))
    best_error_fewer_ok = objectives.judge(_rows(n - 1, [0.0] * n, n))
    assert (objectives.scalar(worst_error_more_ok, ref, n, False)
            < objectives.scalar(best_error_fewer_ok, ref, n, False))
    none_ok = objectives.judge(_rows(0, [], n))
    assert math.isnan(none_ok.values["max_error.q95"])
    assert objectives.key(none_ok) > objectives.key(best_error_fewer_ok)


def test_rounds_split_the_plants_the_same_way_for_every_trial():
    assert [len(r) for r in rounds(10, 4)] == [2, 3, 2, 3]
    assert [list(r) for r in rounds(2, 4)] == [[0], [1]]
    assert ok_rate_bound(ok=1, done=2, plants=4) == 0.75


# ----------------------------------------------------------------------------- trials
def test_a_failed_trial_has_its_reason_and_a_trial_that_cannot_win_is_pruned(tmp_path):
    plan = tune.plan(TUNE, short())
    out = prepare(tmp_path / "t", plan)
    study = open_study(plan, storage_of(default_storage(out)))   # the own gains come first
    for k in (0.002, 0.05, 0.5):        # every plant ok; plant 0 refused; the nominal refused
        study.enqueue_trial({"controller.K": k})
    result = tune.run(plan, trials=4, out=out, workers=2)
    trials = {t.number: t for t in result.study.trials}
    assert [trials[i].state.name for i in range(4)] == ["COMPLETE", "COMPLETE", "PRUNED",
                                                        "FAIL"]
    assert trials[0].params == {"controller.K": 0.01}
    assert [trials[i].user_attrs["judgement"]["ok"] for i in (0, 1)] == [2, 3]
    assert trials[2].user_attrs["plants_run"] == 1          # stopped after the first round
    assert "simulation.dt" in trials[3].user_attrs["reason"]
    assert result.best.number == 1
    table = result.trials
    assert "simulation.dt" in table.loc[table["number"] == 3, "reason"].item()
    report = (out / "report.md").read_text()
    assert "Failed trials" in report and "+33.3 points" in report


@pytest.mark.slow
def test_a_rerun_with_more_trials_runs_only_the_missing_ones(tmp_path):
    out = tmp_path / "t"
    first = tune.run(tune.plan(TUNE, short()), trials=2, out=out, workers=2)
    assert first.outcome.ran == 2 and len(first.study.trials) == 2
    again = tune.run(tune.plan(TUNE, short()), trials=2, out=out, workers=2)
    assert again.outcome.ran == 0
    more = tune.run(tune.plan(TUNE, short()), trials=4, out=out, workers=2)
    assert more.outcome.ran == 2 and [t.number for t in more.study.trials] == [0, 1, 2, 3]
    assert more.study.trials[0].params == {"controller.K": 0.01}     # the config's own first
    for name in ("study.db", "best.yaml", "trials.parquet", "plants.parquet", "report.md",
                 "history.png", "own-vs-best.png"):
        assert (out / name).is_file(), name
    # best.yaml is a config udetask runs, with the best gains, never worse than the own
    best = load_config(out / "best.yaml")
    assert best.tune is None
    assert best.controller.model_extra["K"] == pytest.approx(more.best.params["controller.K"])
    own, best_row = more.summary["best"]["comparison"][0][1:3]
    assert int(best_row.split("(")[1].split("/")[0]) >= int(own.split("(")[1].split("/")[0])
    assert "ok rate" in (out / "report.md").read_text()
    # another tune in the same folder is refused, nothing touched
    with pytest.raises(ConfigError, match="holds another tune"):
        tune.run(tune.plan(TUNE, short("tune.seed=8")), trials=1, out=out)
    # tune.yaml deleted: the study says whose it is, and it goes on (an outside tester:
    # "a results folder of another udetask command", the trials stranded)
    (out / "tune.yaml").unlink()
    with pytest.raises(ConfigError, match=r"tune\.yaml' is missing or damaged"):
        tune.run(tune.plan(TUNE, short("tune.seed=8")), trials=1, out=out)
    assert not (out / "tune.yaml").exists()
    resumed = tune.run(tune.plan(TUNE, short()), trials=4, out=out, workers=2)
    assert resumed.outcome.ran == 0 and "fingerprint" in (out / "tune.yaml").read_text()


@pytest.mark.slow
def test_two_processes_share_one_sqlite_study_and_the_command_writes_its_results(tmp_path):
    db = f"sqlite:///{tmp_path / 'shared.db'}"
    args = [sys.executable, "-m", "udetask", "tune", str(TUNE), "--trials", "4", "-j", "1",
            "--storage", db, "--quiet"]
    for item in short():
        args += ["--set", item]
    procs = [subprocess.Popen([*args, "--out", str(tmp_path / name)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in ("a", "b")]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    plan = tune.plan(TUNE, short())
    study = open_study(plan, storage_of(db))
    numbers = [t.number for t in study.trials]
    assert len(numbers) == len(set(numbers))
    done = [t for t in study.trials if t.state.name in ("COMPLETE", "PRUNED", "FAIL")]
    assert 4 <= len(done) <= 5              # each process may finish one trial past 4
    for name in ("a", "b"):
        assert yaml.safe_load((tmp_path / name / "tune.yaml").read_text())["study"] == \
            plan.study_name()
        assert (tmp_path / name / "best.yaml").is_file()


def test_a_constraint_ranks_feasible_trials_first_and_penalises_without_optuna_constraints():
    from udetask.config import TuneBound
    from udetask.tune.objective import constraints_of

    objectives = Objectives(tuple(objectives_of([TuneObjective(maximize="ok_rate")])),
                            tuple(constraints_of({"max_error": TuneBound.model_validate(2e-3),
                                                  "max_error.q50": TuneBound(min=1e-4)})))
    n = 10
    feasible = objectives.judge(_rows(8, [1e-3] * n, n))
    too_large = objectives.judge(_rows(10, [3e-3] * n, n))      # worst plant above 2e-3
    assert feasible.feasible and not too_large.feasible
    assert too_large.violations["max_error"] == pytest.approx(1e-3)
    assert objectives.key(feasible) < objectives.key(too_large)
    assert (objectives.scalar(feasible, {}, n, penalty=True)
            < objectives.scalar(too_large, {}, n, penalty=True))
    assert not objectives.judge(_rows(10, [5e-5] * n, n)).feasible    # below the min


def test_best_yaml_pins_the_urdf_the_study_read(tmp_path):
    """best.yaml records the URDF's sha256 as the plan read it (the config was only parsed
    there): a rerun after the arm's file changed is refused, naming robot.urdf_sha256."""
    import hashlib
    import shutil

    from udetask.errors import RobotError
    from udetask.spec import resolve
    from udetask.tune.report import best_config

    shutil.copy(ROOT / "robots" / "twolink.urdf", tmp_path / "arm.urdf")
    data = yaml.safe_load(TUNE.read_text())
    data["robot"]["urdf"] = str(tmp_path / "arm.urdf")
    (tmp_path / "tune.yaml").write_text(yaml.safe_dump(data))
    plan = tune.plan(tmp_path / "tune.yaml", short())
    best = best_config(plan, {"controller.K": 0.02})
    read = hashlib.sha256((tmp_path / "arm.urdf").read_bytes()).hexdigest()
    assert best["robot"]["urdf_sha256"] == read
    (tmp_path / "best.yaml").write_text(yaml.safe_dump(best))
    resolve(load_config(tmp_path / "best.yaml", ["simulation.duration=0.01"]))   # as it was
    text = (tmp_path / "arm.urdf").read_text()
    (tmp_path / "arm.urdf").write_text(text.replace("<robot", "<!-- edited -->\n<robot", 1))
    with pytest.raises(RobotError, match=r"robot\.urdf_sha256"):
        resolve(load_config(tmp_path / "best.yaml", ["simulation.duration=0.01"]))


def test_a_whole_number_parameter_is_tuned_over_integers_or_refused():
    # (an outside tester: nn_nodes_per_input sampled as 4.47..., every trial failed, exit 0)
    nn = ["controller={name: adaptive_nn}", "compare.params={}"]
    with pytest.raises(ConfigError, match="takes whole numbers only") as info:
        tune.plan(TUNE, [*nn, "tune.params={controller.nn_nodes_per_input: {low: 2, high: 6}}"])
    assert info.value.field == "tune.params.controller.nn_nodes_per_input"
    assert "add integer: true" in info.value.detail
    from udetask.tune.study import distributions

    plan = tune.plan(TUNE, [*nn, "tune.params={controller.nn_nodes_per_input: "
                            "{low: 2, high: 6, integer: true}}"])
    dist = distributions(plan)["controller.nn_nodes_per_input"]
    assert type(dist).__name__ == "IntDistribution" and (dist.low, dist.high) == (2, 6)
    assert plan.own_in_range() is None or isinstance(
        plan.own_in_range()["controller.nn_nodes_per_input"], int)
