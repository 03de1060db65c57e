"""Campaign and tune folders that can be trusted: nothing written through a link (the lock,
the rows, the summary, the figures, the kept runs), rows checked against the plan's
fingerprint and the row schema, resumes refused after the URDF or a data file changed, kept
runs checked, and ``--force`` removing only what udetask wrote."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from conftest import CONFIGS, ROOT
from test_campaign import TWOLINK, small

from udetask import campaign
from udetask.campaign.store import (
    LOCK_FILE,
    PLAN_KEY,
    REJECTED_FILE,
    SHA_KEY,
    FolderLock,
    Store,
    check_row,
    encode,
)
from udetask.errors import ConfigError

TINY = dict(runs=2, duration=0.2, controllers="[ude]")
NOTES = "my thesis notes\n"


def tiny(duration=0.2):
    return small(**{**TINY, "duration": duration})


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished tiny campaign (its plan, its folder); tests work on copies of it."""
    folder = tmp_path_factory.mktemp("done") / "c"
    plan = campaign.plan(TWOLINK, tiny())
    df = campaign.run(plan, out=folder, workers=1)
    assert df.attrs["complete"] and (folder / "runs").is_dir()
    return plan, folder, df


def copy_of(done, tmp_path):
    plan, folder, _ = done
    out = tmp_path / "c"
    shutil.copytree(folder, out, symlinks=True)
    return plan, out


def rows_of(out):
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def kept_folder(out):
    kept = sorted(p for p in (out / "runs").iterdir() if p.is_dir())
    assert kept
    return kept[0]


def refused(info, name):
    """A one-line ``--out`` refusal naming ``name``."""
    assert info.value.field == "--out" and name in info.value.detail, info.value
    assert "\n" not in str(info.value)


# ----------------------------------------------------------------------------- 1: the lock
@pytest.mark.parametrize("name", [LOCK_FILE, ".tune.lock"])
def test_a_lock_that_is_a_symlink_is_refused_and_its_target_untouched(tmp_path, name):
    folder = tmp_path / "c"
    folder.mkdir()
    notes = tmp_path / "notes.txt"
    notes.write_text(NOTES)
    (folder / name).symlink_to(notes)
    with pytest.raises(ConfigError) as info:
        FolderLock(folder / name)
    refused(info, name)
    assert "symbolic link" in info.value.detail
    assert notes.read_text() == NOTES


def test_a_lock_file_holding_what_udetask_did_not_write_is_refused(tmp_path):
    lock = tmp_path / LOCK_FILE
    lock.write_text(NOTES)
    with pytest.raises(ConfigError, match="not a pid"):
        FolderLock(lock)
    assert lock.read_text() == NOTES
    hard = tmp_path / "hard.lock"
    os.link(lock, hard)                           # a second name of a user's file
    with pytest.raises(ConfigError, match="hard links"):
        FolderLock(hard)
    assert lock.read_text() == NOTES


def test_the_cli_refuses_a_symlinked_lock_in_one_line(done, tmp_path):
    _, out = copy_of(done, tmp_path)
    notes = tmp_path / "notes.txt"
    notes.write_text(NOTES)
    (out / LOCK_FILE).unlink()
    (out / LOCK_FILE).symlink_to(notes)
    args = [sys.executable, "-m", "udetask", "campaign", str(TWOLINK), "--out", str(out),
            "--quiet", "--workers", "1"]
    for item in tiny():
        args += ["--set", item]
    res = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out" in lines[0] and LOCK_FILE in lines[0], res.stderr
    assert notes.read_text() == NOTES


# ----------------------------------------------------------------------------- 2: no link
@pytest.mark.parametrize("name", [".udetask-results", "campaign.yaml", "runs.jsonl",
                                  "runs.rejected.jsonl", "summary.csv", "summary.parquet",
                                  "report.md", "fig_distributions.png"])
def test_a_file_of_the_folder_that_is_a_symlink_is_refused_not_written_through(
        done, tmp_path, name):
    plan, out = copy_of(done, tmp_path)
    foreign = tmp_path / f"foreign-{name}"
    if name == "runs.jsonl":
        shutil.copy(out / name, foreign)         # the rows themselves, elsewhere
    else:
        foreign.write_text(NOTES)
    before = foreign.read_bytes()
    (out / name).unlink(missing_ok=True)
    (out / name).symlink_to(foreign)
    with open(out / "runs.jsonl" if name != "runs.jsonl" else foreign, "a") as f:
        f.write("half a li")                      # a damaged row: rejected rows appended
    before = foreign.read_bytes()
    with pytest.raises(ConfigError) as info:
        campaign.run(plan, out=out, workers=1)
    refused(info, name)
    assert foreign.read_bytes() == before
    assert (out / name).is_symlink()


@pytest.mark.parametrize("kept", [False, True])
def test_the_kept_runs_folder_or_a_kept_run_that_is_a_symlink_is_refused(done, tmp_path, kept):
    """``runs/`` a link to an empty folder (the kept runs would be written there), or a kept
    run a link to a complete run elsewhere (it would be taken for the campaign's)."""
    plan, out = copy_of(done, tmp_path)
    target = kept_folder(out) if kept else out / "runs"
    elsewhere = tmp_path / "elsewhere"
    if kept:
        shutil.copytree(target, elsewhere)
    else:
        elsewhere.mkdir()
    before = sorted((p.name, p.read_bytes()) for p in elsewhere.iterdir())
    shutil.rmtree(target)
    target.symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(ConfigError) as info:
        campaign.run(plan, out=out, workers=1)
    refused(info, target.name)
    assert sorted((p.name, p.read_bytes()) for p in elsewhere.iterdir()) == before


def test_a_stale_fixed_temporary_name_is_never_written_through(done, tmp_path):
    """An older udetask wrote summary.parquet through ``.summary.parquet.tmp``: a symlink
    there then received the summary and became ``summary.parquet``."""
    plan, out = copy_of(done, tmp_path)
    foreign = tmp_path / "foreign.txt"
    foreign.write_text(NOTES)
    (out / ".summary.parquet.tmp").symlink_to(foreign)
    df = campaign.run(plan, out=out, workers=1)
    assert foreign.read_text() == NOTES
    summary = out / "summary.parquet"
    assert not summary.is_symlink() and len(pd.read_parquet(summary)) == len(df)


def test_the_files_written_whole_have_the_permissions_of_a_new_file(done):
    import stat

    _, folder, _ = done
    umask = os.umask(0o022)
    os.umask(umask)
    for name in ("campaign.yaml", "summary.csv", "summary.parquet", "report.md",
                 "fig_distributions.png", ".udetask-results"):
        assert stat.S_IMODE((folder / name).stat().st_mode) == 0o666 & ~umask, name


# ----------------------------------------------------------------------------- 3 and 10: rows
def test_rows_of_a_campaign_under_another_config_are_rejected_and_run_again(done, tmp_path):
    _, a, first = done
    plan = campaign.plan(TWOLINK, tiny(duration=0.3))       # the same campaign: section
    out = tmp_path / "b"
    campaign.run(plan, out=out, workers=1)
    shutil.copy(a / "runs.jsonl", out / "runs.jsonl")      # rows of the 0.2 s campaign
    with pytest.warns(UserWarning, match="2 foreign"):
        df = campaign.run(plan, out=out, workers=1)
    assert df.attrs["ran"] == 2 and list(df["t_end"]) == [0.3, 0.3]
    assert list(first["t_end"]) == [0.2, 0.2]
    reasons = [json.loads(line)["reason"] for line in (out / REJECTED_FILE).read_text()
               .splitlines()]
    assert len(reasons) == 2 and all("another plan" in r for r in reasons), reasons
    assert all(r[PLAN_KEY] == plan.fingerprint() for r in rows_of(out))


def _edit(rows, run, **changes):
    return [{**r, **changes} if r["run"] == run else r for r in rows]


@pytest.mark.parametrize("edit, reason", [
    (lambda r: _edit(r, 0, status="banana"), "status 'banana'"),
    (lambda r: _edit(r, 0, rms_error_x="abc"), "rms_error_x is 'abc'"),
    (lambda r: _edit(r, 0, samples=2.5), "samples is 2.5"),
    (lambda r: _edit(r, 0, extra_col=[1, 2]), "'extra_col' is not one"),
    (lambda r: [{k: v for k, v in x.items() if k != "max_error_z"} for x in r],
     "'max_error_z' is missing"),
    (lambda r: _edit(r, 0, status="diverged"), "its text changed"),    # valid, but edited
    (lambda r: [{k: v for k, v in x.items() if k not in (PLAN_KEY, SHA_KEY)} for x in r],
     "no plan fingerprint"),
])
def test_hand_edited_rows_are_rejected_with_their_reason_and_run_again(
        done, tmp_path, edit, reason):
    plan, out = copy_of(done, tmp_path)
    first = done[2]
    rows = edit(rows_of(out))
    (out / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.warns(UserWarning, match="dropped"):
        df = campaign.run(plan, out=out, workers=1)
    rejected = [json.loads(line) for line in (out / REJECTED_FILE).read_text().splitlines()]
    assert rejected and all(reason in r["reason"] for r in rejected), rejected
    assert df.attrs["ran"] == len(rejected)
    assert list(df["status"]) == list(first["status"])
    disk = pd.read_parquet(out / "summary.parquet")
    assert disk["rms_error_x"].dtype == float and "extra_col" not in disk.columns
    assert set(disk.columns) == set(first.columns)


def test_a_line_that_is_not_utf8_is_kept_byte_for_byte_among_the_rejected(done, tmp_path):
    # (an outside tester: the rejected file held it with replacement characters: lost)
    import base64

    plan, out = copy_of(done, tmp_path)
    damaged = b'{"run": 0, "controller": "ude", "note": "\xff\xfe"}'
    with open(out / "runs.jsonl", "ab") as f:
        f.write(damaged + b"\n")
    with pytest.warns(UserWarning, match="dropped 1 rows"):
        df = campaign.run(plan, out=out, workers=1)
    assert df.attrs["ran"] == 0 and damaged not in (out / "runs.jsonl").read_bytes()
    rejected = json.loads((out / REJECTED_FILE).read_text())
    assert rejected["reason"] == "damaged: not UTF-8 text"
    assert base64.b64decode(rejected["line_base64"]) == damaged


def test_every_row_udetask_writes_passes_its_own_checks(done):
    plan, folder, _ = done
    fingerprint = plan.fingerprint()
    rows = rows_of(folder)
    assert all(check_row(r, plan, fingerprint) == "" for r in rows)
    bare = {k: v for k, v in rows[0].items() if k not in (PLAN_KEY, SHA_KEY)}
    assert json.loads(encode(bare, fingerprint)) == rows[0]     # the line, rebuilt
    invalid = {"run": 0, "controller": "ude", **{k: rows[0][k] for k in rows[0]
                                                 if "." in k or k == "seed"},
               "status": "invalid", "reason": "plant.torque_limit: ...", "run_wall_s": 0.1}
    assert check_row(json.loads(encode(invalid, fingerprint)), plan, fingerprint) == ""
    assert "not one" in check_row(json.loads(encode({**invalid, "t_end": 1.0}, fingerprint)),
                                  plan, fingerprint)


# ----------------------------------------------------------------------------- 4: inputs
def _own_config(tmp_path, source=TWOLINK, reference=None):
    """``source`` with its URDF copied beside it (and ``reference`` parts replaced)."""
    data = yaml.safe_load(source.read_text())
    shutil.copy(CONFIGS / data["robot"]["urdf"], tmp_path / "arm.urdf")
    data["robot"]["urdf"] = "arm.urdf"
    if reference:
        data["reference"].update(reference)
    path = tmp_path / source.name
    path.write_text(yaml.safe_dump(data))
    return path


def _heavier(urdf):
    text = urdf.read_text()
    assert '<mass value="2.0"/>' in text
    urdf.write_text(text.replace('<mass value="2.0"/>', '<mass value="2.6"/>', 1))


def test_a_resume_after_the_urdf_changed_is_refused_naming_it(tmp_path):
    config = _own_config(tmp_path)
    out = tmp_path / "c"
    first = campaign.run(campaign.plan(config, tiny()), out=out, workers=1)
    urdf = tmp_path / "arm.urdf"
    _heavier(urdf)
    plan = campaign.plan(config, tiny())
    with pytest.raises(ConfigError) as info:
        campaign.run(plan, out=out, workers=1)
    refused(info, str(urdf.resolve()))
    assert [(f.label, f.path) for f in plan.inputs] == [("arm.urdf", str(urdf.resolve()))]
    assert "--force" in info.value.detail and "another --out" in info.value.detail
    again = campaign.run(plan, out=out, workers=1, force=True)    # started over, on the new arm
    assert again.attrs["ran"] == 2
    assert not again["rms_error_x"].equals(first["rms_error_x"])


def test_a_resume_after_a_data_reference_changed_is_refused_naming_it(tmp_path):
    import numpy as np

    t = np.linspace(0.0, 1.0, 101)
    frame = pd.DataFrame({"t": t, "x": 0.2 * np.sin(np.pi * t), "z": 0.2 * np.cos(np.pi * t)})
    csv = tmp_path / "desired.csv"
    frame.to_csv(csv, index=False, float_format="%.17g")
    config = _own_config(tmp_path, reference={"desired": {"file": "desired.csv",
                                                          "columns": ["x", "z"]}})
    out = tmp_path / "c"
    plan = campaign.plan(config, tiny())
    Store(out, plan).close()                        # the folder of this campaign
    Store(out, campaign.plan(config, tiny())).close()      # the same files: it resumes
    frame.assign(x=frame["x"] + 1e-4).to_csv(csv, index=False, float_format="%.17g")
    with pytest.raises(ConfigError) as info:
        Store(out, campaign.plan(config, tiny()))
    refused(info, str(csv.resolve()))
    assert {f.path for f in plan.inputs} == {str(csv.resolve()),
                                             str((tmp_path / "arm.urdf").resolve())}


def test_a_grid_of_urdfs_records_each(tmp_path):
    config = _own_config(tmp_path)
    shutil.copy(tmp_path / "arm.urdf", tmp_path / "other.urdf")
    overrides = [*tiny()[:-1], "campaign={runs: 1, controllers: [ude], vary: "
                 "{robot.urdf: {choice: [arm.urdf, other.urdf]}}}"]
    plan = campaign.plan(config, overrides)
    _heavier(tmp_path / "other.urdf")                 # the file of the choice's second value
    assert campaign.plan(config, overrides).fingerprint() != plan.fingerprint()
    assert [f.label for f in plan.inputs] == ["arm.urdf", "other.urdf"]


def test_the_bundled_arm_is_an_input_and_a_moved_folder_is_the_same_campaign(tmp_path):
    from udetask.campaign.planning import input_files
    from udetask.config import CampaignConfig, read_yaml

    bundled = input_files(read_yaml(CONFIGS / "ur5.yaml"), CONFIGS, CampaignConfig())
    assert [f.label for f in bundled] == ["example-robot-data:ur_description/urdf/ur5_robot.urdf"]
    assert Path(bundled[0].path).is_file() and len(bundled[0].sha256) == 64
    here = tmp_path / "here"
    here.mkdir()
    config = _own_config(here)
    Store(here / "c", campaign.plan(config, tiny())).close()
    there = tmp_path / "there"
    shutil.move(here, there)                      # the config, its URDF and the folder
    moved = campaign.plan(there / config.name, tiny())
    Store(there / "c", moved).close()             # not refused: the same files
    assert moved.inputs[0].path == str((there / "arm.urdf").resolve())


def test_a_tune_whose_urdf_changed_is_refused_naming_it_and_is_another_study(tmp_path):
    from test_tune import short

    from udetask import tune
    from udetask.tune.folder import prepare

    config = _own_config(tmp_path, CONFIGS / "twolink-tune.yaml")
    out = tmp_path / "t"
    before = tune.plan(config, short())
    prepare(out, before)
    prepare(out, tune.plan(config, short()))          # the same tune: it goes on
    _heavier(tmp_path / "arm.urdf")
    after = tune.plan(config, short())
    assert after.study_name() != before.study_name()
    with pytest.raises(ConfigError) as info:
        prepare(out, after)
    refused(info, str((tmp_path / "arm.urdf").resolve()))


def test_a_tune_folder_entry_that_is_a_symlink_is_refused(tmp_path):
    from test_tune import short

    from udetask import tune
    from udetask.tune.folder import prepare

    plan = tune.plan(CONFIGS / "twolink-tune.yaml", short())
    out = tmp_path / "t"
    prepare(out, plan)
    notes = tmp_path / "notes.txt"
    notes.write_text(NOTES)
    (out / "study.db").symlink_to(notes)
    with pytest.raises(ConfigError) as info:
        prepare(out, plan)
    refused(info, "study.db")
    assert notes.read_text() == NOTES


# ----------------------------------------------------------------------------- 11: kept runs
def test_a_kept_run_that_is_incomplete_or_not_its_row_is_written_again(done, tmp_path):
    plan, out = copy_of(done, tmp_path)
    kept = kept_folder(out)
    metrics = json.loads((kept / "metrics.json").read_text())
    (kept / "timeseries.csv").unlink()
    (kept / "metrics.json").write_text('{"status": "ok"}')
    campaign.run(plan, out=out, workers=1)
    assert json.loads((kept / "metrics.json").read_text())["samples"] == metrics["samples"]
    assert (kept / "timeseries.csv").is_file()
    wrong = {**metrics, "status": "diverged" if metrics["status"] != "diverged" else "ok"}
    (kept / "metrics.json").write_text(json.dumps(wrong))          # complete, not its row
    campaign.run(plan, out=out, workers=1)
    assert json.loads((kept / "metrics.json").read_text())["status"] == metrics["status"]
    with open(kept / "timeseries.csv", "r+") as f:                 # cut short
        f.truncate(f.seek(0, 2) // 2)
    campaign.run(plan, out=out, workers=1)
    lines = (kept / "timeseries.csv").read_text().splitlines()
    assert len(lines) == metrics["samples"] + 1


def test_a_kept_run_from_another_config_or_with_edited_metrics_is_written_again(
        done, tmp_path):
    # (an outside tester: a kept folder copied from a campaign with other gains, or with
    # t_end edited in its metrics.json, was taken as it was: only status and length counted)
    plan, out = copy_of(done, tmp_path)
    kept = kept_folder(out)
    metrics = json.loads((kept / "metrics.json").read_text())
    config = (kept / "config.yaml").read_text()
    mtime = (kept / "metrics.json").stat().st_mtime_ns
    campaign.run(plan, out=out, workers=1)      # the whole, right folder: taken as it is
    assert (kept / "metrics.json").stat().st_mtime_ns == mtime
    (kept / "metrics.json").write_text(json.dumps({**metrics, "t_end": metrics["t_end"] / 2}))
    campaign.run(plan, out=out, workers=1)
    again = json.loads((kept / "metrics.json").read_text())
    assert again["t_end"] == metrics["t_end"] and again["max_error"] == metrics["max_error"]
    assert "  c2: " in config
    other = config.replace("  c2: ", "  c2: 1", 1)       # another gain, the same metrics
    (kept / "config.yaml").write_text(other)
    campaign.run(plan, out=out, workers=1)
    assert (kept / "config.yaml").read_text() == config


def test_a_kept_run_holding_a_user_file_is_refused_and_kept(done, tmp_path):
    plan, out = copy_of(done, tmp_path)
    kept = kept_folder(out)
    (kept / "timeseries.csv").unlink()
    (kept / "notes.txt").write_text(NOTES)
    with pytest.raises(ConfigError) as info:
        campaign.run(plan, out=out, workers=1)
    refused(info, "notes.txt")
    assert (kept / "notes.txt").read_text() == NOTES and (kept / "metrics.json").is_file()


# ----------------------------------------------------------------------------- 7: --force
@pytest.mark.parametrize("where", ["notes.txt", "my_plots/a.txt", "runs/notes.txt",
                                   "runs/00000-ude/notes.txt"])
def test_force_refuses_a_folder_holding_a_user_file_and_deletes_nothing(done, tmp_path, where):
    _, out = copy_of(done, tmp_path)
    (out / where).parent.mkdir(parents=True, exist_ok=True)
    (out / where).write_text(NOTES)
    entries = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    other = campaign.plan(TWOLINK, small(**{**TINY, "duration": 0.3}))
    with pytest.raises(ConfigError) as info:
        campaign.run(other, out=out, workers=1, force=True)
    refused(info, where.split("/")[0] if where.startswith("my_plots") else where)
    assert "which udetask did not write" in info.value.detail
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == entries
    assert (out / where).read_text() == NOTES


def test_force_starts_over_a_folder_holding_only_what_udetask_wrote(done, tmp_path):
    _, out = copy_of(done, tmp_path)
    (out / ".report.md-abcd1234.tmp").write_text("left by a crash")   # write_atomic's
    other = campaign.plan(TWOLINK, small(**{**TINY, "duration": 0.3}))
    df = campaign.run(other, out=out, workers=1, force=True)
    assert df.attrs["ran"] == 2 and not (out / ".report.md-abcd1234.tmp").exists()


@pytest.mark.parametrize("damage", ["deleted", "truncated"])
def test_a_lost_or_damaged_plan_file_is_rewritten_when_the_rows_say_whose_they_are(
        done, tmp_path, damage):
    # (an outside tester: a deleted campaign.yaml read "already exists; pass --force", a
    # truncated one "another campaign", and --force threw every finished row away)
    plan, out = copy_of(done, tmp_path)
    rows = rows_of(out)
    plan_file = out / "campaign.yaml"
    if damage == "deleted":
        plan_file.unlink()
    else:
        with open(plan_file, "r+") as f:
            f.truncate(100)
    df = campaign.run(plan, out=out, workers=1)
    assert df.attrs["complete"] and df.attrs["ran"] == 0        # nothing computed again
    assert rows_of(out) == rows and "fingerprint" in plan_file.read_text()


def test_a_lost_plan_file_beside_rows_of_another_campaign_is_refused_naming_it(done, tmp_path):
    _, out = copy_of(done, tmp_path)
    (out / "campaign.yaml").unlink()
    other = campaign.plan(TWOLINK, small(**{**TINY, "duration": 0.3}))
    with pytest.raises(ConfigError) as info:
        campaign.run(other, out=out, workers=1)
    assert "campaign.yaml' is missing or damaged and no row" in info.value.detail
    assert len(rows_of(out)) == 2


def test_a_campaign_goes_on_with_more_runs_or_another_keep_taking_its_rows(done, tmp_path):
    # (an outside tester: --runs 5 on a finished 4-run folder, or another campaign.keep, was
    # "another campaign", and only --force, discarding every row, went on; sample i depends
    # on the seed and i alone, and each row's values are checked when read)
    _, out = copy_of(done, tmp_path)
    rows = rows_of(out)
    longer = campaign.plan(TWOLINK, small(**{**TINY, "runs": 3}))
    df = campaign.run(longer, out=out, workers=1)
    assert df.attrs["complete"] and df.attrs["ran"] == 1 and len(df) == 3
    again = rows_of(out)
    assert {r[PLAN_KEY] for r in again} == {longer.fingerprint()}      # stamped again
    strip = ("run_wall_s", PLAN_KEY, SHA_KEY)
    assert [{k: v for k, v in r.items() if k not in strip} for r in again[:2]] == \
        [{k: v for k, v in r.items() if k not in strip} for r in rows]
    assert all(not check_row(r, longer) for r in again)
    other_keep = campaign.plan(TWOLINK, [*small(**{**TINY, "runs": 3}), "campaign.keep.worst=0"])
    assert other_keep.fingerprint() != longer.fingerprint()
    df = campaign.run(other_keep, out=out, workers=1)
    assert df.attrs["complete"] and df.attrs["ran"] == 0 and len(df) == 3
