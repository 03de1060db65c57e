"""A campaign's folder: one campaign at a time, its rows appended durably, resumed with trust
in nothing.

* **One process per folder.**  ``DIR/.campaign.lock`` is held with ``fcntl.flock`` for as long
  as the campaign runs (summary and report included); a second process is refused with one
  line naming the holder's pid, or waits for it with ``wait=True`` (``--wait``).  The kernel
  releases the lock when its process dies, so a killed campaign never blocks the next one.
* **The plan.**  ``DIR/campaign.yaml`` holds the plan, its fingerprint and the sha256 of the
  files the runs read (the URDF, data references); a different campaign in the same folder,
  or this one after such a file changed, is refused unless ``force``.  ``force`` removes
  only what udetask wrote there: an entry it did not write is named and nothing is removed.
* **Nothing written through a link.**  Every entry udetask writes in the folder must be what
  it writes there (a regular file, ``runs/`` a real folder): a symbolic link, a FIFO or a
  folder in its place is refused in one line naming it.  Files are appended to with
  ``O_NOFOLLOW`` and replaced through a temporary file of a unique name.
* **The rows.**  ``DIR/runs.jsonl`` receives each chunk's rows as it finishes (one JSON object
  per line, flushed and synced), each carrying the plan's fingerprint (``_plan``) and the
  sha256 of its own text (``_sha256``).  On resume every row is checked against the plan: its
  run index in range, its controller one the campaign runs, its seed and varied values those
  of the sample, its fingerprint the plan's, each (run, controller) once, its status a
  finished one (a run stopped before its end, ``interrupted``, is not done), its columns
  exactly those of a row (:func:`schema_problem`: known statuses, numbers where metrics are)
  and its text as written.  A line that fails is moved (with the reason) to
  ``DIR/runs.rejected.jsonl`` and ``runs.jsonl`` is rewritten atomically with the valid rows,
  so those runs are computed again and nothing is thrown away.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from udetask.campaign.planning import CampaignPlan, changed_input, identity
from udetask.campaign.report import (
    FIGURES,
    KEPT,
    REPORT,
    RUN_FILES,
    SUMMARY_CSV,
    SUMMARY_PARQUET,
    append_own,
    check_entry,
    foreign_in_run,
    open_own,
    replace_own,
)
from udetask.campaign.sampling import sample_at
from udetask.errors import ConfigError
from udetask.files import MOVE_IT, read_regular
from udetask.results.folders import MARKER, check_out
from udetask.results.metrics import STATUSES, plain_json
from udetask.yamlsafe import dump_text

ROWS_FILE = "runs.jsonl"
REJECTED_FILE = "runs.rejected.jsonl"
PLAN_FILE = "campaign.yaml"
LOCK_FILE = ".campaign.lock"
#: the status of a run stopped before its end (Ctrl-C): not a finished run, computed again
INTERRUPTED = "interrupted"
#: the columns of a row on disk only: the plan's fingerprint and the sha256 of the row's text
PLAN_KEY, SHA_KEY = "_plan", "_sha256"
#: the files udetask writes in a campaign's folder (``runs/`` aside), and those of the folder
#: of another udetask command (``udetask run``) that ``--force`` may replace
OWN_FILES = frozenset({MARKER, PLAN_FILE, ROWS_FILE, REJECTED_FILE, SUMMARY_CSV,
                       SUMMARY_PARQUET, REPORT, *FIGURES})
RUN_FOLDER_FILES = frozenset({*RUN_FILES, "fig1_outputs.png", "fig2_errors.png",
                              "fig3_inputs.png", "fig4_disturbance.png"})
#: a temporary file of :func:`udetask.files.write_atomic` left by a crash (or an older
#: udetask's ``.summary.parquet.tmp``)
_TEMPORARY = re.compile(r"^\.(?P<name>.+)-[A-Za-z0-9_]{8}\.tmp$|^\.summary\.parquet\.tmp$")


class FolderBusyError(ConfigError):
    """Another process holds the campaign folder's lock."""


class FolderLock:
    """An exclusive ``flock`` on ``path`` (created if missing), holding this process's pid."""

    def __init__(self, path: Path, wait: bool = False,
                 on_wait: Callable[[str], None] | None = None) -> None:
        self.path = path
        # never through a link, never a FIFO or a file with other names (it is truncated)
        self._fd: int | None = open_own(path, os.O_RDWR | os.O_CREAT)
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
            held = os.pread(self._fd, 64, 0)
            if held.strip() and not held.strip().isdigit():    # a pid, or nothing yet
                raise ConfigError("--out", f"{str(path)!r} holds something udetask did not "
                                  f"write (not a pid); {MOVE_IT}")
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)
        except BaseException:
            self.release()
            raise

    def holder(self) -> str:
        """The pid written by the process holding the lock ("unknown" before it wrote it)."""
        with contextlib.suppress(OSError, ValueError, TypeError):
            text = os.pread(self._fd, 64, 0).decode().strip()   # the file this lock opened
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


# ----------------------------------------------------------------------------- a row's schema
#: the statuses of a row: a simulated run's (a stopped one, ``interrupted``, is not done), a
#: sample the config refuses (``invalid``) and a run that raised (``error``)
ROW_STATUSES = (*(s for s in STATUSES if s != INTERRUPTED), "invalid", "error")
#: the columns of a simulated run (:func:`~udetask.campaign.planning.row_of`) by kind; a vector
#: metric has one column per task axis or joint, named after it
_TEXT = ("reason", "engine")
_COUNTS = ("samples", "constraint_violations", "warnings", "joint_limit_position_samples",
           "joint_limit_velocity_samples")
_NUMBERS = ("t_end", "min_constraint_margin", "wall_time_s", "max_local_error")
_PER_AXIS = ("rms_error", "max_error")
_PER_AXIS_OPTIONAL = ("disturbance_estimate_rms_error", "disturbance_rms")
_PER_JOINT = ("tau_commanded_max", "tau_applied_max", "saturated_fraction")
_CONTROL = "control_"


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _kind_problem(kind: str, v: Any) -> str:
    """What is wrong with value ``v`` of a column of ``kind`` ("" when nothing)."""
    if kind == "text":
        return "" if isinstance(v, str) else "is not text"
    if kind == "count":
        return "" if isinstance(v, int) and not isinstance(v, bool) and v >= 0 \
            else "is not a whole number >= 0"
    if kind == "seconds":
        return "" if _number(v) and 0 <= v < float("inf") else "is not a duration in seconds"
    if kind == "control":
        if v is None or isinstance(v, str) or _number(v):
            return ""
        return "" if isinstance(v, list) and all(x is None or _number(x) for x in v) \
            else "is not a control setting"
    return "" if v is None or _number(v) else "is not a number"


def _suffixes(columns: Any, metric: str) -> set[str]:
    return {c[len(metric) + 1:] for c in columns if c.startswith(metric + "_")}


def schema_problem(row: dict[str, Any], identity_keys: Any) -> str:
    """Why the columns of ``row`` besides its identity (``identity_keys``) are not those of a
    row udetask writes ("" when they are): a known status; for a simulated run exactly the
    metric columns of :func:`~udetask.campaign.planning.row_of` (one per axis for each
    per-axis metric, one per joint for each per-joint one, the same axes and joints for
    all), numbers where metrics are; for an invalid or failed run only its reason."""
    status = row.get("status")
    if status not in ROW_STATUSES:
        return f"damaged: status {status!r} is not one udetask writes"
    rest = {k: v for k, v in row.items() if k not in identity_keys}
    kinds: dict[str, str] = {"status": "text", "reason": "text", "run_wall_s": "seconds"}
    if status not in ("invalid", "error"):
        kinds.update({k: "text" for k in _TEXT})
        kinds.update({k: "count" for k in _COUNTS})
        kinds.update({k: "number" for k in _NUMBERS})
        axes, joints = _suffixes(rest, "rms_error"), _suffixes(rest, "tau_applied_max")
        optional = [m for m in _PER_AXIS_OPTIONAL if _suffixes(rest, m)]
        for names, metrics in ((axes, (*_PER_AXIS, *optional)), (joints, _PER_JOINT)):
            kinds.update({f"{m}_{name}": "number" for m in metrics for name in names})
        if not axes or not joints:
            return "damaged: no rms_error_<axis> or tau_applied_max_<joint> columns"
        kinds.update({k: "control" for k in rest if k.startswith(_CONTROL)})
    for key in kinds:
        if key not in rest:
            return f"damaged: the column {key!r} is missing"
    for key in rest:
        if key not in kinds:
            return f"damaged: the column {key!r} is not one of a campaign's row"
    for key, kind in kinds.items():
        if why := _kind_problem(kind, rest[key]):
            return f"damaged: {key} is {rest[key]!r}, which {why}"
    return ""


def encode(row: dict[str, Any], fingerprint: str) -> str:
    """The line of ``row`` in ``runs.jsonl``: its columns, the plan's fingerprint, and the
    sha256 of that text (so a line edited afterwards is known)."""
    body = {**plain_json({k: v for k, v in row.items() if k not in (PLAN_KEY, SHA_KEY)}),
            PLAN_KEY: fingerprint}
    text = json.dumps(body)
    return json.dumps({**body, SHA_KEY: hashlib.sha256(text.encode()).hexdigest()})


def _text_changed(row: dict[str, Any]) -> bool:
    body = {k: v for k, v in row.items() if k != SHA_KEY}
    return hashlib.sha256(json.dumps(body).encode()).hexdigest() != row.get(SHA_KEY)


def check_row(row: Any, plan_: CampaignPlan, fingerprint: str | None = None) -> str:
    """Why ``row`` (a line of ``runs.jsonl``, read back) is not a finished run of ``plan_``
    ("" when it is).  ``fingerprint``: ``plan_.fingerprint()``, when the caller has it."""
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
    fingerprint = fingerprint or plan_.fingerprint()
    if row.get(PLAN_KEY) != fingerprint:
        mark = row.get(PLAN_KEY)
        return ("foreign: computed for another plan (its fingerprint "
                f"{str(mark)[:12]!r}, this campaign's {fingerprint[:12]!r}): another config, "
                "campaign or input file" if mark is not None else
                "foreign: it carries no plan fingerprint (not written by this campaign)")
    if row["status"] == INTERRUPTED:
        return "interrupted: the run did not finish"
    if why := schema_problem(row, {*expected, PLAN_KEY, SHA_KEY}):
        return why
    if _text_changed(row):
        return "damaged: its text changed after udetask wrote it (its sha256 differs)"
    return ""


# ----------------------------------------------------------------------------- the folder
class Store:
    """A campaign's folder: locked, the plan written, the valid rows of a previous call read.

    ``rejected`` counts the rows dropped by reason kind (foreign, duplicate, damaged,
    interrupted); :meth:`note` says it in one line.  :meth:`close` releases the folder."""

    def __init__(self, folder: str | Path, plan_: CampaignPlan, force: bool = False, *,
                 wait: bool = False, on_wait: Callable[[str], None] | None = None) -> None:
        self.folder = Path(folder)
        self.plan = plan_
        self.fingerprint = plan_.fingerprint()
        #: the fingerprint of the same campaign with the run count (and keep) recorded in
        #: the folder, when that is all that changed: its rows are taken, stamped again
        self.resized_from: str | None = None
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

    def _audit(self) -> None:
        """Refuse (one line naming it) an entry udetask writes here that is not what it
        writes: a link, a folder or a FIFO where a file goes, ``runs/`` or a kept run's
        folder that is not a real folder.  Nothing is written through any of them."""
        for name in sorted(OWN_FILES):
            check_entry(self.folder / name, single=name in (ROWS_FILE, REJECTED_FILE))
        kept = self.folder / KEPT
        if check_entry(kept, "folder"):
            for path in sorted(kept.iterdir()):
                if re.match(r"\d{5}-", path.name):
                    check_entry(path, "folder")

    def _foreign(self) -> str:
        """The first entry of the folder udetask did not write ("" when none): what
        ``--force`` would otherwise remove."""
        for name in sorted(_entries(self.folder) - {LOCK_FILE}):
            path = self.folder / name
            if name == KEPT:
                if not _real(path, "folder"):
                    return name
                for run in sorted(path.iterdir()):
                    if not _real(run, "folder"):
                        return f"{name}/{run.name}"
                    inside = _entries(run)
                    if not inside and re.match(r"\..+\.partial-\d+-", run.name):
                        continue                  # a temporary folder of a killed write
                    if MARKER not in inside:
                        return f"{name}/{run.name}"
                    if other := foreign_in_run(run):
                        return f"{name}/{run.name}/{other}"
            elif not (name in OWN_FILES or name in RUN_FOLDER_FILES or _TEMPORARY.match(name)) \
                    or not _real(path, "file"):
                return name
        return ""

    def _start_over(self) -> None:
        """``force``: remove what udetask wrote here, after refusing (one line, nothing
        removed) when the folder holds anything else."""
        if foreign := self._foreign():
            raise ConfigError("--out", f"{str(self.folder)!r} holds {foreign!r}, which udetask "
                              f"did not write; {MOVE_IT}")
        for entry in _entries(self.folder) - {LOCK_FILE}:
            path = self.folder / entry
            if entry == KEPT:
                shutil.rmtree(path)
            else:
                path.unlink()

    def _start(self, force: bool) -> None:
        """Under the lock: the same campaign resumes, another one (or this one after a file
        its runs read changed) is refused or started over (``force``), a new folder gets its
        marker and plan."""
        import yaml

        self._audit()
        plan_file = self.folder / PLAN_FILE
        ours = check_entry(self.folder / MARKER)
        previous: dict[str, Any] = {}
        if ours and check_entry(plan_file):
            with contextlib.suppress(Exception):
                loaded = yaml.safe_load(read_regular(plan_file, 1 << 24) or b"")
                previous = loaded if isinstance(loaded, dict) else {}
        before = previous.get("fingerprint")
        if ours and before != self.fingerprint and self._rows_of_this_plan():
            before = self.fingerprint   # campaign.yaml lost or damaged: the rows say whose
        elif ours and before is not None and before != self.fingerprint and \
                before == self._resized(previous.get("campaign")):
            self.resized_from = before  # more (or fewer) runs, or another keep: resumed
            before = self.fingerprint
        elif ours and before is None and not force and check_entry(self.folder / ROWS_FILE,
                                                                   single=True):
            raise ConfigError("--out", f"{str(plan_file)!r} is missing or damaged and no row of "
                              f"{ROWS_FILE} is of this campaign; choose another --out, or pass "
                              "--force to start this campaign over there")
        if before is not None and before != self.fingerprint and not force:
            changed = changed_input(previous.get("inputs"), self.plan.inputs)
            if changed:
                raise ConfigError("--out", f"{str(self.folder)!r} holds runs of this campaign "
                                  f"computed with another {changed!r} (its sha256 changed "
                                  "since); choose another --out, or pass --force to start the "
                                  "campaign over there")
            raise ConfigError("--out", f"{str(self.folder)!r} holds another campaign (its "
                              "config, campaign section or controllers differ); choose another "
                              "--out, or pass --force to start this one over there")
        if ours and before != self.fingerprint:
            if before is None and not force:
                check_out(self.folder, False)     # a folder of another udetask command
            self._start_over()
            ours = False
        if not ours:
            replace_own(self.folder / MARKER, b"written by udetask; --force may replace this "
                        b"folder\n")
        replace_own(plan_file, dump_text(plain_json(self.plan.describe())).encode())

    def _resized(self, recorded: Any) -> str | None:
        """This plan's fingerprint with the run count and ``keep`` of the ``campaign``
        section a folder recorded (None when it recorded none): equal to the folder's
        fingerprint when nothing else changed.  Sample i depends on the seed and i alone
        (and on its grid point, i // runs: each row's values are checked when read, so a
        row of a grid point that moved is computed again)."""
        if not isinstance(recorded, dict) or "runs" not in recorded or "keep" not in recorded:
            return None
        section = self.plan.campaign.model_dump(mode="json")
        return self.plan.fingerprint({**section, "runs": recorded["runs"],
                                      "keep": recorded["keep"]})

    def _rows_of_this_plan(self) -> bool:
        """Whether ``runs.jsonl`` holds a line stamped with this plan's fingerprint (each row
        is checked when read: its plan, its sha256, its schema)."""
        path = self.folder / ROWS_FILE
        data = read_regular(path, 1 << 40) if check_entry(path, single=True) else None
        return bool(data) and f'"{PLAN_KEY}": "{self.fingerprint}"'.encode() in data

    def _read(self) -> list[dict[str, Any]]:
        """The valid rows of ``runs.jsonl``; the others moved to ``runs.rejected.jsonl``."""
        path = self.folder / ROWS_FILE
        data = read_regular(path, 1 << 40) if check_entry(path, single=True) else None
        if data is None:
            return []
        rows: list[dict[str, Any]] = []
        seen: set[tuple[int, str]] = set()
        dropped: list[dict[str, str]] = []
        restamped = False
        for raw in data.splitlines():
            if not raw.strip():
                continue
            try:
                line = raw.decode()
            except UnicodeDecodeError:     # kept byte for byte in the rejected file
                dropped.append({"reason": "damaged: not UTF-8 text",
                                "line_base64": base64.b64encode(raw).decode()})
                self.rejected["damaged"] += 1
                continue
            try:
                row = json.loads(line)
                why = check_row(row, self.plan, self.fingerprint)
                if why and self.resized_from is not None and isinstance(row, dict) and \
                        row.get(PLAN_KEY) == self.resized_from:
                    why = check_row(row, self.plan, self.resized_from)   # (stamped again)
                    restamped = restamped or not why
            except (ValueError, RecursionError):   # a line cut by a crash, or not JSON
                why = "damaged: not JSON"
            if not why and (row["run"], row["controller"]) in seen:
                why = "duplicate: this run is already in the file"
            if why:
                dropped.append({"reason": why, "line": line})
                self.rejected[why.split(":")[0]] += 1
                continue
            seen.add((row["run"], row["controller"]))
            rows.append({k: v for k, v in row.items() if k not in (PLAN_KEY, SHA_KEY)})
        if dropped or restamped or (data and not data.endswith(b"\n")):
            if dropped:
                append_own(self.folder / REJECTED_FILE,
                           "".join(json.dumps(item) + "\n" for item in dropped).encode())
            replace_own(path, self._lines(rows))
        return rows

    def _lines(self, rows: list[dict[str, Any]]) -> bytes:
        return "".join(encode(r, self.fingerprint) + "\n" for r in rows).encode()

    def note(self) -> str:
        """One line on the rows dropped at resume ("" when none were)."""
        if not self.rejected:
            return ""
        kinds = ", ".join(f"{n} {kind}" for kind, n in sorted(self.rejected.items()))
        return (f"{self.folder / ROWS_FILE}: dropped {sum(self.rejected.values())} rows that "
                f"are not finished runs of this campaign ({kinds}); they are kept in "
                f"{self.folder / REJECTED_FILE} and those runs are computed again"
                + (" (of a duplicate, the first copy is kept)" if "duplicate" in self.rejected
                   else ""))

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Add finished rows durably (never through a link)."""
        if rows:
            append_own(self.folder / ROWS_FILE, self._lines(rows))

    def close(self) -> None:
        """Release the folder for another campaign."""
        lock = getattr(self, "_lock", None)
        if lock is not None:
            lock.release()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _real(path: Path, kind: str) -> bool:
    """``path`` is a regular file (``kind`` "file") or a real folder, not a link."""
    try:
        check_entry(path, kind)
    except ConfigError:
        return False
    return True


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
