"""Bad input: one stderr line naming the field and the fix, exit code 2, no traceback, and
nothing written.  Each case is a broken copy of configs/twolink.yaml (or a broken file)."""

from __future__ import annotations

import copy

import pytest
import yaml
from click.testing import CliRunner
from conftest import CONFIGS

from udetask.cli import main

BASE = yaml.safe_load((CONFIGS / "twolink.yaml").read_text())
BASE["robot"]["urdf"] = str((CONFIGS / BASE["robot"]["urdf"]).resolve())


def _set(data, dotted, value):
    *path, last = dotted.split(".")
    node = data
    for p in path:
        node = node.setdefault(p, {})
    if value is _DELETE:
        node.pop(last)
    else:
        node[last] = value


_DELETE = object()

# (id, edits {dotted: value}, text that must appear in the message)
CASES = [
    ("unknown-top-key", {"simulaton": {"dt": 0.001}}, "did you mean 'simulation'"),
    ("unknown-nested-key", {"simulation.dtt": 0.001}, "did you mean 'dt'"),
    ("unknown-union-key", {"plant.uncertainty.inertiaa": 0.9}, "did you mean 'inertia'"),
    ("unknown-union-key-inertial", {"plant.uncertainty": {"type": "inertial",
                                                          "mass_scal": 0.9}}, "mass_scale"),
    ("unknown-controller-param", {"controller.c3": 1.0}, "controller.c3"),
    ("wrong-type", {"simulation.dt": "fast"}, "simulation.dt"),
    ("non-finite", {"simulation.duration": float("inf")}, "simulation.duration"),
    ("non-finite-gain", {"controller.c1": float("nan")}, "controller.c1"),
    ("torque-limit-length", {"plant.torque_limit": [15, 5, 5]}, "plant.torque_limit"),
    ("seed-length", {"initial.seed": [0, 1, 2]}, "initial.seed"),
    ("position-length", {"initial.position": [0.2, 0.2, 0.1]}, "initial.position"),
    ("desired-length", {"reference.desired": ["0", "0", "0"]}, "reference.desired"),
    ("lower-length", {"reference.lower": ["0.2"]}, "reference.lower"),
    ("filter-length", {"controller.T": [0.01, 0.01, 0.01]}, "controller.T"),
    ("disturbance-length", {"plant.disturbance": ["sin(t)"]}, "plant.disturbance"),
    ("negative-step", {"simulation.dt": -0.001}, "simulation.dt"),
    ("zero-duration", {"simulation.duration": 0}, "simulation.duration"),
    ("log-not-multiple", {"simulation.log_interval": 0.0015}, "log_interval"),
    ("log-longer-than-run", {"simulation.log_interval": 30.0},
     "simulation.log_interval (30 s) is longer than simulation.duration (20 s)"),
    ("log-far-longer-than-run", {"simulation.log_interval": 1e300}, "simulation.log_interval"),
    ("unknown-controller", {"controller": {"name": "udee"}}, "did you mean 'ude'"),
    ("unknown-robot-name", {"robot": {"name": "pandaa"}}, "did you mean 'panda'"),
    ("missing-urdf", {"robot.urdf": "/nonexistent/arm.urdf"}, "robot.urdf"),
    ("missing-frame", {"robot.end_effector": "tipp"}, "robot.end_effector"),
    ("unknown-locked-joint", {"robot.locked_joints": {"elbow": 0.0}}, "robot.locked_joints"),
    ("unparsable-expression", {"reference.desired": ["0.2*sin(pi*t", "0"]},
     "reference.desired[0]"),
    ("unknown-name", {"reference.desired": ["0.2*sin(omega*t)", "0"]}, "'omega'"),
    ("unknown-function", {"reference.lower": ["foo(t)", "0.2"]}, "'foo'"),
    ("not-finite-on-span", {"reference.upper": ["0.24 + log(t)", "0.21"]}, "infinite there"),
    ("initial-outside-box", {"initial.position": [0.3, 0.205]}, "initial.position[0]"),
    ("desired-outside-box", {"reference.desired": ["0.3*sin(pi*t)", "0.2*cos(pi*t)"]},
     "reference.desired[0]"),
    ("bound-not-positive", {"reference.lower": ["0.01 - 0.03*sin(pi*t)", "0.21"]},
     "reference.lower[0]"),
    ("singular-start", {"initial": {"q": [0.3, 0.0]}}, "singular"),
    ("start-beyond-velocity-limit", {"initial.velocity": [120.0, 0.0]},
     "initial.velocity: the start moves joint 'joint1' at 120 rad/s, beyond its URDF velocity "
     "limit 100 rad/s"),
    ("start-beyond-max-velocity", {"initial.velocity": [0.0, 20.0], "simulation.max_velocity": 10},
     "beyond simulation.max_velocity (divergence) 10 rad/s"),
    ("negative-gain", {"controller.c1": -5}, "controller.c1"),
    ("zero-filter", {"controller.T": 0}, "controller.T"),
    ("two-robot-sources", {"robot.name": "panda"}, "exactly one of robot.urdf"),
    ("two-starts", {"initial.q": [0.0, 2.0]}, "exactly one of initial.position"),
    ("bad-literal", {"controller.ude_input": "both"}, "controller.ude_input"),
    ("negative-posture", {"task.posture": {"stiffness": -1}}, "task.posture.stiffness"),
    ("negative-mass-scale", {"plant.uncertainty": {"type": "inertial", "mass_scale": -0.9}},
     "mass_scale"),
    ("missing-section", {"reference": _DELETE}, "reference"),
    ("bad-axis", {"task.axes": ["x", "w"]}, "task.axes"),
    ("reference-controller-typo", {"compare.reference_controller": "udee"},
     "compare.reference_controller: 'udee' is not one of compare.controllers"),
    ("reference-controller-not-compared", {"compare.controllers": ["adaptive_nn", "idcsmc"]},
     "compare.reference_controller: 'ude'"),
    ("compare-duplicate", {"compare.controllers": ["ude", "idcsmc", "ude"]},
     "compare.controllers[2]: 'ude' is listed twice"),
]


def _check(result, needle: str) -> None:
    assert result.exit_code == 2, (result.exit_code, result.output, result.stderr)
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in result.output + result.stderr
    assert needle in err, err


@pytest.mark.parametrize("case,edits,needle", CASES, ids=[c[0] for c in CASES])
def test_broken_config(tmp_path, case, edits, needle):
    data = copy.deepcopy(BASE)
    for dotted, value in edits.items():
        _set(data, dotted, value)
    if case == "two-starts":
        data["initial"].pop("seed", None)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(data))
    runner = CliRunner()
    out = tmp_path / "out"
    _check(runner.invoke(main, ["run", str(path), "--out", str(out), "--quiet"]), needle)
    assert not out.exists() and not list(tmp_path.glob(".out.partial-*"))
    _check(runner.invoke(main, ["validate", str(path)]), needle)


def test_malformed_yaml_names_line_and_column(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("robot:\n  urdf: [unclosed\ntask: {axes: [x]}\n")
    _check(CliRunner().invoke(main, ["validate", str(path)]), "line 3")


def _broken_urdf(tmp_path, text):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(text)
    data = copy.deepcopy(BASE)
    data["robot"]["urdf"] = str(urdf)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_malformed_urdf_names_the_line(tmp_path):
    text = (CONFIGS.parent / "robots" / "twolink.urdf").read_text().replace("</link>", "</lnk>", 1)
    _check(CliRunner().invoke(main, ["validate", str(_broken_urdf(tmp_path, text))]), "line")


def test_urdf_joint_naming_a_missing_link(tmp_path, monkeypatch):
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path / "cache"))
    text = (CONFIGS.parent / "robots" / "twolink.urdf").read_text().replace(
        '<child link="link2"/>', '<child link="link9"/>')
    _check(CliRunner().invoke(main, ["validate", str(_broken_urdf(tmp_path, text))]), "link9")


def test_not_a_mapping(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- a\n- b\n")
    _check(CliRunner().invoke(main, ["validate", str(path)]), "mapping")


def test_missing_config_file(tmp_path):
    _check(CliRunner().invoke(main, ["run", str(tmp_path / "nope.yaml")]), "not found")


def test_bad_set_syntax():
    _check(CliRunner().invoke(main, ["validate", str(CONFIGS / "twolink.yaml"), "--set",
                                     "simulation.dt"]), "--set")


RUN = ["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=0.05", "--quiet"]


@pytest.mark.parametrize("force", [False, True])
def test_a_folder_of_the_users_files_is_never_replaced(tmp_path, force):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    res = CliRunner().invoke(main, [*RUN, "--out", str(out), *(["--force"] if force else [])])
    _check(res, "--out")
    assert (out / "keep.txt").read_text() == "mine" and sorted(p.name for p in out.iterdir()) \
        == ["keep.txt"]


@pytest.mark.parametrize("where", [".", "", "..", "~", "/", "a-file", "a-file/sub"])
def test_hazardous_out_folders_are_refused_before_simulating(tmp_path, monkeypatch, where):
    work = tmp_path / "work"
    work.mkdir()
    (work / "mine.txt").write_text("mine")
    (work / "a-file").write_text("not a folder")
    monkeypatch.chdir(work)
    res = CliRunner().invoke(main, [*RUN, "--out", where, "--force"])
    _check(res, "--out" if where not in ("a-file/sub",) else "")
    assert (work / "mine.txt").read_text() == "mine"
    assert (work / "a-file").read_text() == "not a folder"
    assert sorted(p.name for p in work.iterdir()) == ["a-file", "mine.txt"]


def test_force_replaces_a_udetask_results_folder(tmp_path):
    out = tmp_path / "out"
    first = CliRunner().invoke(main, [*RUN, "--out", str(out)])
    assert first.exit_code == 0 and (out / ".udetask-results").is_file()
    _check(CliRunner().invoke(main, [*RUN, "--out", str(out)]), "--force")
    again = CliRunner().invoke(main, [*RUN, "--out", str(out), "--force"])
    assert again.exit_code == 0, again.stderr
    assert (out / "metrics.json").is_file() and not list(tmp_path.glob(".out.partial-*"))


@pytest.mark.parametrize("added", ["notes.txt", "plots/", "plots/mine.png", "link@"])
def test_force_deletes_nothing_udetask_did_not_write(tmp_path, added):
    # a file, a folder, a file in a folder or a link the user put into a results folder:
    # --force refuses naming it and deletes nothing (the marker lists what udetask wrote)
    out = tmp_path / "out"
    assert CliRunner().invoke(main, [*RUN, "--out", str(out)]).exit_code == 0
    written = (out / ".udetask-results").read_text().splitlines()
    assert [w.split("\t")[0] for w in written[1:]] == ["config.yaml", "metrics.json",
                                                      "timeseries.csv"]
    path = out / added.rstrip("/@")
    if added.endswith("/"):
        path.mkdir()
    elif added.endswith("@"):
        path.symlink_to(tmp_path)
    else:
        path.parent.mkdir(exist_ok=True)
        path.write_text("mine")
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    res = CliRunner().invoke(main, [*RUN, "--out", str(out), "--force"])
    _check(res, "which udetask did not write")
    named = {"notes.txt": "notes.txt", "plots/": "plots", "plots/mine.png": "plots",
             "link@": "link"}[added]
    assert f"holds {named!r}" in res.stderr
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before


def test_force_deletes_no_file_the_user_rewrote(tmp_path):
    # (an outside review: the marker named the files only, so a config.yaml the user had
    # rewritten was deleted) each file is listed with its size and modification time
    out = tmp_path / "out"
    assert CliRunner().invoke(main, [*RUN, "--out", str(out)]).exit_code == 0
    (out / "config.yaml").write_text("my own notes\n")
    _check(CliRunner().invoke(main, [*RUN, "--out", str(out), "--force"]),
           "holds 'config.yaml', which was changed since udetask wrote it")
    assert (out / "config.yaml").read_text() == "my own notes\n"


def test_force_refuses_a_folder_whose_marker_does_not_list_its_files(tmp_path):
    out = tmp_path / "out"
    assert CliRunner().invoke(main, [*RUN, "--out", str(out)]).exit_code == 0
    (out / ".udetask-results").write_text("written by udetask; --force may replace this folder\n")
    _check(CliRunner().invoke(main, [*RUN, "--out", str(out), "--force"]),
           "did not record its files")
    assert (out / "metrics.json").is_file()


def test_a_partial_folder_of_a_killed_run_is_cleared(tmp_path):
    stale = tmp_path / ".out.partial-999999999-abcd"
    stale.mkdir()
    (stale / ".udetask-results").write_text("x")
    res = CliRunner().invoke(main, [*RUN, "--out", str(tmp_path / "out")])
    assert res.exit_code == 0 and not stale.exists()


def test_debug_shows_the_traceback(tmp_path):
    from udetask.errors import ConfigError

    quiet = CliRunner().invoke(main, ["validate", str(tmp_path / "nope.yaml")])
    assert quiet.exit_code == 2 and isinstance(quiet.exception, SystemExit)
    res = CliRunner().invoke(main, ["validate", str(tmp_path / "nope.yaml"), "--debug"])
    # with --debug the error itself propagates (its traceback is shown), not a SystemExit
    assert isinstance(res.exception, ConfigError), res.exception
    assert "nope.yaml" in str(res.exception)


def test_valid_configs_validate():
    for name in ("twolink", "panda", "ur5", "z1"):
        res = CliRunner().invoke(main, ["validate", str(CONFIGS / f"{name}.yaml")])
        assert res.exit_code == 0, res.stderr


def test_a_failed_run_prints_its_summary_and_exits_1(tmp_path):
    """A run that stops before the MAX window (t > 2 s) still gets a table, no traceback."""
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--out",
                                    str(tmp_path / "lit"), "--set",
                                    "controller.ude_input=commanded"])
    assert res.exit_code == 1, res.output + res.stderr
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert "constraint_violated" in res.output and "Traceback" not in res.output + res.stderr


def test_a_symbolic_link_is_never_replaced(tmp_path):
    real = tmp_path / "real"
    first = CliRunner().invoke(main, [*RUN, "--out", str(real)])
    assert first.exit_code == 0
    link = tmp_path / "link"
    link.symlink_to(real)
    res = CliRunner().invoke(main, [*RUN, "--out", str(link), "--force"])
    _check(res, "symbolic link")
    assert (real / "metrics.json").is_file() and link.is_symlink()


def _adaptive_nn_beyond_rk4(dt: float) -> str:
    """An adaptive NN gain K2 whose closed-loop mode (λ ≈ -K2 at the start, the D̂ estimate
    of the second step) is twice as fast as RK4 is stable for at ``dt``: h |λ| <= 2.785."""
    from udetask.sim.stability import max_stable_step

    return f"compare.params.adaptive_nn.K2={2 * max_stable_step(-1.0) / dt:g}"


def test_validate_judges_the_run_and_warns_about_the_other_compared_controllers(tmp_path):
    """Only adaptive_nn (a controller of compare, not of run) needs a smaller dt: `validate`
    exits 0, as `run` starts, with one warning line naming compare; `validate --compare`
    refuses it, as `compare` does."""
    cfg = str(CONFIGS / "twolink.yaml")
    over = ["--set", _adaptive_nn_beyond_rk4(BASE["simulation"]["dt"])]
    runner = CliRunner()
    res = runner.invoke(main, ["validate", cfg, *over])
    assert res.exit_code == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and warnings[0].startswith(
        "warning: compare: adaptive_nn: simulation.dt: "), res.stderr
    assert ": ok (" in res.output and "1 with a warning" in res.output
    _check(runner.invoke(main, ["validate", cfg, "--compare", *over]),
           "error: compare: adaptive_nn: simulation.dt: ")
    from udetask.loading import load_config
    from udetask.spec import resolve

    resolve(load_config(cfg, over[1:]))     # what `run` checks before it simulates: passes
    _check(runner.invoke(main, ["compare", cfg, "--out", str(tmp_path / "cmp"), "--quiet",
                                *over]), "simulation.dt")
    assert not (tmp_path / "cmp").exists()


def test_validate_refuses_what_run_refuses_with_or_without_compare():
    """A problem of the run's own controller is an error either way."""
    cfg = str(CONFIGS / "twolink.yaml")
    over = ["--set", _adaptive_nn_beyond_rk4(BASE["simulation"]["dt"]).replace(
        "compare.params.adaptive_nn.K2", "controller.c2")]
    for extra in ([], ["--compare"]):
        _check(CliRunner().invoke(main, ["validate", cfg, *extra, *over]),
               "error: simulation.dt: ")


def test_validate_compare_passes_a_config_every_controller_can_run():
    res = CliRunner().invoke(main, ["validate", str(CONFIGS / "twolink.yaml"), "--compare"])
    assert res.exit_code == 0 and not res.stderr, res.stderr
    assert "compare: adaptive_nn, idcsmc)" in res.output


def test_an_html_page_inside_the_results_folder_is_refused(tmp_path):
    # (an outside review: the page was a file the folder's marker did not list, so a later
    # --force called udetask's own page foreign) refused before anything runs, for run and view
    out = tmp_path / "out"
    _check(CliRunner().invoke(main, [*RUN, "--out", str(out), "--html", str(out / "p.html")]),
           "--html: ")
    assert not out.exists()
    assert CliRunner().invoke(main, [*RUN, "--out", str(out)]).exit_code == 0
    _check(CliRunner().invoke(main, ["view", str(out), "--html", str(out / "v.html")]),
           "is inside the results folder")
    assert not (out / "v.html").exists()
