"""Results folders on disk: ``metrics.json``, ``timeseries.csv`` and ``config.yaml``.

A folder is written into a temporary sibling and renamed into place, so a reader sees either
no folder or a complete one.  Reading one back (:func:`load_run`) gives the same
:class:`SimResult` data, with the exact peaks taken from ``metrics.json``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from udetask.errors import ConfigError, ResultsError
from udetask.results.metrics import RunMetrics, plain_json
from udetask.results.result import CORE_COLUMNS, SimResult

#: written into every results folder: ``--force`` replaces only folders that carry it
MARKER = ".udetask-results"


def check_out(folder: str | Path, force: bool = False) -> Path:
    """Refuse, before anything is simulated, an ``--out`` that cannot or must not be written.

    ``--force`` may replace only a folder udetask wrote (it carries :data:`MARKER`); never the
    working folder or one of its parents, the home folder, ``/``, a file, or an empty path.
    The nearest existing parent must be a writable folder.
    """
    if str(folder).strip() == "":
        raise ConfigError("--out", "is an empty path; name a new folder, e.g. --out results/run1")
    folder = Path(folder).expanduser()
    full = folder.resolve()
    cwd = Path.cwd().resolve()
    if full == Path(full.anchor) or full == Path.home().resolve() or full in (cwd, *cwd.parents):
        raise ConfigError("--out", f"{str(folder)!r} is the working folder, one of its parents, "
                          "the home folder or the root; name a new folder for the results")
    if folder.is_symlink():
        raise ConfigError("--out", f"{str(folder)!r} is a symbolic link; udetask writes only "
                          "into a real folder: name one")
    if full.exists():
        if not full.is_dir():
            raise ConfigError("--out", f"{str(folder)!r} is a file, not a folder; choose another "
                              "--out")
        if not (full / MARKER).is_file():
            raise ConfigError("--out", f"{str(folder)!r} exists and is not a udetask results "
                              "folder; udetask replaces only folders it wrote: choose another "
                              "--out")
        if not force:
            raise ConfigError("--out", f"{str(folder)!r} already exists; pass --force to "
                              "replace it or choose another --out")
    parent = full.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError("--out", f"cannot create {str(folder)!r}: {str(parent)!r} is not a "
                          "writable folder")
    return folder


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


def _umask() -> int:
    """The process's umask (read from /proc on Linux, where reading it changes nothing)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)          # elsewhere: the only portable way is to set it and back
    os.umask(mask)
    return mask


def folder_mode() -> int:
    """The permissions of a new results folder: what ``mkdir`` gives, 0o777 less the umask
    (a temporary folder is created 0o700, unreadable to a group that shares the results)."""
    return 0o777 & ~_umask()


def atomic_text(path: Path, text: str) -> None:
    """Write the file ``path`` whole or not at all (a temporary sibling renamed into place)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


#: the errors of a full, read-only or forbidden disk: one line for the user, not a traceback
_DISK_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES)


class AtomicFolder:
    """``with AtomicFolder(folder) as tmp:`` fills a temporary sibling ``tmp`` of ``folder``;
    on success it becomes ``folder`` and :attr:`written` says where the results are.

    A reader sees either no ``folder`` or a complete one; on an error (or Ctrl-C) the temporary
    folder is removed.  An existing ``folder`` is replaced only with ``force`` and only when
    udetask wrote it (:func:`check_out`).  If another process created ``folder`` meanwhile,
    nothing of its is touched: the results go beside it, under ``folder-<time>-<pid>``, and
    :attr:`written` names that folder.  The caller holds the answer: nothing module-wide is
    set.
    """

    def __init__(self, folder: str | Path, force: bool = False) -> None:
        self.requested = folder
        self.force = force
        #: where the results are once the ``with`` block ended without an error
        self.written: Path | None = None
        self._folder = Path(folder)
        self._tmp: Path | None = None

    def __enter__(self) -> Path:
        folder = self._folder = check_out(self.requested, self.force)
        folder.parent.mkdir(parents=True, exist_ok=True)
        _clear_stale_partials(folder)
        tmp = self._tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.partial-{os.getpid()}-",
                                                dir=folder.parent))
        try:
            os.chmod(tmp, folder_mode())
            (tmp / MARKER).write_text("written by udetask; --force may replace this folder\n")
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
        if self.force and (folder / MARKER).is_file():
            shutil.rmtree(folder)
        try:
            os.rename(tmp, folder)          # refuses to replace a folder with content
        except OSError:
            beside = folder.with_name(f"{folder.name}-{time.strftime('%Y%m%d-%H%M%S')}-"
                                      f"{os.getpid()}")
            os.rename(tmp, beside)
            return beside
        return folder

    def _fail(self, exc: BaseException) -> None:
        """Remove the temporary folder; a full or read-only disk becomes one
        :class:`ConfigError` naming the folder (anything else propagates as it is)."""
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
        if isinstance(exc, OSError) and exc.errno in _DISK_ERRNOS:
            raise ConfigError(str(self._folder), f"could not be written ({exc.strerror}); "
                              "nothing was kept there: free space or choose another --out"
                              ) from None


def atomic_folder(folder: str | Path, force: bool = False) -> AtomicFolder:
    """:class:`AtomicFolder` of ``folder``: ``with atomic_folder(out) as tmp: ...``."""
    return AtomicFolder(folder, force)


@dataclass(frozen=True)
class WrittenRun:
    """What :func:`write_run` did: the folder the run is in (the one asked for, or one
    beside it when another process created that meanwhile) and the run's metrics."""

    folder: Path
    metrics: RunMetrics


def write_run_files(folder: Path, result: SimResult, config: dict[str, Any],
                    extra: dict[str, Any] | None = None) -> RunMetrics:
    """Write the three files of one run into an existing ``folder``; return its metrics."""
    import yaml

    (folder / MARKER).write_text("written by udetask; --force may replace this folder\n")
    with open(folder / "timeseries.csv", "w") as fh:   # streamed: no copy of the whole run
        for header, block in result.row_blocks():
            if header is not None:
                fh.write(",".join(header) + "\n")
            np.savetxt(fh, block, delimiter=",", fmt="%.10g")
    (folder / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    metrics = result.metrics()
    if extra:
        metrics = metrics.replace(extra={**metrics.extra, **extra})
    (folder / "metrics.json").write_text(json.dumps(metrics.to_json(), indent=2,
                                                    allow_nan=False))
    return metrics


def write_run(folder: str | Path, result: SimResult, config: dict[str, Any], *,
              force: bool = False, extra: dict[str, Any] | None = None) -> WrittenRun:
    """Write a whole results folder atomically (see the module docstring); return where it
    went and its metrics, so callers print them from memory."""
    target = AtomicFolder(folder, force)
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


__all__ = ["CORE_COLUMNS", "AtomicFolder", "WrittenRun", "atomic_folder", "atomic_text",
           "load_run", "plain_json", "write_run", "write_run_files"]
