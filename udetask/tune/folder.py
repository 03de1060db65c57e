"""A tune's folder ``DIR``: udetask's marker, ``tune.yaml`` (the plan and its fingerprint),
the default study ``DIR/study.db`` and the results.  ``DIR/.tune.lock`` (the campaign's
``flock``) is held only while the folder is checked and while results are written, so
several processes may run trials of the same study from the same folder; another tune in
the folder (or this one after a file its runs read changed: the URDF, a data reference) is
refused before anything runs.  Nothing is written through a link: an entry udetask writes
here that is a symbolic link, a FIFO or a folder is refused in one line naming it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import yaml

from udetask.campaign.planning import changed_input
from udetask.campaign.store import FolderLock, check_entry, replace_own
from udetask.errors import ConfigError
from udetask.files import read_regular
from udetask.results.folders import MARKER, check_out
from udetask.results.metrics import plain_json
from udetask.tune.plan import TunePlan
from udetask.yamlsafe import dump_text

PLAN_FILE = "tune.yaml"
LOCK_FILE = ".tune.lock"
STUDY_FILE = "study.db"
#: the files udetask writes here (tune.report's and SQLite's among them): each must be a
#: regular file, never a link it would write through
OWN_FILES = (MARKER, PLAN_FILE, STUDY_FILE, f"{STUDY_FILE}-journal", f"{STUDY_FILE}-wal",
             f"{STUDY_FILE}-shm", f"{STUDY_FILE}.lock", "best.yaml", "trials.parquet",
             "plants.parquet", "report.md", "history.png", "importances.png", "pareto.png",
             "own-vs-best.png")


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


def _study_fingerprint(path: Path) -> str | None:
    """The plan fingerprint a study in the SQLite file ``path`` records (the user attribute
    udetask sets on every study it creates; None without one, or when the file is not such a
    database), read without Optuna and without writing."""
    import json
    import sqlite3

    if not check_entry(path):
        return None
    try:
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
            values = db.execute("SELECT value_json FROM study_user_attributes WHERE "
                                "key = 'fingerprint'").fetchall()
    except sqlite3.Error:
        return None
    found = set()
    for (value,) in values:
        with contextlib.suppress(ValueError, TypeError):
            found.add(json.loads(value))
    return found.pop() if len(found) == 1 and isinstance(next(iter(found)), str) else None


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
            for name in OWN_FILES:
                check_entry(folder / name)
            recorded: dict = {}
            with contextlib.suppress(Exception):
                loaded = yaml.safe_load(read_regular(plan_file, 1 << 24) or b"")
                recorded = loaded if isinstance(loaded, dict) else {}
            previous = recorded.get("fingerprint")
            if previous != plan_.fingerprint() and MARKER in entries and \
                    _study_fingerprint(folder / STUDY_FILE) == plan_.fingerprint():
                previous = plan_.fingerprint()   # tune.yaml lost or damaged: the study says
                replace_own(plan_file, dump_text(plain_json(plan_.describe())).encode())
            if previous is None:
                raise ConfigError("--out", f"{str(plan_file)!r} is missing or damaged and the "
                                  "folder's study is not of this tune; choose another --out"
                                  if MARKER in entries else f"{str(folder)!r} is a results "
                                  "folder of another udetask command; choose another --out")
            if previous != plan_.fingerprint():
                if changed := changed_input(recorded.get("inputs"), plan_.inputs):
                    raise ConfigError("--out", f"{str(folder)!r} holds this tune's study, its "
                                      f"trials run with another {changed!r} (its sha256 "
                                      "changed since); choose another --out")
                raise ConfigError("--out", f"{str(folder)!r} holds another tune (its config, "
                                  "params, plants, objectives or constraints differ); choose "
                                  "another --out")
            return folder
        replace_own(folder / MARKER, b"written by udetask tune\n")
        replace_own(plan_file, dump_text(plain_json(plan_.describe())).encode())
    return folder
