"""udetask.robot.catalogue: the example-robot-data folder is found where the wheel puts it, and
from the wheel's file list when it is elsewhere (the same folder either way)."""

from __future__ import annotations

from udetask.robot import KNOWN_ROBOTS, catalogue


def test_the_robots_folder_holds_every_known_arm():
    base = catalogue.example_robot_data_dir()
    assert base.is_dir() and base.name == "robots"
    for robot in KNOWN_ROBOTS.values():
        assert (base / robot.urdf).is_file(), robot.name


def test_the_file_list_finds_the_same_folder_as_the_usual_place(monkeypatch):
    usual = catalogue.example_robot_data_dir()
    monkeypatch.setattr(catalogue, "_ROBOTS", "no/such/folder")
    assert catalogue.example_robot_data_dir() == usual
