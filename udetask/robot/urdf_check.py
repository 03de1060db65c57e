"""Check a URDF before Pinocchio sees it, for one-line errors.

Pinocchio's own messages on a broken file are long and name no fix.  Here, on every run:
the XML must parse (the error names line and column), the file must describe a fixed-base
arm of physical bodies (:func:`check_physics`), and every visual mesh must be found on disk
(``package://`` against the package folders).  Then yourdfpy parses the robot and checks
that every joint names links that exist.  yourdfpy pulls in trimesh, close to a second of
imports, so a URDF whose exact content already passed is remembered by its SHA-1 in the user
cache (``$UDETASK_CACHE_DIR`` or ``~/.cache/udetask``) and not parsed again.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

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


def mesh_search_dirs(package_dirs: Sequence[str | Path]) -> list[Path]:
    """Where ``package://`` meshes are looked for: robot.package_dirs (as resolved by the
    config), then example-robot-data's share folder."""
    from udetask.robot.catalogue import example_robot_data_dir

    dirs = [Path(d) for d in package_dirs]
    with contextlib.suppress(RobotError):
        dirs.append(example_robot_data_dir().parent.parent)
    return dirs


def with_resolved_meshes(path: Path, package_dirs: Sequence[str | Path]) -> str:
    """The URDF text of ``path`` with each mesh filename that :func:`resolve_mesh` finds
    replaced by that file's absolute path, so the meshes loaded for the view are the very
    files the check of :func:`check_urdf` accepted (one rule for both)."""
    root = ET.fromstring(path.read_bytes())
    dirs = mesh_search_dirs(package_dirs)
    for mesh in root.iter("mesh"):
        found = resolve_mesh(mesh.get("filename", ""), path.parent, dirs)
        if found is not None:
            mesh.set("filename", str(found.resolve()))
    return ET.tostring(root, encoding="unicode")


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


#: joint types of a fixed-base serial arm
ARM_JOINTS = {"revolute", "continuous", "prismatic", "fixed"}
MAX_URDF_BYTES = 50 << 20


def _numbers(text: str | None, count: int, what: str, where: str) -> list[float]:
    parts = (text or "").split()
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise RobotError("robot.urdf", f"{where}: {what} {text!r} is not {count} numbers"
                         ) from None
    if len(values) != count:
        raise RobotError("robot.urdf", f"{where}: {what} {text!r} is not {count} numbers")
    if not all(math.isfinite(v) for v in values):
        raise RobotError("robot.urdf", f"{where}: {what} {text!r} is not finite")
    return values


def check_physics(root: ET.Element, name: str) -> None:
    """Refuse what Pinocchio would accept but is not a fixed-base serial arm of physical
    bodies: a floating or planar joint (a floating base), a non-positive mass, an inertia
    that is not positive definite, NaN or inf in an origin, a ``<limit>`` without effort."""
    for joint in root.findall("joint"):     # (not the <joint> of a <transmission>)
        jname = joint.get("name", "?")
        where = f"{name}: joint {jname!r}"
        kind = joint.get("type", "")
        if kind not in ARM_JOINTS:
            raise RobotError("robot.urdf", f"{where} is {kind or 'untyped'}; udetask simulates "
                             "fixed-base arms whose joints are revolute, continuous, prismatic "
                             "or fixed")
        origin = joint.find("origin")
        if origin is not None:
            _numbers(origin.get("xyz", "0 0 0"), 3, "origin xyz", where)
            _numbers(origin.get("rpy", "0 0 0"), 3, "origin rpy", where)
        axis = joint.find("axis")
        if axis is not None and kind != "fixed":
            xyz = _numbers(axis.get("xyz", "1 0 0"), 3, "axis", where)
            if math.hypot(*xyz) < 1e-9:
                raise RobotError("robot.urdf", f"{where}: its axis is the zero vector")
        limit = joint.find("limit")
        if limit is not None:
            if limit.get("effort") is None:
                raise RobotError("robot.urdf", f"{where}: <limit> has no effort attribute "
                                 "(URDF requires it); add effort=\"...\" in N m or N")
            for attr in ("effort", "velocity", "lower", "upper"):
                if limit.get(attr) is not None:
                    _numbers(limit.get(attr), 1, f"limit {attr}", where)
        elif kind in ("revolute", "prismatic"):
            raise RobotError("robot.urdf", f"{where} is {kind} without a <limit> (URDF requires "
                             "one with effort, velocity, lower and upper)")
    for link in root.findall("link"):
        where = f"{name}: link {link.get('name', '?')!r}"
        inertial = link.find("inertial")
        if inertial is None:
            continue
        origin = inertial.find("origin")
        if origin is not None:
            _numbers(origin.get("xyz", "0 0 0"), 3, "inertial origin xyz", where)
            _numbers(origin.get("rpy", "0 0 0"), 3, "inertial origin rpy", where)
        mass = inertial.find("mass")
        value = _numbers(mass.get("value") if mass is not None else None, 1, "mass", where)[0]
        tensor = inertial.find("inertia")
        k = {a: _numbers(tensor.get(a, "0") if tensor is not None else "0", 1, a, where)[0]
             for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        matrix = np.array([[k["ixx"], k["ixy"], k["ixz"]], [k["ixy"], k["iyy"], k["iyz"]],
                           [k["ixz"], k["iyz"], k["izz"]]])
        if value < 0 or (value == 0 and np.any(matrix != 0)):
            raise RobotError("robot.urdf", f"{where}: mass {value:g} kg is not positive; give "
                             "the body's mass (a massless frame has zero mass and inertia)")
        eigen = np.linalg.eigvalsh(matrix)
        if eigen.min() < -1e-12 * max(1.0, float(np.abs(eigen).max())):
            raise RobotError("robot.urdf", f"{where}: its inertia tensor is not positive "
                             f"(semi)definite (eigenvalues {', '.join(f'{e:.3g}' for e in eigen)}"
                             "); check ixx, iyy, izz and the products")
        if value > 0 and 2 * eigen.max() > eigen.sum() * (1 + 1e-9) + 1e-12:
            raise RobotError("robot.urdf", f"{where}: its principal moments of inertia "
                             "break the triangle inequality (no real body has them)")


def check_urdf(path: Path, package_dirs: Sequence[Path] = ()) -> None:
    """Raise :class:`RobotError` naming the problem when ``path`` is not a usable URDF."""
    if not path.is_file():
        raise RobotError("robot.urdf", f"file {str(path)!r} not found; give a path to a URDF, "
                         "or robot.name for a bundled arm (see `udetask robots`)")
    if path.stat().st_size > MAX_URDF_BYTES:
        raise RobotError("robot.urdf", f"{path.name} is larger than {MAX_URDF_BYTES >> 20} MiB")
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
    check_physics(root, path.name)
    dirs = mesh_search_dirs(package_dirs)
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
