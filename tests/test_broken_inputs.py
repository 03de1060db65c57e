"""A battery of damaged and foreign inputs beyond the config schema (tests/test_validation.py
has the configs): URDFs Pinocchio would accept but that are no fixed-base arm of physical
bodies, damaged YAML, damaged results folders, bad flags.  Each: exit code 2, one stderr line
naming the field or file, no traceback, nothing written or deleted."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from conftest import CONFIGS, ROOT

from udetask.cli import main
from udetask.errors import RobotError

URDF = (ROOT / "robots" / "twolink.urdf").read_text()
BASE = yaml.safe_load((CONFIGS / "twolink.yaml").read_text())


def _check(result, needle, tmp_path, before):
    assert result.exit_code == 2, (result.exit_code, result.output, result.stderr)
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in result.output + result.stderr
    assert needle in err, err
    for internal in ("constrained-float", ".partial-", "base_dir", "_Refused"):
        assert internal not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "something was written"


def _run_with_urdf(tmp_path, text, **sections):
    (tmp_path / "arm.urdf").write_text(text)
    cfg = dict(BASE, robot={"urdf": str(tmp_path / "arm.urdf"), "end_effector": "tip"},
               **sections)
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    before = sorted(p.name for p in tmp_path.iterdir())
    res = CliRunner().invoke(main, ["run", str(tmp_path / "cfg.yaml"), "--out",
                                    str(tmp_path / "out"), "--quiet"])
    return res, before


URDF_CASES = [
    ("negative-mass", ('<mass value="2.0"/>', '<mass value="-2.0"/>'), "mass -2"),
    ("zero-mass-with-inertia", ('<mass value="2.0"/>', '<mass value="0"/>'), "not positive"),
    ("inertia-not-psd", ('iyy="0.06125" iyz="0" izz="0.06125"', 'iyy="-0.06125" iyz="0" '
                         'izz="0.06125"'), "not positive (semi)definite"),
    ("triangle-inequality", ('ixx="0.0001" ixy="0" ixz="0" iyy="0.06125" iyz="0" '
                             'izz="0.06125"', 'ixx="1.0" ixy="0" ixz="0" iyy="0.06125" iyz="0" '
                             'izz="0.06125"'), "triangle inequality"),
    ("nan-origin", ('<origin xyz="0.175 0 0" rpy="0 0 0"/>',
                    '<origin xyz="nan 0 0" rpy="0 0 0"/>'), "not finite"),
    ("inf-joint-origin", ('<origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>',
                          '<origin xyz="inf 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>'),
     "not finite"),
    ("floating-joint", ('<joint name="joint1" type="continuous">',
                        '<joint name="joint1" type="floating">'), "floating"),
    ("planar-joint", ('<joint name="joint1" type="continuous">',
                      '<joint name="joint1" type="planar">'), "planar"),
    ("limit-without-effort", ('<limit effort="15.0" velocity="100.0"/>',
                              '<limit velocity="100.0"/>'), "no effort"),
    ("zero-axis", ('<axis xyz="0 -1 0"/>', '<axis xyz="0 0 0"/>'), "zero vector"),
    ("origin-not-three-numbers", ('<origin xyz="0.175 0 0" rpy="0 0 0"/>',
                                  '<origin xyz="0.175 0" rpy="0 0 0"/>'), "not 3 numbers"),
    ("mass-not-a-number", ('<mass value="2.0"/>', '<mass value="heavy"/>'), "mass"),
    # a joint that carries no mass: M is singular everywhere (was a LinAlgError traceback)
    ("massless-last-link", ('<mass value="0.85"/>\n      <inertia ixx="0.0001" ixy="0" ixz="0" '
                            'iyy="0.02042" iyz="0" izz="0.02042"/>',
                            '<mass value="0"/>\n      <inertia ixx="0" ixy="0" ixz="0" iyy="0" '
                            'iyz="0" izz="0"/>'), "joint 'joint2' moves no mass"),
    # <mimic>: Pinocchio reads the joints as independent; udetask would ignore the coupling
    ("mimic-joint", ('<axis xyz="0 -1 0"/>\n    <limit effort="5.0" velocity="100.0"/>',
                     '<axis xyz="0 -1 0"/>\n    <limit effort="5.0" velocity="100.0"/>\n'
                     '    <mimic joint="joint1" multiplier="0.5" offset="0.1"/>'),
     "joint 'joint2' of arm.urdf mimics 'joint1'"),
    ("mimic-of-no-joint", ('<axis xyz="0 -1 0"/>\n    <limit effort="5.0" velocity="100.0"/>',
                           '<axis xyz="0 -1 0"/>\n    <limit effort="5.0" velocity="100.0"/>\n'
                           '    <mimic joint="nope"/>'), "mimics 'nope', which is not a joint"),
]


@pytest.mark.parametrize("case,edit,needle", URDF_CASES, ids=[c[0] for c in URDF_CASES])
def test_unphysical_urdf(tmp_path, case, edit, needle):
    old, new = edit
    assert old in URDF, case
    res, before = _run_with_urdf(tmp_path, URDF.replace(old, new, 1))
    _check(res, needle, tmp_path, before)
    assert "robot.urdf" in res.stderr or "robot.locked_joints" in res.stderr


def test_a_link_whose_mass_lies_on_its_joint_axis_is_refused_at_the_start(tmp_path):
    # M_22 = 0 at every configuration (a point mass on joint2's axis, no inertia): the
    # massless-joint check passes (there is mass), the start check refuses it
    text = URDF.replace('<origin xyz="0.155 0 0" rpy="0 0 0"/>\n      <mass value="0.85"/>\n'
                        '      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.02042" iyz="0" '
                        'izz="0.02042"/>', '<origin xyz="0 0 0" rpy="0 0 0"/>\n      <mass '
                        'value="0.85"/>\n      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" '
                        'izz="0"/>', 1)
    assert text != URDF
    res, before = _run_with_urdf(tmp_path, text)
    _check(res, "joint-space inertia M is singular at the start", tmp_path, before)
    assert res.stderr.startswith("error: initial:")


def test_two_coaxial_joints_are_refused_at_the_start(tmp_path):
    # (an outside review: joint2 on joint1's axis with a massless link between: M singular,
    # yet its Cholesky factorisation succeeded on rounding, and validate ended in a traceback)
    text = URDF.replace('<origin xyz="0.35 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>',
                        '<origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>', 1)
    text = text.replace('<mass value="2.0"/>\n      <inertia ixx="0.0001" ixy="0" ixz="0" '
                        'iyy="0.06125" iyz="0" izz="0.06125"/>', '<mass value="0"/>\n      '
                        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>', 1)
    assert text.count('mass value="0"') == 1 and '<origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis' \
        in text
    res, before = _run_with_urdf(tmp_path, text, initial={"q": [0.3, 0.2]})
    _check(res, "error: initial: the start is at a singular", tmp_path, before)   # (J too)
    from udetask.robot.model import Robot

    arm = Robot.from_urdf(tmp_path / "arm.urdf", "tip", ["x"], load_visuals=False)
    assert not arm.inertia_is_positive(arm.configuration([0.3, 0.2]))    # M: by its spectrum


@pytest.mark.parametrize("mimic,locked,ok", [
    ('<mimic joint="finger"/>', {"joint2": 0.2, "finger": 0.5}, "mimics itself"),
    ('<mimic joint="joint2" multiplier="2" offset="0.1"/>', {"joint2": 0.2, "finger": 0.5},
     ""),
])
def test_mimic_edge_cases(tmp_path, mimic, locked, ok):
    finger = ('  <joint name="finger" type="prismatic">\n    <parent link="link2"/>\n'
              '    <child link="pad"/>\n    <axis xyz="0 0 1"/>\n'
              '    <limit effort="5.0" velocity="1.0" lower="-1" upper="1"/>\n'
              f'    {mimic}\n  </joint>\n'
              '  <link name="pad">\n    <inertial>\n      <mass value="0.1"/>\n'
              '      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>'
              '\n    </inertial>\n  </link>\n</robot>')
    (tmp_path / "arm.urdf").write_text(URDF.replace("</robot>", finger, 1))
    from udetask.robot.model import Robot

    def robot():
        return Robot.from_urdf(tmp_path / "arm.urdf", "tip", ["x"], load_visuals=False,
                               locked_joints=locked)

    if ok:
        with pytest.raises(RobotError, match=ok):
            robot()
    else:
        assert robot().n == 1


def test_a_mimic_on_a_fixed_joint_and_a_continuous_follower_modulo_two_pi(tmp_path):
    # a fixed joint's <mimic> moves nothing (ignored); a continuous follower locked 2π away
    # from its coupled angle keeps the coupling
    text = URDF.replace('<joint name="tip_joint" type="fixed">',
                        '<joint name="tip_joint" type="fixed">\n    <mimic joint="joint1"/>', 1)
    text = text.replace('<axis xyz="0 -1 0"/>\n    <limit effort="5.0" velocity="100.0"/>',
                        '<axis xyz="0 -1 0"/>\n    <limit effort="5.0" velocity="100.0"/>\n'
                        '    <mimic joint="joint1" multiplier="1" offset="0.1"/>', 1)
    (tmp_path / "arm.urdf").write_text(text)
    import math

    from udetask.robot.model import Robot
    with pytest.raises(RobotError):     # joint2 mimics joint1, which moves: refused
        Robot.from_urdf(tmp_path / "arm.urdf", "tip", ["x"], load_visuals=False)
    text = text.replace('<joint name="joint1" type="continuous">',
                        '<joint name="joint0" type="continuous">\n    <parent link="base_link"/>'
                        '\n    <child link="link0"/>\n    <axis xyz="0 0 1"/>\n'
                        '    <limit effort="5.0" velocity="100.0"/>\n  </joint>\n'
                        '  <link name="link0">\n    <inertial>\n      <mass value="1"/>\n'
                        '      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" '
                        'izz="0.01"/>\n    </inertial>\n  </link>\n'
                        '  <joint name="joint1" type="continuous">', 1).replace(
        '<parent link="base_link"/>\n    <child link="link1"/>',
        '<parent link="link0"/>\n    <child link="link1"/>', 1)
    (tmp_path / "arm.urdf").write_text(text)
    arm = Robot.from_urdf(tmp_path / "arm.urdf", "tip", ["x"], load_visuals=False,
                          locked_joints={"joint1": 0.3, "joint2": 0.4 + 2 * math.pi})
    assert arm.n == 1


def test_locked_mimic_joints_that_keep_their_coupling_are_taken(tmp_path):
    # as the Panda's fingers: a follower and its leader both locked, at values that keep the
    # <mimic>; joint1 moves
    finger = ('  <joint name="finger" type="prismatic">\n    <parent link="link2"/>\n'
              '    <child link="pad"/>\n    <axis xyz="0 0 1"/>\n'
              '    <limit effort="5.0" velocity="1.0" lower="-1" upper="1"/>\n'
              '    <mimic joint="joint2" multiplier="2" offset="0.1"/>\n  </joint>\n'
              '  <link name="pad">\n    <inertial>\n      <mass value="0.1"/>\n'
              '      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>'
              '\n    </inertial>\n  </link>\n</robot>')
    text = URDF.replace("</robot>", finger, 1)
    (tmp_path / "arm.urdf").write_text(text)
    from udetask.robot.model import Robot

    def robot(**locked):
        return Robot.from_urdf(tmp_path / "arm.urdf", "tip", ["x"], load_visuals=False,
                               locked_joints=locked)

    assert robot(joint2=0.2, finger=0.5).n == 1
    for locked, field, said in (
            ({"joint2": 0.2, "finger": 0.4}, "robot.locked_joints.finger",
             "2 * 0.2 + 0.1 = 0.5"),
            ({"finger": 0.5}, "robot.locked_joints", "lock both"),
            ({}, "robot.locked_joints", "mimics 'joint2'")):
        with pytest.raises(RobotError) as caught:
            robot(**locked)
        assert (caught.value.field, said in caught.value.detail) == (field, True), caught.value


YAML_CASES = [
    ("duplicate-section", lambda t: t + "\ncontroller: {name: idcsmc}\n", "appears twice"),
    ("duplicate-nested-key", lambda t: t.replace("  dt: 0.001", "  dt: 0.001\n  dt: 0.002"),
     "appears twice"),
    ("alias-bomb", lambda t: "a: &a [1,1,1,1,1,1,1,1,1]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")),
     "expands to more than"),
    ("deep-nesting", lambda t: "a: " + "[" * 60 + "]" * 60 + "\n", "nested deeper"),
    ("non-utf8", None, "not UTF-8"),
    ("nul-byte", lambda t: t.replace("robot:", "rob\x00ot:", 1), "NUL"),
    ("tab-indentation", lambda t: t.replace("  dt: 0.001", "\tdt: 0.001"), "line"),
    ("a-list-not-a-mapping", lambda t: "- 1\n- 2\n", "must be a YAML mapping"),
    ("empty-file", lambda t: "", "must be a YAML mapping"),
]


@pytest.mark.parametrize("case,edit,needle", YAML_CASES, ids=[c[0] for c in YAML_CASES])
def test_damaged_yaml(tmp_path, case, edit, needle):
    text = (CONFIGS / "twolink.yaml").read_text().replace(
        "../robots/twolink.urdf", str(ROOT / "robots" / "twolink.urdf"))
    path = tmp_path / "cfg.yaml"
    if edit is None:
        path.write_bytes(text.encode().replace(b"robot:", b"rob\xffot:", 1))
    else:
        path.write_text(edit(text))
    before = sorted(p.name for p in tmp_path.iterdir())
    for command in ("validate", "run"):
        res = CliRunner().invoke(main, [command, str(path)] + (
            ["--out", str(tmp_path / "out")] if command == "run" else []))
        _check(res, needle, tmp_path, before)
        assert "cfg.yaml" in res.stderr


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "good"
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--set",
                                    "simulation.duration=0.1", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.stderr
    return out


def _damaged(tmp_path, good_run, damage):
    folder = tmp_path / "damaged"
    folder.mkdir()
    for f in good_run.iterdir():
        (folder / f.name).write_bytes(f.read_bytes())
    damage(folder)
    return folder


RESULTS_CASES = [
    ("header-only-csv", lambda f: (f / "timeseries.csv").write_text(
        (f / "timeseries.csv").read_text().splitlines()[0] + "\n"), "no sample"),
    ("truncated-csv", lambda f: (f / "timeseries.csv").write_text(
        (f / "timeseries.csv").read_text()[:-40]), "timeseries.csv"),
    ("corrupt-metrics", lambda f: (f / "metrics.json").write_text("{\"status\": \"ok\", "),
     "metrics.json"),
    ("metrics-not-udetask", lambda f: (f / "metrics.json").write_text(json.dumps({"a": 1})),
     "metrics.json"),
    ("no-timeseries", lambda f: (f / "timeseries.csv").unlink(), "not a results folder"),
    ("no-config", lambda f: (f / "config.yaml").unlink(), "config.yaml"),
    ("binary-csv", lambda f: (f / "timeseries.csv").write_bytes(b"\xff\xfe\x00garbage"),
     "timeseries.csv"),
    # read back and checked against the arm (an outside tester: NaN gave a traceback or a
    # page, swapped or dropped columns and another arm's config were taken)
    ("nan-angle", lambda f: _edit_csv(f, lambda h, rows: rows[3].__setitem__(
        h.index("q_1"), "nan")), "not finite in q (row 4)"),
    ("time-backwards", lambda f: _edit_csv(f, lambda h, rows: rows[3].__setitem__(0, "0")),
     "not finite and increasing"),
    ("swapped-angles", lambda f: _edit_csv(f, lambda h, rows: [
        r.__setitem__(slice(1, 3), r[2:0:-1]) for r in rows]), "its output y is not the one"),
    ("a-joint-dropped", lambda f: _edit_csv(f, lambda h, rows: [
        r.pop(2) for r in [h, *rows]]), "holds 1 joint and 2 output columns"),
]


def _edit_csv(folder, edit):
    lines = (folder / "timeseries.csv").read_text().splitlines()
    header, rows = lines[0].split(","), [ln.split(",") for ln in lines[1:]]
    assert header[1:3] == ["q_1", "q_2"]
    edit(header, rows)
    (folder / "timeseries.csv").write_text("\n".join(",".join(r) for r in [header, *rows])
                                            + "\n")


@pytest.mark.parametrize("case,damage,needle", RESULTS_CASES, ids=[c[0] for c in RESULTS_CASES])
def test_view_of_a_damaged_results_folder(tmp_path, good_run, case, damage, needle):
    folder = _damaged(tmp_path, good_run, damage)
    before = sorted(p.name for p in tmp_path.iterdir())
    inside = sorted(p.name for p in folder.iterdir())
    res = CliRunner().invoke(main, ["view", str(folder), "--no-serve", "--html",
                                    str(tmp_path / "page.html")])
    _check(res, needle, tmp_path, before)
    assert sorted(p.name for p in folder.iterdir()) == inside


def test_a_plugin_controllers_run_is_viewed_without_the_plugin(tmp_path, good_run):
    # the view replays the log: it needs the arm, not the law (an outside tester: "unknown
    # controller 'boom'", naming neither the folder's config.yaml nor a fix)
    def foreign(folder):
        text = (folder / "config.yaml").read_text()
        assert "\n  name: ude\n" in text
        (folder / "config.yaml").write_text(text.replace("\n  name: ude\n",
                                                         "\n  name: boom\n  gain: 3\n"))

    folder = _damaged(tmp_path, good_run, foreign)
    res = CliRunner().invoke(main, ["view", str(folder), "--no-serve", "--html",
                                    str(tmp_path / "page.html")])
    assert res.exit_code == 0, res.stderr
    assert (tmp_path / "page.html").stat().st_size > 10_000


def test_a_run_that_diverged_at_t0_keeps_its_first_row_and_can_be_viewed(tmp_path):
    out = tmp_path / "div"
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--set",
                                    "simulation.max_torque=1", "--out", str(out), "--quiet"])
    assert res.exit_code == 1 and "Traceback" not in res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and metrics["t_end"] == 0
    assert metrics["samples"] == 1 and "max_torque" in metrics["reason"]
    res = CliRunner().invoke(main, ["view", str(out), "--no-serve", "--html",
                                    str(tmp_path / "page.html")])
    assert res.exit_code == 0, res.stderr
    assert (tmp_path / "page.html").stat().st_size > 10_000


FLAG_CASES = [
    (["run"], "Missing argument"),
    (["run", str(CONFIGS / "twolink.yaml"), "--nope"], "No such option"),
    (["frobnicate"], "No such command"),
    (["compare", str(CONFIGS / "twolink.yaml"), "--jobs", "0"], "--jobs"),
    (["compare", str(CONFIGS / "twolink.yaml"), "--jobs", "abc"], "--jobs"),
    (["run", str(CONFIGS / "twolink.yaml"), "--set", "=3"], "--set"),
    (["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.dt"], "--set"),
    (["run", str(CONFIGS / "twolink.yaml"), "--controller", "nope"], "controller.name"),
    (["compare", str(CONFIGS / "twolink.yaml"), "--controllers", "ude,ude"], "--controllers"),
    (["compare", str(CONFIGS / "twolink.yaml"), "--controllers", "ude,nope"], "nope"),
    (["view", "/nonexistent/folder", "--no-serve"], "not a results folder"),
]


@pytest.mark.parametrize("args,needle", FLAG_CASES, ids=[re.sub(r"\W+", "-", " ".join(
    a for a in c[0] if not a.startswith("/")))[:40] for c in FLAG_CASES])
def test_bad_flags(tmp_path, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    res = CliRunner().invoke(main, args)
    _check(res, needle, tmp_path, before)


LIMIT_CASES = [("revolute", "0.2", "0.0"), ("revolute", "1", "1"), ("revolute", "2", "-2"),
               ("prismatic", "0.2", "0.0")]


@pytest.mark.parametrize("kind,lower,upper", LIMIT_CASES,
                         ids=[f"{k}-{lo}-{up}" for k, lo, up in LIMIT_CASES])
def test_a_urdf_limit_whose_lower_is_not_below_its_upper(tmp_path, kind, lower, upper):
    """Pinocchio would take it as "no limit"; udetask refuses it naming the joint."""
    text = URDF.replace('<joint name="joint2" type="continuous">',
                        f'<joint name="joint2" type="{kind}">', 1).replace(
        '<limit effort="5.0" velocity="100.0"/>',
        f'<limit effort="5.0" velocity="100.0" lower="{lower}" upper="{upper}"/>', 1)
    assert text.count(f'type="{kind}"') == 1 and f'upper="{upper}"' in text
    res, before = _run_with_urdf(tmp_path, text)
    _check(res, "joint 'joint2'", tmp_path, before)
    assert "robot.urdf" in res.stderr and "not below" in res.stderr


@pytest.mark.parametrize("attr, value", [("effort", "-5.0"), ("velocity", "-1")])
def test_a_negative_urdf_effort_or_velocity_is_refused_naming_the_joint(tmp_path, attr, value):
    """Pinocchio's own message named neither the joint nor the attribute."""
    limit = {"effort": "5.0", "velocity": "100.0", attr: value}
    text = URDF.replace('<limit effort="5.0" velocity="100.0"/>',
                        f'<limit effort="{limit["effort"]}" velocity="{limit["velocity"]}"/>', 1)
    assert f'{attr}="{value}"' in text
    res, before = _run_with_urdf(tmp_path, text)
    _check(res, "joint 'joint2'", tmp_path, before)
    assert f"<limit> {attr} {float(value):g} is negative" in res.stderr


def test_a_urdf_velocity_limit_of_zero_is_read_as_none_and_said(tmp_path):
    from udetask.loading import load_config
    from udetask.spec import resolve

    text = URDF.replace('<limit effort="5.0" velocity="100.0"/>',
                        '<limit effort="5.0" velocity="0"/>', 1)
    (tmp_path / "arm.urdf").write_text(text)
    data = yaml.safe_load((CONFIGS / "twolink.yaml").read_text())
    data["robot"]["urdf"] = str(tmp_path / "arm.urdf")
    data["simulation"]["duration"] = 0.05
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(data))
    spec = resolve(load_config(tmp_path / "c.yaml"))
    assert np.isinf(spec.robot.velocity_limit[1]) and spec.robot.velocity_limit[0] == 100.0
    said = [w for w in spec.run().metrics().warnings if "velocity=\"0\"" in w]
    assert len(said) == 1 and "joint 'joint2'" in said[0] and "no velocity limit" in said[0]


@pytest.mark.parametrize("where, field", [
    ("out", "--out"), ("data", "reference.desired.file"), ("package", "robot.package_dirs[0]")])
def test_a_loop_of_symbolic_links_is_one_line_naming_its_field(tmp_path, where, field):
    """Python 3.11's Path.resolve() raises RuntimeError on a loop: it was a traceback."""
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    loop = str(tmp_path / "a")
    args = ["run", str(CONFIGS / "twolink.yaml"), "--quiet", "--set", "simulation.duration=0.05",
            "--out", loop if where == "out" else str(tmp_path / "out")]
    if where == "data":
        args += ["--set", f"reference.desired={{file: {loop}, columns: [x, z]}}"]
    if where == "package":
        args += ["--set", f"robot.package_dirs=[{loop}]"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    assert res.stderr.strip().splitlines() == [
        f"error: {field}: {loop!r} is a loop of symbolic links; give a path to a file or "
        "folder"]
    assert not (tmp_path / "out").exists()


def test_a_long_config_name_makes_a_legal_default_results_folder(tmp_path, monkeypatch):
    """validate took a 220-character config name and run refused its own default folder name
    (over the 255 bytes a name may have, with the time stamp and the temporary suffix)."""
    data = yaml.safe_load((CONFIGS / "twolink.yaml").read_text())
    data["robot"]["urdf"] = str(ROOT / "robots" / "twolink.urdf")
    name = "c" * 220 + ".yaml"
    (tmp_path / name).write_text(yaml.safe_dump(data))
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, ["run", name, "--quiet", "--set", "simulation.duration=0.02"])
    assert res.exit_code == 0, res.output
    (folder,) = (tmp_path / "results").iterdir()
    assert folder.name.startswith("c" * 120 + "-ude-") and len(folder.name) < 200


def test_a_body_whose_inertia_swamps_the_others_is_named_not_called_massless(tmp_path):
    # 5e27 kg m² on the forearm: M is positive, but its rounding (eps * 5e27) is larger than
    # the upper arm's inertia; before, the message blamed mass on an axis with no inertia
    text = URDF.replace('iyy="0.02042" iyz="0" izz="0.02042"', 'iyy="5e27" iyz="0" izz="5e27"')
    res, before = _run_with_urdf(tmp_path, text)
    _check(res, "error: initial: the joint-space inertia M is too ill-conditioned at the "
           "start: the body moved by joint 'joint2' has a mass or inertia of 5e+27", tmp_path,
           before)


def test_a_posture_target_outside_a_joint_limit_is_refused_as_initial_q_is(tmp_path):
    text = URDF.replace('<joint name="joint2" type="continuous">',
                        '<joint name="joint2" type="revolute">').replace(
        '<limit effort="5.0" velocity="100.0"/>',
        '<limit effort="5.0" velocity="100.0" lower="-2.5" upper="2.5"/>')
    assert 'lower="-2.5"' in text
    # a posture task needs a joint beyond the task axes: one axis (x) of the two-link arm
    res, before = _run_with_urdf(
        tmp_path, text, task={"axes": ["x"], "posture": {"q": [0.0, 3.0]}},
        reference={"desired": ["0.2*sin(pi*t)"], "lower": ["0.3"], "upper": ["0.3"]},
        initial={"position": [0.235], "seed": [0.0, 2.0]})
    _check(res, "error: task.posture.q[1]: puts joint 'joint2' at 3 rad, outside its URDF "
           "limits [-2.5, 2.5]", tmp_path, before)


def test_a_step_too_long_for_the_plants_own_friction_names_the_friction(tmp_path):
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--out",
                                    str(tmp_path / "out"), "--quiet", "--set",
                                    "plant.friction.viscous=100"])
    _check(res, "soften plant.friction (its viscous term", tmp_path, [])
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--out",
                                    str(tmp_path / "out"), "--quiet", "--set",
                                    "simulation.dt=0.01", "--set", "plant.friction.viscous=0.1"])
    _check(res, "soften the gains of ude", tmp_path, [])     # the gains', not the friction's


def test_a_log_of_a_joint_wound_thousands_of_turns_is_viewed(tmp_path, good_run):
    # its 10 logged digits leave the tip some 1e-5 m off at 50000 turns: rounding, not damage
    # (an outside review: an absolute tolerance refused such legitimate folders)
    def wound(folder):
        _edit_csv(folder, lambda h, rows: [r.__setitem__(
            1, f"{float(r[1]) + 2 * np.pi * 50000:.10g}") for r in rows])

    folder = _damaged(tmp_path, good_run, wound)
    res = CliRunner().invoke(main, ["view", str(folder), "--no-serve", "--html",
                                    str(tmp_path / "page.html")])
    assert res.exit_code == 0, res.stderr


@pytest.mark.parametrize("override, field", [
    ("initial.position=[0.2]", "initial.position"),
    ("initial.velocity=[0.1]", "initial.velocity"),
    ("initial.seed=[0.0]", "initial.seed"),
])
def test_a_start_vector_short_of_values_is_refused_not_copied(tmp_path, override, field):
    # (an outside tester: [0.2] for a 2-axis start became (0.2, 0.2) and the run ended ok)
    res = CliRunner().invoke(main, ["run", str(CONFIGS / "twolink.yaml"), "--out",
                                    str(tmp_path / "out"), "--quiet", "--set", override])
    _check(res, f"error: {field}: needs 2 values", tmp_path, [])
