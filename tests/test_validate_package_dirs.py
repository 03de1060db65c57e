"""A package folder that validation accepts for a URDF's meshes is one that the view (``run
--viz``/``--html`` and ``udetask view``) finds the meshes in too: both take the meshes by the
one rule of :func:`udetask.robot.urdf_check.resolve_mesh`, from ``robot.package_dirs``
resolved against the config file's folder (wherever udetask is started from)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner
from conftest import CONFIGS, ROOT

import udetask.viz
from udetask.cli import main
from udetask.loading import load_config
from udetask.spec import load_robot

BASE = yaml.safe_load((CONFIGS / "twolink.yaml").read_text())
MESH = "package://mypkg/meshes/base.stl"
STL = """solid base
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 0.02 0 0
vertex 0 0.02 0
endloop
endfacet
endsolid base
"""


def _workspace(tmp_path: Path, package_dirs: list[str]) -> tuple[Path, Path]:
    """ws/mypkg/{urdf/arm.urdf, meshes/base.stl}: the paper's arm with its base drawn by a
    package:// mesh, and cfg/arm.yaml naming both by paths relative to cfg/."""
    pkg = tmp_path / "ws" / "mypkg"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    stl = pkg / "meshes" / "base.stl"
    stl.write_text(STL)
    text = (ROOT / "robots" / "twolink.urdf").read_text()
    cylinder = '<geometry><cylinder radius="0.03" length="0.06"/></geometry>'
    assert cylinder in text
    (pkg / "urdf" / "arm.urdf").write_text(
        text.replace(cylinder, f'<geometry><mesh filename="{MESH}"/></geometry>', 1))
    data = copy.deepcopy(BASE)
    data["robot"].update(urdf="../ws/mypkg/urdf/arm.urdf", package_dirs=package_dirs)
    data["simulation"]["duration"] = 0.02
    cfg = tmp_path / "cfg" / "arm.yaml"
    cfg.parent.mkdir()
    cfg.write_text(yaml.safe_dump(data))
    return cfg, stl


def _mesh_files(robot) -> set[Path]:
    return {Path(g.meshPath).resolve() for g in robot.visual_model.geometryObjects
            if g.meshPath}


@pytest.mark.parametrize("package_dirs", [["../ws"], ["../ws/mypkg"], []],
                         ids=["workspace", "package-folder", "next-to-the-urdf"])
def test_the_view_finds_the_meshes_validation_accepted(tmp_path, monkeypatch, package_dirs):
    cfg, stl = _workspace(tmp_path, package_dirs)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)        # relative paths are the config folder's, not the cwd's
    runner = CliRunner()
    res = runner.invoke(main, ["validate", str(cfg)])
    assert res.exit_code == 0, res.stderr
    # `run --viz` / `--html` load the arm of the config with its visuals
    assert stl.resolve() in _mesh_files(load_robot(load_config(cfg), load_visuals=True))
    out = tmp_path / "out"
    ran = runner.invoke(main, ["run", str(cfg), "--out", str(out), "--quiet"])
    assert ran.exit_code == 0, (ran.stderr, ran.exception)
    # `udetask view` loads it again from the results folder's config.yaml
    shown = []
    monkeypatch.setattr(udetask.viz, "show_result",
                        lambda robot, result, **kw: shown.append(robot), raising=False)
    viewed = runner.invoke(main, ["view", str(out), "--html", str(tmp_path / "page.html")])
    assert viewed.exit_code == 0, viewed.stderr
    assert len(shown) == 1 and stl.resolve() in _mesh_files(shown[0])


def test_a_mesh_found_nowhere_is_refused_by_validation(tmp_path):
    cfg, stl = _workspace(tmp_path, ["../ws"])
    stl.unlink()
    res = CliRunner().invoke(main, ["validate", str(cfg)])
    assert res.exit_code == 2 and "robot.package_dirs" in res.stderr, res.stderr
