"""Results as data: metrics from the series, files round trips, missing values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import CONFIGS, load

from udetask.errors import ResultsError
from udetask.results import RunMetrics, load_run, numbers, write_run
from udetask.spec import resolve


@pytest.fixture(scope="module")
def result():
    return resolve(load("twolink.yaml", "simulation.duration=2.5")).run()


def test_metrics_follow_from_the_series(result):
    m = result.metrics()
    e = result.series["y"] - result.series["yd"]
    np.testing.assert_allclose(m.rms_error, np.sqrt(np.mean(e**2, axis=0)), rtol=1e-15)
    late = result.time > 2.0
    np.testing.assert_allclose(m.max_error, np.abs(e[late]).max(axis=0), rtol=1e-15)
    assert m.samples == len(result.time) == 251


def test_a_results_folder_round_trips(tmp_path, result):
    done = write_run(tmp_path / "r", result, {"note": "x"}, extra={"versions": {"a": "1"}})
    assert done.folder == tmp_path / "r"
    written = done.metrics
    back = load_run(tmp_path / "r")
    assert set(back.series) == set(result.series)
    for k, v in result.series.items():
        np.testing.assert_allclose(back.series[k], v, rtol=1e-9, atol=1e-12, err_msg=k)
    again = back.metrics()
    assert again.status == written.status and again.samples == written.samples
    np.testing.assert_allclose(again.tau_commanded_max, written.tau_commanded_max, rtol=1e-15)
    np.testing.assert_allclose(again.rms_error, written.rms_error, rtol=1e-8)
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["versions"] == {"a": "1"}


def test_metrics_json_round_trips_missing_values():
    m = resolve(load("twolink.yaml", "simulation.duration=0.5")).run().metrics()
    assert all(math.isnan(x) for x in m.max_error)          # the run ends before t = 2 s
    data = m.to_json()
    assert data["max_error"] == [None, None]
    json.dumps(data, allow_nan=False)
    back = RunMetrics.from_json(data)
    assert all(math.isnan(x) for x in back.max_error) and back.rms_error == m.rms_error
    assert numbers(back.max_error) == "-, -"


def test_a_truncated_folder_is_a_results_error(tmp_path, result):
    write_run(tmp_path / "r", result, {})
    (tmp_path / "r" / "metrics.json").write_text("{\"status\": ")
    with pytest.raises(ResultsError, match=r"metrics\.json"):
        load_run(tmp_path / "r")
    with pytest.raises(ResultsError, match="not a results folder"):
        load_run(tmp_path / "nothing")


def test_plot_draws_one_run(result, tmp_path):
    figs = result.plot(tmp_path)
    assert len(figs) == 4
    assert "t > 2 s" in figs["Fig. 2: tracking error"].axes[1].get_title()
    assert (tmp_path / "fig3_inputs.png").stat().st_size > 10_000


def test_a_folder_created_meanwhile_by_another_run_is_not_replaced(tmp_path):
    from udetask.results import folders
    from udetask.results.folders import MARKER, atomic_folder

    out = tmp_path / "out"
    target = atomic_folder(out)
    with target as tmp:
        (tmp / "mine.txt").write_text("second run")
        out.mkdir()                                   # the first run lands meanwhile
        (out / MARKER).write_text("x")
        (out / "theirs.txt").write_text("first run")
    assert (out / "theirs.txt").read_text() == "first run"
    beside = target.written                           # the writer says where, nothing global
    assert beside != out and beside.parent == tmp_path
    assert not hasattr(folders, "LAST_WRITTEN")
    assert (beside / "mine.txt").read_text() == "second run"
    assert not list(tmp_path.glob(".out.partial-*"))


def test_a_full_disk_is_one_line_and_keeps_nothing_half_written(tmp_path, monkeypatch, result):
    import errno

    from udetask.errors import ConfigError
    from udetask.results import folders

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(folders, "write_run_files", lambda *a, **k: full())
    with pytest.raises(ConfigError, match="No space left") as info:
        folders.write_run(tmp_path / "r", result, {})
    assert str(tmp_path / "r") in info.value.field
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("umask", [0o002, 0o022, 0o027, 0o077])
def test_a_results_folder_has_the_permissions_mkdir_gives(tmp_path, umask):
    """A results folder follows the user's umask like any folder (a temporary folder would
    be 0o700, unreadable to a group sharing the results)."""
    import os
    import stat

    from udetask.results.folders import atomic_folder

    previous = os.umask(umask)
    try:
        with atomic_folder(tmp_path / "run") as tmp:
            (tmp / "metrics.json").write_text("{}")
        (tmp_path / "by-mkdir").mkdir()
    finally:
        os.umask(previous)
    mode = stat.S_IMODE((tmp_path / "run").stat().st_mode)
    assert mode == stat.S_IMODE((tmp_path / "by-mkdir").stat().st_mode) == 0o777 & ~umask


# ----------------------------------------------------------------------------- --out races
def _cli(*args):
    from click.testing import CliRunner

    from udetask.cli import main

    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("appears", ["an empty folder", "a udetask results folder"])
def test_an_out_created_while_the_run_computes_gets_the_results_beside_it(
        tmp_path, monkeypatch, appears):
    """Another process creating --out while a run computes (after --out was checked, before
    the results are written) loses nothing: the run's results go beside it with a warning,
    and the other folder is left as it was."""
    import os
    import re

    from udetask.results.folders import MARKER
    from udetask.spec import RunSpec

    out = tmp_path / "race"
    simulate = RunSpec.run

    def run_then_race(self, *args, **kwargs):        # the other process lands meanwhile
        result = simulate(self, *args, **kwargs)
        out.mkdir()
        if appears == "a udetask results folder":
            (out / MARKER).write_text("x")
            (out / "metrics.json").write_text("theirs")
        return result

    monkeypatch.setattr(RunSpec, "run", run_then_race)
    res = _cli("run", CONFIGS / "twolink.yaml", "--set", "simulation.duration=0.2", "--out",
               out, "--quiet")
    assert res.exit_code == 0, res.output + res.stderr
    beside = [p for p in tmp_path.iterdir() if p.name != "race"]
    assert len(beside) == 1, beside
    assert re.fullmatch(rf"race-\d{{8}}-\d{{6}}-{os.getpid()}", beside[0].name)
    assert {p.name for p in beside[0].iterdir()} >= {"metrics.json", "timeseries.csv",
                                                     "config.yaml", MARKER}
    warning = [line for line in res.stderr.splitlines() if line.startswith("warning:")]
    assert len(warning) == 1 and str(beside[0]) in warning[0], res.stderr
    if appears == "a udetask results folder":        # theirs untouched
        assert (out / "metrics.json").read_text() == "theirs"
        assert {p.name for p in out.iterdir()} == {MARKER, "metrics.json"}
    else:
        assert list(out.iterdir()) == []


@pytest.mark.parametrize("command", ["run", "compare", "campaign"])
@pytest.mark.parametrize("out", ["/proc/udetask-x", "n" * 300, "a" * 240])
def test_an_out_that_cannot_be_created_is_one_line_before_anything_runs(
        tmp_path, monkeypatch, command, out):
    """--out in a folder that refuses new entries (/proc, even to root), or a name longer
    than the file system allows (the temporary sibling's suffix included), is refused in one
    line naming --out with exit 2, before anything is simulated, and nothing is written."""
    import importlib

    from udetask.spec import RunSpec

    execute = importlib.import_module("udetask.campaign.execute")    # the module, not its

    def never(*args, **kwargs):
        raise AssertionError("simulated despite a bad --out")

    monkeypatch.setattr(RunSpec, "run", never)
    monkeypatch.setattr(execute, "execute", never)                     # function of that name
    monkeypatch.chdir(tmp_path)
    extra = ["--set", "campaign={runs: 1, controllers: [ude]}"] if command == "campaign" else []
    res = _cli(command, CONFIGS / "twolink.yaml", "--out", out, "--quiet", *extra)
    assert res.exit_code == 2, (res.exit_code, res.output, res.stderr, res.exception)
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: --out"), err
    assert list(tmp_path.iterdir()) == []


def test_the_csv_rows_are_numpy_savetxt_s_character_for_character():
    import io

    from udetask.results.folders import csv_rows

    rng = np.random.default_rng(3)
    for shape in [(2001, 25), (1, 3), (7, 1), (0, 4)]:
        block = rng.standard_normal(shape) * 10.0 ** rng.integers(-300, 300, shape)
        flat = block.reshape(-1)
        for k, special in enumerate([np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324, 1e308]):
            flat[k::11] = special
        written = io.StringIO()
        np.savetxt(written, block, delimiter=",", fmt="%.10g")
        assert csv_rows(block) == written.getvalue(), shape


def test_an_out_after_the_working_folder_was_removed(tmp_path, monkeypatch):
    from pathlib import Path

    from udetask.errors import ConfigError
    from udetask.results.folders import check_out

    def gone():
        raise FileNotFoundError(2, "No such file or directory")

    monkeypatch.setattr(Path, "cwd", staticmethod(gone))
    assert check_out(tmp_path / "run") == tmp_path / "run"      # an absolute one still works
    with pytest.raises(ConfigError, match="relative to a working folder that no longer"):
        check_out("results/run")
