"""Arms known by name: the URDFs that ship in the example-robot-data wheel.

The wheel carries data only (``cmeel.prefix/share/example-robot-data/robots``); its Python
loader is not used.  :func:`example_robot_data_dir` finds that folder in the installed
distribution (where the wheel puts it, else from its file list).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from udetask.errors import RobotError

# where the cmeel wheel puts it, relative to the distribution's root (tried first: reading the
# wheel's file list builds a path object for each of its ~2000 files, 50-90 ms of a run)
_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data wheel (data only, no loader)."""
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise RobotError("robot.name", "example-robot-data is not installed; "
                         "pip install example-robot-data, or give robot.urdf") from None
    usual = Path(str(dist.locate_file(_ROBOTS)))
    if usual.is_dir():
        return usual
    # another layout: the first path of the wheel's RECORD inside example-robot-data/robots
    for line in (dist.read_text("RECORD") or "").splitlines():
        parts = Path(line.split(",", 1)[0]).parts
        if "example-robot-data" in parts and "robots" in parts:
            i = parts.index("robots")
            return Path(str(dist.locate_file(Path(*parts[: i + 1]))))
    raise RobotError("robot.name", "example-robot-data is installed but ships no robots folder")


@dataclass(frozen=True)
class KnownRobot:
    """An arm that ships with example-robot-data, by name."""

    name: str
    urdf: str                        # relative to the robots folder
    end_effector: str
    locked_joints: tuple[tuple[str, float], ...] = ()
    description: str = ""


KNOWN_ROBOTS: dict[str, KnownRobot] = {
    r.name: r
    for r in (
        KnownRobot("panda", "panda_description/urdf/panda.urdf", "panda_hand_tcp",
                   (("panda_finger_joint1", 0.0), ("panda_finger_joint2", 0.0)),
                   "Franka Emika Panda, 7-DoF"),
        KnownRobot("ur3", "ur_description/urdf/ur3_robot.urdf", "tool0", (),
                   "Universal Robots UR3"),
        KnownRobot("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0", (),
                   "Universal Robots UR5"),
        KnownRobot("ur10", "ur_description/urdf/ur10_robot.urdf", "tool0", (),
                   "Universal Robots UR10"),
        KnownRobot("z1", "z1_description/urdf/z1.urdf", "gripperStator",
                   (("jointGripper", 0.0),), "Unitree Z1, 6-DoF with gripper"),
        # its jaw joint and the body it moves share the name "gripper": the body frame is
        # renamed gripper_body so that Pinocchio can lock the jaw
        KnownRobot("so100", "so_arm_description/urdf/so100.urdf", "jaw", (("gripper", 0.0),),
                   "SO-ARM100, 5-DoF with jaw"),
        KnownRobot("so101", "so_arm_description/urdf/so101.urdf", "gripper_frame_link",
                   (("gripper", 0.0),), "SO-101, 5-DoF with gripper"),
    )
}
