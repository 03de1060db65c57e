"""Results folders on disk: ``metrics.json``, ``timeseries.csv`` and ``config.yaml``.

A folder is written into a temporary sibling and renamed into place, so a reader sees either
no folder or a complete one.  Reading one back (:func:`load_run`) gives the same
:class:`SimResult` data, with the exact peaks taken from ``metrics.json``.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from udetask.errors import ConfigError, ResultsError, resolved_or_refused
from udetask.files import umask, write_atomic
from udetask.results.metrics import RunMetrics, plain_json
from udetask.results.result import CORE_COLUMNS, SimResult
from udetask.yamlsafe import dump_text

#: written into every results folder: ``--force`` replaces only folders that carry it
MARKER = ".udetask-results"
#: the first line of a run or compare folder's marker; the lines after it name every entry
#: udetask wrote there (a folder ends in ``/``), so ``--force`` deletes nothing else
MARKER_HEAD = "written by udetask; --force may replace this folder; it wrote:"


def marker_text(entries: list[str]) -> str:
    """The marker of a folder holding ``entries`` (relative paths, folders ending in ``/``)."""
    return "".join(f"{line}\n" for line in [MARKER_HEAD, *sorted(entries)])


def folder_entries(folder: Path, prefix: str = "") -> list[str]:
    """Every entry under ``folder`` as a relative path, folders ending in ``/``, symbolic
    links (never followed) in ``@``, a file followed by its size and modification time
    (``name<TAB>size<TAB>mtime_ns``: a file rewritten since is another file), the marker
    itself left out."""
    entries: list[str] = []
    with os.scandir(folder) as listing:
        for entry in listing:
            name = prefix + entry.name
            if entry.is_symlink():
                entries.append(name + "@")
            elif entry.is_dir(follow_symlinks=False):
                entries.append(name + "/")
                entries.extend(folder_entries(Path(entry.path), name + "/"))
            elif name != MARKER:
                seen = entry.stat(follow_symlinks=False)
                entries.append(f"{name}\t{seen.st_size}\t{seen.st_mtime_ns}")
    return entries


def write_markers(folder: Path) -> None:
    """Write the marker of every folder under ``folder`` that carries one, the deepest
    first, then of ``folder``: each names what it holds (what udetask wrote there), so a
    folder's marker sees its subfolders' markers as written."""
    inner = [Path(d) for d, _, files in os.walk(folder) if MARKER in files and Path(d) != folder]
    for path in [*sorted(inner, key=lambda p: -len(p.parts)), folder]:
        (path / MARKER).write_text(marker_text(folder_entries(path)))


def foreign_entry(folder: Path, contents: bool = True) -> str:
    """Why ``--force`` may not delete results folder ``folder`` ("" when every entry in it is
    one its marker says udetask wrote, and with ``contents`` unchanged since: its size and
    modification time)."""
    marker = folder / MARKER
    try:
        lines = marker.read_text().splitlines() if marker.is_file() and not \
            marker.is_symlink() else []
    except (OSError, UnicodeDecodeError):
        lines = []
    if not lines or lines[0] != MARKER_HEAD:
        return (f"{str(folder)!r} was written by a udetask that did not record its files, so "
                "--force cannot tell yours from its own; remove it yourself or choose another "
                "--out")
    written = set(lines[1:])
    if not contents:              # the names alone (a campaign's repair of its kept runs)
        written = {w.split("\t")[0] for w in written}
    for entry in sorted(folder_entries(folder)):
        if (entry if contents else entry.split("\t")[0]) not in written:
            name = entry.split("\t")[0].rstrip("/@")
            said = ("was changed since udetask wrote it" if entry.split("\t")[0] in
                    {w.split("\t")[0] for w in written} else "udetask did not write")
            return (f"{str(folder)!r} holds {name!r}, which {said}; move it away or choose "
                    "another --out")
    return ""


def check_out(folder: str | Path, force: bool = False, *, whole: bool = False,
              contents: bool = True) -> Path:
    """Refuse, before anything is simulated, an ``--out`` that cannot or must not be written.

    ``--force`` may replace only a folder udetask wrote (it carries :data:`MARKER`); never the
    working folder or one of its parents, the home folder, ``/``, a file, or an empty path.
    With ``whole`` (a run or compare folder, which ``--force`` replaces whole) every entry in
    it must be one udetask wrote (:func:`foreign_entry`).
    The nearest existing parent must be a folder where udetask can create the temporary
    sibling it writes into (tried: a folder such as ``/proc`` says writable and is not), and
    every name, that sibling's included, must fit the file system (``NAME_MAX``).
    """
    if str(folder).strip() == "":
        raise ConfigError("--out", "is an empty path; name a new folder, e.g. --out results/run1")
    folder = Path(folder).expanduser()
    try:
        return _check_out(folder, force, whole, contents)
    except OSError as exc:           # a name too long, a parent that is no folder, ...
        raise ConfigError("--out", f"cannot create {str(folder)!r} ({exc.strerror or exc}); "
                          "choose another --out") from None


def _check_out(folder: Path, force: bool, whole: bool = False, contents: bool = True) -> Path:
    """:func:`check_out` of a non-empty path (an :class:`OSError` is the caller's to say)."""
    try:
        cwd: Path | None = Path.cwd().resolve()
    except FileNotFoundError:        # the working folder was removed meanwhile
        if not folder.is_absolute():
            raise ConfigError("--out", f"{str(folder)!r} is relative to a working folder that "
                              "no longer exists; give an absolute --out or change to an "
                              "existing folder") from None
        cwd = None
    _check_names(folder)
    full = resolved_or_refused(folder, "--out")
    here = (cwd, *cwd.parents) if cwd is not None else ()
    if full == Path(full.anchor) or full == Path.home().resolve() or full in here:
        raise ConfigError("--out", f"{str(folder)!r} is the working folder, one of its parents, "
                          "the home folder or the root; name a new folder for the results")
    if why := _not_writable_there(folder, force):
        raise ConfigError("--out", why)
    if whole and force and folder.is_dir() and (why := foreign_entry(folder, contents)):
        raise ConfigError("--out", why)
    parent = full.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError("--out", f"cannot create {str(folder)!r}: {str(parent)!r} is not a "
                          "writable folder")
    # try it (a folder such as /proc says writable and is not): one created and removed
    os.rmdir(tempfile.mkdtemp(prefix=".udetask-probe-", dir=parent))
    return folder


def _not_writable_there(folder: Path, force: bool) -> str:
    """Why the results cannot go to ``folder`` itself as it is now ("" when they can: it does
    not exist, or ``force`` and udetask wrote it)."""
    if folder.is_symlink():
        return (f"{str(folder)!r} is a symbolic link; udetask writes only into a real folder: "
                "name one")
    if not folder.exists():
        return ""
    if not folder.is_dir():
        return f"{str(folder)!r} is a file, not a folder; choose another --out"
    if not (folder / MARKER).is_file():
        return (f"{str(folder)!r} exists and is not a udetask results folder; udetask replaces "
                "only folders it wrote: choose another --out")
    if not force:
        return f"{str(folder)!r} already exists; pass --force to replace it or choose another --out"
    return ""


#: what :func:`_beside` adds to a folder's name at most: ``-YYYYmmdd-HHMMSS-<pid>``
_BESIDE_SUFFIX = len("-20250101-000000-") + 10
#: what :func:`_partial_prefix` adds: ``.``, ``.partial-<pid>-`` and mkdtemp's 8 characters
_PARTIAL_EXTRA = len("..partial--") + 10 + 8


def _check_names(folder: Path) -> None:
    """Refuse a component of ``folder`` (or the longest name udetask derives from its last
    one) longer than the file system allows: ``OSError(ENAMETOOLONG)``."""
    anchor = Path(folder.absolute().anchor)
    parent = folder.absolute().parent
    while not parent.exists() and parent != anchor:
        parent = parent.parent
    try:
        limit = os.pathconf(parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    extra = max(_BESIDE_SUFFIX, _PARTIAL_EXTRA)
    for part in folder.parts[:-1]:
        if len(os.fsencode(part)) > limit:
            raise OSError(errno.ENAMETOOLONG, f"a folder name in it is longer than {limit} "
                          "bytes, the most this file system allows")
    if len(os.fsencode(folder.name)) + extra > limit:
        raise OSError(errno.ENAMETOOLONG, f"its name is longer than {limit - extra} bytes, the "
                      f"most udetask can write here (the file system allows {limit}, less the "
                      "suffix of its temporary folder)")


def _partial_prefix(folder: Path) -> str:
    """The name prefix of ``folder``'s temporary sibling (this process's pid in it)."""
    return f".{folder.name}.partial-{os.getpid()}-"


def _beside(folder: Path) -> Path:
    """Where the results go when another process created ``folder`` meanwhile."""
    return folder.with_name(f"{folder.name}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}")


def _clear_stale_partials(folder: Path) -> None:
    """Remove temporary folders of this ``folder`` left by processes that no longer run."""
    for stale in folder.parent.glob(f".{folder.name}.partial-*"):
        try:
            pid = int(stale.name.rsplit("-", 2)[-2])
            os.kill(pid, 0)
        except ProcessLookupError:
            if (stale / MARKER).is_file():
                shutil.rmtree(stale, ignore_errors=True)
        except (ValueError, IndexError, PermissionError, OSError):
            continue


def folder_mode() -> int:
    """The permissions of a new results folder: what ``mkdir`` gives, 0o777 less the umask
    (a temporary folder is created 0o700, unreadable to a group that shares the results)."""
    return 0o777 & ~umask()


def atomic_text(path: Path, text: str) -> None:
    """Write the file ``path`` whole or not at all (a temporary sibling renamed into place)."""
    write_atomic(path, text.encode())


#: the errors of a full, read-only or forbidden disk: one line for the user, not a traceback
_DISK_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES)


class AtomicFolder:
    """``with AtomicFolder(folder) as tmp:`` fills a temporary sibling ``tmp`` of ``folder``;
    on success it becomes ``folder`` and :attr:`written` says where the results are.

    A reader sees either no ``folder`` or a complete one; on an error (or Ctrl-C) the temporary
    folder is removed.  An existing ``folder`` is replaced only with ``force`` and only when
    udetask wrote it (:func:`check_out`; with ``checked`` the caller ran it before computing
    and it is not run again).  If another process created ``folder`` meanwhile (a results
    folder, an empty folder, a file or a link), nothing of its is touched: the results go
    beside it, under ``folder-<time>-<pid>``, and :attr:`written` names that folder.  The
    caller holds the answer: nothing module-wide is set.
    """

    def __init__(self, folder: str | Path, force: bool = False, *, checked: bool = False,
                 contents: bool = True
                 ) -> None:
        self.requested = folder
        self.force = force
        #: True when the caller ran :func:`check_out` before computing: a folder that appeared
        #: since is another process's, and the results go beside it instead of being refused
        self.checked = checked
        #: False: with ``force``, udetask's own files may be replaced even if changed since
        #: (a campaign repairing a kept run it found damaged); anything else still refuses
        self.contents = contents
        #: where the results are once the ``with`` block ended without an error
        self.written: Path | None = None
        self._folder = Path(folder)
        self._tmp: Path | None = None
        self._beside = False

    def __enter__(self) -> Path:
        if self.checked:
            folder = self._folder = Path(self.requested).expanduser()
            self._beside = bool(_not_writable_there(folder, self.force))
        else:
            folder = self._folder = check_out(self.requested, self.force, whole=True,
                                              contents=self.contents)
        folder.parent.mkdir(parents=True, exist_ok=True)
        _clear_stale_partials(folder)
        tmp = self._tmp = Path(tempfile.mkdtemp(prefix=_partial_prefix(folder),
                                                dir=folder.parent))
        try:
            os.chmod(tmp, folder_mode())
            (tmp / MARKER).write_text(marker_text([]))
        except BaseException as exc:
            self._fail(exc)
            raise
        return tmp

    def __exit__(self, kind: Any, exc: BaseException | None, tb: Any) -> bool:
        if exc is None:
            try:
                self.written = self._place()
            except BaseException as failed:
                self._fail(failed)
                raise
            return False
        self._fail(exc)
        return False

    def _place(self) -> Path:
        """Rename the filled temporary folder into place (or beside it); returns where."""
        folder, tmp = self._folder, self._tmp
        assert tmp is not None
        write_markers(tmp)                 # what udetask wrote: all --force may delete
        if not self._beside:
            if self.force and not folder.is_symlink() and (folder / MARKER).is_file():
                if foreign_entry(folder, self.contents):   # added meanwhile: keep it
                    beside = _beside(folder)
                    _rename_no_replace(tmp, beside)
                    return beside
                shutil.rmtree(folder)
            try:
                _rename_no_replace(tmp, folder)
                return folder
            except OSError:       # created meanwhile (a folder, a file, a link): not ours
                pass
        beside = _beside(folder)
        _rename_no_replace(tmp, beside)
        return beside

    def _fail(self, exc: BaseException) -> None:
        """Remove the temporary folder; a full or read-only disk becomes one
        :class:`ConfigError` naming the folder (anything else propagates as it is)."""
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
        if isinstance(exc, OSError) and exc.errno in _DISK_ERRNOS:
            raise ConfigError(str(self._folder), f"could not be written ({exc.strerror}); "
                              "nothing was kept there: free space or choose another --out"
                              ) from None


def atomic_folder(folder: str | Path, force: bool = False, *, checked: bool = False
                  ) -> AtomicFolder:
    """:class:`AtomicFolder` of ``folder``: ``with atomic_folder(out) as tmp: ...``."""
    return AtomicFolder(folder, force, checked=checked)


def _rename_no_replace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``, failing (``OSError``) when ``dst`` exists in any form, an
    empty folder included (which a plain ``rename`` would replace).  Linux: ``renameat2``
    with ``RENAME_NOREPLACE``, atomic; elsewhere: a check, then ``rename``."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = getattr(libc, "renameat2", None)
        if renameat2 is not None:
            at_fdcwd, rename_noreplace = -100, 1
            if renameat2(at_fdcwd, os.fsencode(src), at_fdcwd, os.fsencode(dst),
                         rename_noreplace) == 0:
                return
            code = ctypes.get_errno()
            if code not in (errno.ENOSYS, errno.EINVAL):   # EINVAL: a file system without it
                raise OSError(code, os.strerror(code), str(dst))
    if os.path.lexists(dst):
        raise FileExistsError(errno.EEXIST, "exists", str(dst))
    os.rename(src, dst)


@dataclass(frozen=True)
class WrittenRun:
    """What :func:`write_run` did: the folder the run is in (the one asked for, or one
    beside it when another process created that meanwhile) and the run's metrics."""

    folder: Path
    metrics: RunMetrics


def csv_rows(block: np.ndarray) -> str:
    """The rows of ``block`` as ``numpy.savetxt(fh, block, delimiter=",", fmt="%.10g")``
    writes them, character for character, in one formatting call instead of one per row
    (savetxt took 60-80 ms of a 1 s ``udetask run`` for 2001 rows of 25 columns)."""
    if block.size == 0:
        return ""
    rows, cols = block.shape
    return (",".join(["%.10g"] * cols) + "\n") * rows % tuple(block.ravel().tolist())


def write_run_files(folder: Path, result: SimResult, config: dict[str, Any],
                    extra: dict[str, Any] | None = None) -> RunMetrics:
    """Write the three files of one run into an existing ``folder``; return its metrics."""
    (folder / MARKER).write_text(marker_text([]))   # (its entries: written when placed)
    with open(folder / "timeseries.csv", "w") as fh:   # streamed: no copy of the whole run
        for header, block in result.row_blocks(rows=2048):
            if header is not None:
                fh.write(",".join(header) + "\n")
            fh.write(csv_rows(block))
    (folder / "config.yaml").write_text(dump_text(config))
    metrics = result.metrics()
    if extra:
        metrics = metrics.replace(extra={**metrics.extra, **extra})
    (folder / "metrics.json").write_text(json.dumps(metrics.to_json(), indent=2,
                                                    allow_nan=False))
    return metrics


def write_run(folder: str | Path, result: SimResult, config: dict[str, Any], *,
              force: bool = False, extra: dict[str, Any] | None = None,
              checked: bool = False, contents: bool = True) -> WrittenRun:
    """Write a whole results folder atomically (see the module docstring); return where it
    went and its metrics, so callers print them from memory.  ``checked``: the caller ran
    :func:`check_out` before the run; ``contents`` (see :class:`AtomicFolder`)."""
    target = AtomicFolder(folder, force, checked=checked, contents=contents)
    with target as tmp:
        metrics = write_run_files(tmp, result, config, extra)
    assert target.written is not None
    return WrittenRun(target.written, metrics)


def load_run(folder: str | Path) -> SimResult:
    """Read a results folder written by :func:`write_run`.

    Raises :class:`ResultsError` naming the file when one is missing, truncated or corrupt.
    """
    folder = Path(folder)
    mfile, tfile = folder / "metrics.json", folder / "timeseries.csv"
    for f in (mfile, tfile):
        if not f.is_file():
            runs = sorted(p.name for p in folder.iterdir() if (p / "metrics.json").is_file()) \
                if (folder / "comparison.json").is_file() else []
            if runs:       # a compare's folder: its runs are the folders inside
                raise ResultsError(str(folder), "is a comparison's folder; give one of its runs: "
                                   + ", ".join(repr(str(folder / name)) for name in runs))
            raise ResultsError(str(folder), f"is not a results folder ({f.name} is missing); "
                               "give the --out folder of a run")
    try:
        metrics = RunMetrics.from_json(json.loads(mfile.read_text()))
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise ResultsError(str(mfile), f"is corrupt or not udetask's ({type(exc).__name__}: "
                           f"{exc}); re-run the config to write it again") from None
    try:
        with open(tfile) as fh:
            header = fh.readline().strip().split(",")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # "input contained no data": checked below
            table = np.loadtxt(tfile, delimiter=",", skiprows=1, ndmin=2)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ResultsError(str(tfile), f"cannot be read ({exc}); re-run the config") from None
    if table.size == 0:
        table = np.zeros((0, len(header)))
    if header[:1] != ["t"] or table.shape[1] != len(header):
        raise ResultsError(str(tfile), "has a header that does not match its rows; re-run "
                           "the config")
    series: dict[str, list[int]] = {}
    for j, name in enumerate(header[1:], start=1):
        base = name.rsplit("_", 1)[0]
        series.setdefault(base, []).append(j)
    missing = [c for c in ("q", "y", "yd", "bound_lower", "bound_upper", "tau_cmd",
                           "tau_applied") if c not in series]
    if missing:
        raise ResultsError(str(tfile), f"lacks the columns {', '.join(missing)}; re-run the "
                           "config")
    m = metrics
    return SimResult(
        time=table[:, 0], series={k: table[:, idx] for k, idx in series.items()},
        axis_names=list(m.axes), joint_names=list(m.joints),
        torque_limit=np.asarray(m.torque_limit, float), controller=m.controller,
        controller_label=str(m.extra.get("controller_label", "")),
        controller_color=str(m.extra.get("controller_color", "")),
        status=m.status, reason=m.reason, t_end=m.t_end, wall_time_s=m.wall_time_s,
        settings={"dt": m.dt, "log_interval": m.log_interval, "duration": m.duration,
                  "max_error_after": m.max_error_after},
        peaks={"tau_commanded_max": np.asarray(m.tau_commanded_max),
               "tau_applied_max": np.asarray(m.tau_applied_max),
               "saturated_fraction": np.asarray(m.saturated_fraction)},
        warnings=list(m.warnings))
    # the limits themselves are not in metrics.json: a loaded result reports the counts there


#: how far a recorded output may lie from the one its recorded joint angles give, m (the
#: log's 10 significant digits on angles of some tens of radians: about 1e-8 m)
REPLAY_TOLERANCE = 1e-6
#: the relative error of a value the log writes (``%.10g``), with a margin of two
LOG_DIGITS_ERROR = 1e-10


def check_replay(result: SimResult, robot: Any, folder: Path) -> None:
    """Refuse (a :class:`ResultsError` naming ``timeseries.csv``) a loaded run that cannot be
    the recorded run of ``robot``: joint columns not the arm's, a time that is not finite
    and increasing, a non-finite state, output or bound, or an output y that the row's joint
    angles do not give (columns swapped or edited, another arm's log)."""
    tfile = str(Path(folder) / "timeseries.csv")
    q, t = result.series["q"], result.time
    if q.shape[1] != robot.n or result.series["y"].shape[1] != robot.m:
        raise ResultsError(tfile, f"holds {q.shape[1]} joint and {result.series['y'].shape[1]} "
                           f"output columns, and the arm of config.yaml has {robot.n} joints "
                           f"and {robot.m} task axes: the files are of different runs; re-run "
                           "the config")
    for name in ("q", "dq", "y", "yd", "bound_lower", "bound_upper"):
        values = result.series.get(name)
        if values is not None and not np.isfinite(values).all():
            row = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
            raise ResultsError(tfile, f"holds a value that is not finite in {name} (row "
                               f"{row + 1}); re-run the config")
    if not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
        raise ResultsError(tfile, "has times that are not finite and increasing; re-run the "
                           "config")
    model = robot.model       # the arm's reach bounds what a rounded angle moves the tip
    reach = sum(float(np.linalg.norm(p.translation)) for p in model.jointPlacements) + \
        max((float(np.linalg.norm(f.placement.translation)) for f in model.frames), default=0)
    for k in range(t.size):
        y = robot.task_position(robot.configuration(q[k]))
        gap = float(np.max(np.abs(y - result.series["y"][k])))
        # the log's 10 digits: each angle off by up to 5e-11 of itself (a continuous joint
        # wound thousands of turns), each moving the tip by up to reach x that
        rounding = LOG_DIGITS_ERROR * robot.n * float(np.max(np.abs(q[k]))) * reach
        if not gap <= REPLAY_TOLERANCE * (1.0 + float(np.max(np.abs(y)))) + rounding:
            raise ResultsError(tfile, f"row {k + 1} (t={t[k]:g}): its output y is not the one "
                               f"its joint angles give on the arm of config.yaml ({gap:.3g} m "
                               "apart): an edited log or another run's; re-run the config")


__all__ = ["CORE_COLUMNS", "AtomicFolder", "WrittenRun", "atomic_folder", "atomic_text",
           "check_replay", "load_run", "plain_json", "write_run", "write_run_files"]
