"""A tune's folder ``DIR``: udetask's marker, ``tune.yaml`` (the plan and its fingerprint),
the default study ``DIR/study.db`` and the results.  ``DIR/.tune.lock`` (the campaign's
``flock``) is held only while the folder is checked and while results are written, so
several processes may run trials of the same study from the same folder; another tune in
the folder is refused before anything runs.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import yaml

from udetask.campaign.store import FolderLock
from udetask.errors import ConfigError
from udetask.results.folders import MARKER, atomic_text, check_out
from udetask.results.metrics import plain_json
from udetask.tune.plan import TunePlan
from udetask.yamlsafe import dump_text

PLAN_FILE = "tune.yaml"
LOCK_FILE = ".tune.lock"
STUDY_FILE = "study.db"


def default_storage(folder: Path) -> str:
    """``sqlite:///DIR/study.db`` (absolute)."""
    return f"sqlite:///{(folder / STUDY_FILE).resolve()}"


@contextlib.contextmanager
def locked(folder: Path) -> Iterator[None]:
    """Hold the folder's lock (waiting for another process's writing)."""
    lock = FolderLock(folder / LOCK_FILE, wait=True)
    try:
        yield
    finally:
        lock.release()


def prepare(folder: str | Path, plan_: TunePlan) -> Path:
    """Create ``folder`` for ``plan_`` or check it holds the same tune (one line naming
    ``--out`` otherwise); nothing of another tune or another program is touched."""
    folder = Path(folder)
    if not folder.exists() and not folder.is_symlink():
        check_out(folder, False)
        folder.mkdir(parents=True, exist_ok=True)
    elif folder.is_symlink() or not folder.is_dir():
        check_out(folder, False)
    with locked(folder):
        entries = {p.name for p in folder.iterdir()} - {LOCK_FILE}
        plan_file = folder / PLAN_FILE
        if entries:
            if MARKER not in entries:
                check_out(folder, True)          # refuses a folder udetask did not write
            previous = None
            with contextlib.suppress(Exception):
                previous = yaml.safe_load(plan_file.read_text()).get("fingerprint")
            if previous is None:
                raise ConfigError("--out", f"{str(folder)!r} is a results folder of another "
                                  "udetask command; choose another --out")
            if previous != plan_.fingerprint():
                raise ConfigError("--out", f"{str(folder)!r} holds another tune (its config, "
                                  "params, plants, objectives or constraints differ); choose "
                                  "another --out")
            return folder
        (folder / MARKER).write_text("written by udetask tune\n")
        atomic_text(plan_file, dump_text(plain_json(plan_.describe())))
    return folder
