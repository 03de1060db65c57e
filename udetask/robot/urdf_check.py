"""Check a URDF before Pinocchio sees it, for one-line errors.

Pinocchio's own messages on a broken file are long and name no fix.  Here, on every run:
the XML must parse (the error names line and column), the file must describe a fixed-base
arm of physical bodies (:func:`check_physics`), and every visual mesh must be found on disk
(``package://`` against the package folders).  Then yourdfpy parses the robot and checks
that every joint names links that exist.  yourdfpy pulls in trimesh, close to a second of
imports, so a URDF whose exact content already passed is remembered by its SHA-1 in the user
cache (``$UDETASK_CACHE_DIR`` or ``~/.cache/udetask``, file ``urdf-checked.txt``) and not
parsed again.  That file is only read when it is a regular file (``lstat`` first, opened with
``O_NONBLOCK | O_NOFOLLOW``: a FIFO, device or symlink in its place never blocks nor is
followed) and only written as a new file of the cache folder that ``os.replace`` moves over a
file in udetask's format (never through a symlink, never over a file udetask did not write);
an unreadable or unwritable cache only costs the time of the check.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from udetask.errors import RobotError
from udetask.files import read_regular, write_atomic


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


#: first line of the cache file of checked URDF digests udetask writes
CACHE_HEADER = b"# udetask: SHA-1 digests of URDFs that passed the check\n"
#: digests kept (the newest); about 1 MiB of file
MAX_CACHED_DIGESTS = 25000
_DIGEST = re.compile(rb"[0-9a-f]{40}")


def _cached_digests() -> list[bytes] | None:
    """The digests of the cache file; [] when there is none; None when the name holds
    something udetask did not write (not a regular file, or not in its format: left alone)."""
    path = _cache_file()
    try:
        os.lstat(path)
    except FileNotFoundError:
        return []
    except OSError:
        return None
    data = read_regular(path, (MAX_CACHED_DIGESTS + 1) * 41 + len(CACHE_HEADER))
    if data is None:
        return None
    lines = data.removeprefix(CACHE_HEADER).split()
    # a file without the header is udetask's only when it holds nothing but digests (the
    # format of earlier versions)
    if not data.startswith(CACHE_HEADER) and (not lines or
                                              not all(_DIGEST.fullmatch(x) for x in lines)):
        return None
    return [x for x in lines if _DIGEST.fullmatch(x)]


def _already_checked(digest: str) -> bool:
    """True when ``digest`` is in the cache file (anything unreadable: False)."""
    return digest.encode() in (_cached_digests() or [])


def _remember(digest: str) -> None:
    """Add ``digest`` to the cache file: a new file of the cache folder, then ``os.replace``,
    only over a regular file in udetask's format (never through a symlink, never into a file
    udetask did not write); any failure only costs the check's time on the next run."""
    with contextlib.suppress(OSError):
        path = _cache_file()
        path.parent.mkdir(parents=True, exist_ok=True)
        known = _cached_digests()
        if known is None:
            return
        kept = [*(d for d in known if d != digest.encode()), digest.encode()]
        data = CACHE_HEADER + b"".join(d + b"\n" for d in kept[-MAX_CACHED_DIGESTS:])
        write_atomic(path, data)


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
    that is not positive definite, NaN or inf in an origin, a ``<limit>`` without effort or
    with a negative effort or velocity, a revolute or prismatic ``<limit>`` whose lower is not
    below its upper."""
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
            bounds = {}
            for attr in ("effort", "velocity", "lower", "upper"):
                if limit.get(attr) is not None:
                    bounds[attr] = _numbers(limit.get(attr), 1, f"limit {attr}", where)[0]
            for attr in ("effort", "velocity"):
                if bounds.get(attr, 0.0) < 0:
                    raise RobotError("robot.urdf", f"{where}: its <limit> {attr} "
                                     f"{bounds[attr]:g} is negative; give the joint's "
                                     f"largest {'|τ|' if attr == 'effort' else '|q̇|'} (a "
                                     "positive number)")
            if kind in ("revolute", "prismatic") and "lower" in bounds and "upper" in bounds \
                    and not bounds["lower"] < bounds["upper"]:
                raise RobotError("robot.urdf", f"{where}: its <limit> lower "
                                 f"{bounds['lower']:g} is not below upper {bounds['upper']:g}; "
                                 "give lower < upper (a joint that cannot move is type fixed)")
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
