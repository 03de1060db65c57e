"""Files udetask reads from and writes into folders it shares with others (its caches, results):
read only regular files, never block on or follow anything else, and write whole or not at all.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path


def read_regular(path: Path, limit: int) -> bytes | None:
    """Up to ``limit`` + 1 bytes of ``path`` when it is a regular file, else None.  A FIFO,
    device, socket or symlink is never followed nor read: the name is ``lstat``-ed first and
    opened with ``O_NONBLOCK | O_NOFOLLOW``, and the open file must be the one ``lstat`` saw."""
    try:
        seen = os.lstat(path)
        if not stat.S_ISREG(seen.st_mode):
            return None
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        opened = os.fstat(fd)
        if not stat.S_ISREG(opened.st_mode) or \
                (opened.st_dev, opened.st_ino) != (seen.st_dev, seen.st_ino):
            return None
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        return b"".join(chunks)
    except OSError:
        return None
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes, mode: int | None = None) -> None:
    """Write the file ``path`` whole or not at all: a temporary sibling, then ``os.replace``
    (which replaces a name, never writes through a link).  ``mode``: its permissions
    (default: the temporary file's, readable by its owner only).  Raises OSError."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".tmp", dir=path.parent)
    try:
        if mode is not None:
            os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# ----------------------------------------------------------------------------- own folders
#: how the user is told what to do with an entry udetask will not write through
MOVE_IT = "move it away or choose another --out"


class EntryRefused(OSError):
    """An entry of udetask's own folder that is not what udetask writes there (a link, a
    FIFO, a folder where a file goes); the message names it and says what to do.  Callers
    turn it into the :class:`~udetask.errors.ConfigError` of their option (``--out``)."""


def _kind(mode: int) -> str:
    return ("symbolic link" if stat.S_ISLNK(mode) else "folder" if stat.S_ISDIR(mode)
            else "file" if stat.S_ISREG(mode) else "special file (FIFO, socket or device)")


def check_entry(path: Path, kind: str = "file", *, single: bool = False) -> bool:
    """Refuse (:class:`EntryRefused` naming ``path``) an entry udetask writes in its folder
    that is not what it writes there: a symbolic link, or not a ``kind`` ("file": a regular
    file; "folder"); with ``single`` also a file with other hard links (what is appended to
    would change them too).  True when it exists."""
    try:
        seen = os.lstat(path)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise EntryRefused(f"cannot read {str(path)!r} ({exc.strerror}); {MOVE_IT}") from None
    want = stat.S_ISDIR if kind == "folder" else stat.S_ISREG
    if stat.S_ISLNK(seen.st_mode) or not want(seen.st_mode):
        raise EntryRefused(f"{str(path)!r} is a {_kind(seen.st_mode)}, which udetask did not "
                           f"write; {MOVE_IT}")
    if single and kind == "file" and seen.st_nlink > 1:
        raise EntryRefused(f"{str(path)!r} has other hard links, so udetask would write into "
                           f"a file it did not write alone; {MOVE_IT}")
    return True


def open_own(path: Path, flags: int, mode: int = 0o644) -> int:
    """``os.open`` of a file udetask writes in its folder, never through a link: with
    ``O_NOFOLLOW | O_NONBLOCK`` (a FIFO never blocks), and the open file must be a regular
    file with no other hard link, else the descriptor is closed and :class:`EntryRefused`
    raised."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, mode)
    except OSError as exc:
        if os.path.islink(path):
            check_entry(path, "file")
        raise EntryRefused(f"cannot open {str(path)!r} ({exc.strerror}); {MOVE_IT}") from None
    try:
        opened = os.fstat(fd)
        if not stat.S_ISREG(opened.st_mode) or opened.st_nlink > 1:
            check_entry(path, "file", single=True)
            raise EntryRefused(f"{str(path)!r} changed while udetask opened it; {MOVE_IT}")
    except BaseException:
        os.close(fd)
        raise
    return fd


def append_own(path: Path, data: bytes) -> None:
    """Append ``data`` durably (written, synced) to the file ``path`` of udetask's folder,
    created if missing, never through a link (:func:`open_own`)."""
    fd = open_own(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def umask() -> int:
    """The process's umask (read from /proc on Linux, where reading it changes nothing)."""
    with contextlib.suppress(OSError, ValueError), open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)          # elsewhere: the only portable way is to set it and back
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The permissions ``open`` gives a new file: 0o666 less the process's umask."""
    return 0o666 & ~umask()


def replace_own(path: Path, data: bytes) -> None:
    """Write the file ``path`` of udetask's folder whole (:func:`write_atomic`, with the
    permissions of a new file: a results folder may be shared), after refusing an entry
    there that is not a file it writes (:func:`check_entry`)."""
    check_entry(path, "file")
    write_atomic(path, data, file_mode())
