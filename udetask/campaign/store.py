"""A campaign's folder: one campaign at a time, its rows appended durably, resumed with trust
in nothing.

* **One process per folder.**  ``DIR/.campaign.lock`` is held with ``fcntl.flock`` for as long
  as the campaign runs (summary and report included); a second process is refused with one
  line naming the holder's pid, or waits for it with ``wait=True`` (``--wait``).  The kernel
  releases the lock when its process dies, so a killed campaign never blocks the next one.
* **The plan.**  ``DIR/campaign.yaml`` holds the plan and its fingerprint; a different campaign
  in the same folder is refused unless ``force``.
* **The rows.**  ``DIR/runs.jsonl`` receives each chunk's rows as it finishes (one JSON object
  per line, flushed and synced).  On resume every row is checked against the plan: its run
  index in range, its controller one the campaign runs, its seed and varied values those of
  the sample, each (run, controller) once, its status a string other than ``interrupted``
  (a run stopped before its end is not done).  A line that fails is moved
  (with the reason) to ``DIR/runs.rejected.jsonl`` and ``runs.jsonl`` is rewritten atomically
  with the valid rows, so those runs are computed again and nothing is thrown away.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from udetask.campaign.planning import CampaignPlan, identity
from udetask.campaign.sampling import sample_at
from udetask.errors import ConfigError
from udetask.results.folders import MARKER, atomic_text, check_out
from udetask.results.metrics import plain_json
from udetask.yamlsafe import dump_text

ROWS_FILE = "runs.jsonl"
REJECTED_FILE = "runs.rejected.jsonl"
PLAN_FILE = "campaign.yaml"
LOCK_FILE = ".campaign.lock"
#: the status of a run stopped before its end (Ctrl-C): not a finished run, computed again
INTERRUPTED = "interrupted"


class FolderBusyError(ConfigError):
    """Another process holds the campaign folder's lock."""


class FolderLock:
    """An exclusive ``flock`` on ``path`` (created if missing), holding this process's pid."""

    def __init__(self, path: Path, wait: bool = False,
                 on_wait: Callable[[str], None] | None = None) -> None:
        self.path = path
        self._fd: int | None = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self.holder()
                if not wait:
                    raise FolderBusyError("--out", f"{str(path.parent)!r} is in use by another "
                                          f"campaign (pid {holder}); wait for it to finish, "
                                          "pass --wait to queue behind it, or choose another "
                                          "--out") from None
                if on_wait is not None:
                    on_wait(holder)
                fcntl.flock(self._fd, fcntl.LOCK_EX)
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)
        except BaseException:
            self.release()
            raise

    def holder(self) -> str:
        """The pid written by the process holding the lock ("unknown" before it wrote it)."""
        with contextlib.suppress(OSError, ValueError):
            text = self.path.read_text().strip()
            return str(int(text))
        return "unknown"

    def release(self) -> None:
        """Unlock (for every copy of the descriptor a fork inherited) and close."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None


def _same(a: Any, b: Any) -> bool:
    """Equal as JSON (NaN equal to NaN, 1 and 1.0 apart only by type)."""
    return json.dumps(plain_json(a), sort_keys=True) == json.dumps(plain_json(b),
                                                                    sort_keys=True)


def check_row(row: Any, plan_: CampaignPlan) -> str:
    """Why ``row`` is not a finished run of ``plan_`` ("" when it is)."""
    if not isinstance(row, dict):
        return "damaged: not a JSON object"
    run, controller = row.get("run"), row.get("controller")
    if not isinstance(run, int) or isinstance(run, bool) or not 0 <= run < plan_.samples:
        return f"foreign: run index {run!r} is not in 0..{plan_.samples - 1}"
    if controller not in plan_.controllers:
        return f"foreign: controller {controller!r} is not one this campaign runs"
    if not isinstance(row.get("status"), str):
        return "damaged: no status"
    expected = identity(sample_at(plan_.campaign, plan_.joints, plan_.axes, run), controller)
    for key, value in expected.items():
        if key not in row or not _same(row[key], value):
            return f"foreign: {key} is {row.get(key)!r}, sample {run} has {value!r}"
    return ""


class Store:
    """A campaign's folder: locked, the plan written, the valid rows of a previous call read.

    ``rejected`` counts the rows dropped by reason kind (foreign, duplicate, damaged);
    :meth:`note` says it in one line.  :meth:`close` releases the folder."""

    def __init__(self, folder: str | Path, plan_: CampaignPlan, force: bool = False, *,
                 wait: bool = False, on_wait: Callable[[str], None] | None = None) -> None:
        self.folder = Path(folder)
        self.plan = plan_
        self.rejected: Counter[str] = Counter()
        created = self._prepare(force)
        try:
            self._lock = FolderLock(self.folder / LOCK_FILE, wait, on_wait)
        except FolderBusyError:
            raise
        except BaseException:
            if created:
                _remove_empty(self.folder)
            raise
        try:
            self._start(force)
            self.rows = self._read()
        except BaseException:
            self.close()
            raise

    def _prepare(self, force: bool) -> bool:
        """The refusals that need no lock; create the folder.  True if it was created."""
        try:
            present = self.folder.exists() or self.folder.is_symlink()
        except OSError:                           # a name too long: check_out says so
            present = False
        if present:
            # udetask's own folder, or one another campaign has just created (its lock alone)
            if self.folder.is_symlink() or _entries(self.folder) != {LOCK_FILE}:
                check_out(self.folder, True)      # refuses what is not udetask's
            return False
        check_out(self.folder, force)             # the path itself (cwd, home, parent, ...)
        self.folder.mkdir(parents=True, exist_ok=True)
        return True

    def _start(self, force: bool) -> None:
        """Under the lock: the same campaign resumes, another one is refused or started over
        (``force``), a new folder gets its marker and plan."""
        import yaml

        plan_file = self.folder / PLAN_FILE
        ours = (self.folder / MARKER).is_file()
        previous = None
        if ours and plan_file.is_file():
            with contextlib.suppress(Exception):
                previous = yaml.safe_load(plan_file.read_text()).get("fingerprint")
        fingerprint = self.plan.fingerprint()
        if previous is not None and previous != fingerprint and not force:
            raise ConfigError("--out", f"{str(self.folder)!r} holds another campaign (its "
                              "config, campaign section or controllers differ); choose another "
                              "--out, or pass --force to start this one over there")
        if ours and previous != fingerprint:
            if previous is None and not force:
                check_out(self.folder, False)     # a folder of another udetask command
            for entry in _entries(self.folder) - {LOCK_FILE}:   # ours: start over
                path = self.folder / entry
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path)
                else:
                    path.unlink()
        (self.folder / MARKER).write_text("written by udetask; --force may replace this "
                                          "folder\n")
        atomic_text(plan_file, dump_text(plain_json(self.plan.describe())))

    def _read(self) -> list[dict[str, Any]]:
        """The valid rows of ``runs.jsonl``; the others moved to ``runs.rejected.jsonl``."""
        path = self.folder / ROWS_FILE
        if not path.is_file():
            return []
        text = path.read_text(errors="replace")
        rows: list[dict[str, Any]] = []
        seen: set[tuple[int, str]] = set()
        dropped: list[dict[str, str]] = []
        for line in text.splitlines():
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                why = check_row(row, self.plan)
            except (ValueError, RecursionError):   # a line cut by a crash, or not JSON
                why = "damaged: not JSON"
            if not why and row["status"] == INTERRUPTED:
                why = "interrupted: the run did not finish"
            if not why and (row["run"], row["controller"]) in seen:
                why = "duplicate: this run is already in the file"
            if why:
                dropped.append({"reason": why, "line": line})
                self.rejected[why.split(":")[0]] += 1
                continue
            seen.add((row["run"], row["controller"]))
            rows.append(row)
        if dropped or (text and not text.endswith("\n")):
            if dropped:
                with open(self.folder / REJECTED_FILE, "a") as f:
                    for item in dropped:
                        f.write(json.dumps(item) + "\n")
                    f.flush()
                    os.fsync(f.fileno())
            atomic_text(path, "".join(json.dumps(plain_json(r)) + "\n" for r in rows))
        return rows

    def note(self) -> str:
        """One line on the rows dropped at resume ("" when none were)."""
        if not self.rejected:
            return ""
        kinds = ", ".join(f"{n} {kind}" for kind, n in sorted(self.rejected.items()))
        return (f"{self.folder / ROWS_FILE}: dropped {sum(self.rejected.values())} rows that "
                f"are not finished runs of this campaign ({kinds}); they are kept in "
                f"{self.folder / REJECTED_FILE} and those runs are computed again")

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Add finished rows durably."""
        with open(self.folder / ROWS_FILE, "a") as f:
            for row in rows:
                f.write(json.dumps(plain_json(row)) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def close(self) -> None:
        """Release the folder for another campaign."""
        lock = getattr(self, "_lock", None)
        if lock is not None:
            lock.release()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _entries(folder: Path) -> set[str]:
    try:
        return {p.name for p in folder.iterdir()}
    except OSError:
        return set()


def _remove_empty(folder: Path) -> None:
    """Undo the creation of ``folder`` when it holds only our lock file."""
    with contextlib.suppress(OSError):
        if _entries(folder) <= {LOCK_FILE}:
            (folder / LOCK_FILE).unlink(missing_ok=True)
            folder.rmdir()
