"""The standalone page (``--html FILE``): checked before anything is simulated, written whole,
and never over a file udetask did not write.

A page udetask writes carries :data:`PAGE_MARKER` in its ``<head>``; an existing ``--html`` file
is replaced only when it carries it (a page of an earlier run), so a file of the user's at that
path is refused, with or without ``--force``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from udetask.errors import ConfigError

OPTION = "--html"
#: the tag that says "udetask wrote this page" (looked for in the file's first bytes)
PAGE_MARKER = '<meta name="generator" content="udetask: standalone meshcat page">'
_MARKER_WITHIN = 4096


def is_udetask_page(path: Path) -> bool:
    """True if ``path`` is a regular file that starts like a page udetask wrote."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(_MARKER_WITHIN)
    except OSError:
        return False
    return PAGE_MARKER.encode() in head


def check_page(path: str | Path) -> Path:
    """Refuse, before anything is simulated, an ``--html`` path that cannot or must not be
    written: an empty path, a folder, a symbolic link, a file udetask did not write, or a path
    whose nearest existing parent is a file or a folder this process cannot write."""
    if str(path).strip() == "":
        raise ConfigError(OPTION, "is an empty path; name a file, e.g. --html run.html")
    page = Path(path).expanduser()
    shown = str(page)
    if page.is_symlink():
        raise ConfigError(OPTION, f"{shown!r} is a symbolic link; udetask writes its page only "
                          "as a real file: name another")
    if page.is_dir():
        raise ConfigError(OPTION, f"{shown!r} is a folder; name a file, e.g. "
                          f"--html {str(page / 'run.html')!r}")
    if page.exists() and not (page.is_file() and is_udetask_page(page)):
        raise ConfigError(OPTION, f"{shown!r} exists and is not a page udetask wrote; udetask "
                          "replaces only its own pages: choose another --html")
    parent = page.absolute().parent
    while not parent.exists() and not parent.is_symlink() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(OPTION, f"cannot create {shown!r}: {str(parent)!r} is a file, not a "
                          "folder")
    if not os.access(parent, os.W_OK | os.X_OK) or not _can_create_in(parent):
        raise ConfigError(OPTION, f"cannot create {shown!r}: {str(parent)!r} is not a writable "
                          "folder")
    return page


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be created in ``folder``, tried (``os.access`` says yes to root on
    /proc and on a read-only mount): a hidden empty file of udetask's own, removed at once."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".udetask-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return True


def mark(html: str) -> str:
    """``html`` with :data:`PAGE_MARKER` first in its ``<head>``."""
    if "<head>" in html:
        return html.replace("<head>", f"<head>{PAGE_MARKER}", 1)
    return PAGE_MARKER + html


def write_page(html: str, path: str | Path) -> Path:
    """Write ``html`` (marked) at ``path`` whole: a reader sees no page or the complete one.

    ``path`` is checked again (:func:`check_page`): a file that appeared there while the run
    went on is not udetask's and stays untouched.
    """
    page = check_page(path)
    page.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{page.name}.", suffix=".partial", dir=page.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(mark(html))
        os.chmod(tmp, 0o644)
        try:
            os.link(tmp, page)              # a new page: never over a file that just appeared
        except FileExistsError:
            check_page(page)                # one of ours (checked again): replace it
            os.replace(tmp, page)
        except OSError:                     # no hard links here (some file systems)
            check_page(page)
            os.replace(tmp, page)
    except OSError as exc:
        raise ConfigError(OPTION, f"cannot write {str(page)!r}: {exc.strerror or exc}"
                          ) from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return page
