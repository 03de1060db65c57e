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


def write_atomic(path: Path, data: bytes) -> None:
    """Write the file ``path`` whole or not at all: a temporary sibling, then ``os.replace``
    (which replaces a name, never writes through a link).  Raises OSError."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
