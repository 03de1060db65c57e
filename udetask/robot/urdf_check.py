"""Check a URDF before Pinocchio sees it, for one-line errors.

Pinocchio's own messages on a broken file are long and name no fix.  Here, on every run:
the XML must parse (the error names line and column), and every visual mesh must be found on
disk (``package://`` against the package folders).  Then yourdfpy parses the robot and checks
that every joint names links that exist.  yourdfpy pulls in trimesh, close to a second of
imports, so a URDF whose exact content already passed is remembered by its SHA-1 in the user
cache (``$UDETASK_CACHE_DIR`` or ``~/.cache/udetask``) and not parsed again.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import xml.etree.ElementTree as ET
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


def _cache_file() -> Path:
    base = os.environ.get("UDETASK_CACHE_DIR") or Path("~/.cache/udetask").expanduser()
    return Path(base) / "urdf-checked.txt"


def _already_checked(digest: str) -> bool:
    with contextlib.suppress(OSError):
        return digest in _cache_file().read_text().split()
    return False


def _remember(digest: str) -> None:
    with contextlib.suppress(OSError):
        path = _cache_file()
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a") as fh:
            fh.write(digest + "\n")


def check_urdf(path: Path, package_dirs: Sequence[Path] = ()) -> None:
    """Raise :class:`RobotError` naming the problem when ``path`` is not a usable URDF."""
    from udetask.robot.catalogue import example_robot_data_dir

    if not path.is_file():
        raise RobotError("robot.urdf", f"file {str(path)!r} not found; give a path to a URDF, "
                         "or robot.name for a bundled arm (see `udetask robots`)")
    data = path.read_bytes()
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        line, col = exc.position
        raise RobotError("robot.urdf", f"{path.name} is not well-formed XML at line {line}, "
                         f"column {col + 1}") from None
    if root.tag != "robot":
        raise RobotError("robot.urdf", f"{path.name}: the root element is <{root.tag}>, "
                         "a URDF needs <robot>")
    dirs = list(package_dirs)
    with contextlib.suppress(RobotError):
        dirs.append(example_robot_data_dir().parent.parent)
    for link in root.iter("link"):
        for visual in link.iter("visual"):
            for mesh in visual.iter("mesh"):
                name = mesh.get("filename", "")
                if resolve_mesh(name, path.parent, dirs) is None:
                    raise RobotError("robot.urdf", f"{path.name}: mesh {name!r} of link "
                                     f"{link.get('name')!r} not found; add its package folder "
                                     "to robot.package_dirs")
    digest = hashlib.sha1(data).hexdigest()
    if _already_checked(digest):
        return
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False,
                                  load_collision_meshes=False)
    except Exception as exc:  # yourdfpy raises several types on bad URDF
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RobotError("robot.urdf", f"{path.name} is not valid URDF ({first})") from None
    robot = urdf.robot
    links = {link.name for link in robot.links}
    for joint in robot.joints:
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in links:
                raise RobotError("robot.urdf", f"{path.name}: joint {joint.name!r} names "
                                 f"{role} link {link!r}, which is not defined")
    _remember(digest)
