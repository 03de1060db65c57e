"""Check a URDF with yourdfpy before Pinocchio sees it, for one-line errors.

Pinocchio's own messages on a broken file are long and name no fix; here a malformed file, a
joint naming a missing link, or a mesh that cannot be found on disk are reported by name.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path

from udetask.errors import RobotError


def resolve_mesh(filename: str, urdf_dir: Path, package_dirs: Sequence[Path]) -> Path | None:
    """The file a URDF mesh reference points at, or None when it cannot be found."""
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        for base in [*package_dirs, urdf_dir, urdf_dir.parent]:
            for cand in (base / rest, base / rest.split("/", 1)[-1]):
                if cand.is_file():
                    return cand
        return None
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    p = Path(filename)
    p = p if p.is_absolute() else urdf_dir / p
    return p if p.is_file() else None


def check_urdf(path: Path, package_dirs: Sequence[Path] = ()) -> None:
    """Raise :class:`RobotError` naming the problem when ``path`` is not a usable URDF."""
    import yourdfpy

    from udetask.robot import example_robot_data_dir

    if not path.is_file():
        raise RobotError("robot.urdf", f"file {str(path)!r} not found; give a path to a URDF, "
                         "or robot.name for a bundled arm (see `udetask robots`)")
    dirs = list(package_dirs)
    with contextlib.suppress(RobotError):
        dirs.append(example_robot_data_dir().parent.parent)
    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False,
                                  load_collision_meshes=False)
    except Exception as exc:  # lxml / yourdfpy raise several types
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RobotError("robot.urdf", f"{path.name} is not valid URDF XML ({first})") from None
    robot = urdf.robot
    links = {link.name for link in robot.links}
    for joint in robot.joints:
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in links:
                raise RobotError("robot.urdf", f"{path.name}: joint {joint.name!r} names "
                                 f"{role} link {link!r}, which is not defined")
    for link in robot.links:
        for visual in link.visuals:
            mesh = getattr(visual.geometry, "mesh", None)
            if mesh is not None and resolve_mesh(mesh.filename, path.parent, dirs) is None:
                raise RobotError("robot.urdf", f"{path.name}: mesh {mesh.filename!r} of link "
                                 f"{link.name!r} not found; add its package folder to "
                                 "robot.package_dirs")
