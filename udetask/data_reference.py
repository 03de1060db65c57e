"""References from data: recorded or planned samples, or waypoints, as smooth functions of t.

The controller needs y_d, ẏ_d, ÿ_d and the constraint functions F_i1, F_i2 with two derivatives
(Assumptions 2-3; α̇1 of eq. 20 differentiates F), so samples (τ_k, v_k), k = 0..N-1, become an
interpolating spline S of degree p (SciPy's ``make_interp_spline``, not-a-knot ends: p = 5,
``quintic``, by default, or p = 3, ``cubic``; both have a continuous second derivative) and the
derivatives are the spline's own (``BSpline.derivative``), exact for S, never finite
differences of the samples.

What a data reference exposes, for a time scale s > 0 (``time_scale``) and an ``offset`` c::

    τ = t / s                 (s = 1.2 plays the data 1.2 times slower)
    y(t)  = S(τ) + c
    ẏ(t)  = S'(τ) / s
    ÿ(t)  = S''(τ) / s²

Outside the data's span [τ_0, τ_{N-1}] a reference either ``hold``s its end value (derivatives
0) or, with ``extrapolate: error``, is undefined (NaN, which the checks refuse; the span is
checked against the run's before anything runs).  :class:`SampledFunctions` has the interface
of :class:`udetask.references.TimeFunctions` (``fill``, ``evaluate``, ``check_finite``), so
the reference's tabulation, the compiled engine and pickling to worker processes are unchanged;
it pickles as its samples and settings and rebuilds the spline when unpickled (the spline is a
deterministic function of them).

Files are data: CSV is read by pandas, npz by ``numpy.load(allow_pickle=False)``, parquet by
pyarrow; nothing in a file is evaluated.  The sha256 of the bytes read is kept, so a result can
state which data it used.
"""

from __future__ import annotations

import difflib
import errno
import hashlib
import io
import os
import stat
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from udetask.errors import ConfigError, printable, resolved_or_refused

__all__ = ["DEGREES", "FORMATS", "SampledFunctions", "data_functions", "file_sha256",
           "read_columns"]

#: spline degree of each ``interpolation``
DEGREES = {"quintic": 5, "cubic": 3}
#: file formats by suffix
FORMATS = (".csv", ".npz", ".parquet")
#: a time this share of the data's span beyond its ends still counts as inside (the run's
#: grid k·dt/2 and data written at k·h round differently in the last bits)
SPAN_TOLERANCE = 1e-9
#: ``time_scale`` lies in [1/MAX_TIME_SCALE, MAX_TIME_SCALE]: data played a million times
#: slower or faster is a typo, and within it s² and 1/s² of ÿ(t) = S''(τ)/s² stay far from
#: overflow
MAX_TIME_SCALE = 1e6
#: the largest |offset| (m of the task axes, or the constraint's unit): a thousand km is a typo
MAX_OFFSET = 1e6
#: the largest data file read, in bytes (256 MiB: ten million rows of a dozen 17-digit
#: columns; a file is refused by its size before a byte of it is read)
MAX_FILE_BYTES = 256 * 2**20
#: pandas' inferred kinds of a column of times, dates or durations, not of numbers
TEMPORAL_KINDS = ("datetime64", "datetime", "date", "timedelta64", "timedelta", "time",
                  "period", "interval")


def _open_flags() -> int:
    """Read-only, never blocking on a FIFO opened in a race after its check, not inherited."""
    return (os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
            | getattr(os, "O_BINARY", 0))


def _read_fd(fd: int, limit: int | None = None, sink: Any = None) -> bytes:
    """At most ``limit`` bytes of an open file, or every chunk fed to ``sink``; ``fd`` closed."""
    chunks, total = [], 0
    try:
        while limit is None or total < limit:
            chunk = os.read(fd, 2**20 if limit is None else min(2**20, limit - total))
            if not chunk:
                break
            total += len(chunk)
            if sink is None:
                chunks.append(chunk)
            else:
                sink(chunk)
    finally:
        os.close(fd)
    return b"".join(chunks)


def file_sha256(path: str | Path) -> str:
    """The sha256 (hex) of a regular file's bytes; an OSError for anything else (a folder, a
    FIFO, a device: it is never read, so never blocks or reads without end)."""
    fd = os.open(path, _open_flags())
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OSError(errno.EINVAL, "not a regular file", str(path))
    digest = hashlib.sha256()
    _read_fd(fd, sink=digest.update)
    return digest.hexdigest()


class SampledFunctions:
    """``count`` functions of t interpolated through samples, with two exact derivatives.

    ``times`` (N,) strictly increasing and finite, ``values`` (N, count) finite; ``degree`` 3
    or 5 needs N >= degree + 1.  ``evaluate(times)`` returns (len(times), 3, count): value,
    first and second derivative, as :class:`~udetask.references.TimeFunctions` does.
    ``source`` names the data in messages (a file, or ``waypoints``); ``columns`` name the
    functions.
    """

    orders = 3

    def __init__(self, times: Any, values: Any, field: str, degree: int = 5,
                 extrapolate: str = "error", time_scale: float = 1.0,
                 offset: float | Sequence[float] = 0.0, source: str = "data",
                 columns: Sequence[str] = (), sha256: str | None = None) -> None:
        from scipy.interpolate import make_interp_spline

        self.times = np.array(times, dtype=float)
        values = np.array(values, dtype=float)
        self.values = values[:, None] if values.ndim == 1 else values
        self.field = field
        self.degree = int(degree)
        self.extrapolate = extrapolate
        self.time_scale = float(time_scale)
        self.source = source
        self.count = self.values.shape[1] if self.values.ndim == 2 else 0
        self.columns = tuple(columns) or tuple(f"{i}" for i in range(self.count))
        self.sha256 = sha256
        if self.degree not in DEGREES.values():     # ÿ_d and F̈ must be continuous
            raise ConfigError(f"{field}.interpolation", f"degree {degree} is not one of "
                              f"{', '.join(f'{k} ({v})' for k, v in DEGREES.items())}")
        self._check_samples()
        self.offset = self._offsets(offset)
        if extrapolate not in ("hold", "error"):
            raise ConfigError(f"{field}.extrapolate", f"{extrapolate!r} is not hold or error")
        if not (np.isfinite(self.time_scale) and self.time_scale > 0):
            raise ConfigError(f"{field}.time_scale", f"must be a positive number (got "
                              f"{time_scale!r})")
        if not 1 / MAX_TIME_SCALE <= self.time_scale <= MAX_TIME_SCALE:
            raise ConfigError(f"{field}.time_scale", f"{self.time_scale:g} is outside "
                              f"[{1 / MAX_TIME_SCALE:g}, {MAX_TIME_SCALE:g}]; give the factor "
                              "the data are played slower by (1 plays them as recorded)")
        with np.errstate(all="ignore"):     # an overflow is found and named just below
            spline = make_interp_spline(self.times, self.values, k=self.degree, axis=0)
            self._splines = (spline, spline.derivative(1), spline.derivative(2))
        self._check_fit()
        self.first, self.last = float(self.times[0]), float(self.times[-1])
        self._tolerance = SPAN_TOLERANCE * max(1.0, self.last - self.first)

    def __reduce__(self) -> tuple:
        """Pickled as its samples and settings; the spline is rebuilt from them."""
        return (SampledFunctions, (self.times, self.values, self.field, self.degree,
                                   self.extrapolate, self.time_scale, self.offset.tolist(),
                                   self.source, self.columns, self.sha256))

    def _check_samples(self) -> None:
        """Monotonic finite time, finite values, one column per function, enough samples."""
        t, v = self.times, self.values
        if t.ndim != 1 or v.ndim != 2 or v.shape[0] != t.size:
            raise ConfigError(self.field, f"{self.source}: the times ({t.size}) and the values "
                              f"({v.shape[0] if v.ndim else 0}) have different lengths")
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise ConfigError(self.field, f"{self.source}: time sample {bad[0]} is {t[bad[0]]} "
                              "(not finite); give finite times")
        step = np.flatnonzero(np.diff(t) <= 0)
        if step.size:
            k = int(step[0])
            raise ConfigError(self.field, f"{self.source}: time is not strictly increasing at "
                              f"sample {k + 1} (t={t[k + 1]:.9g} after t={t[k]:.9g}); sort the "
                              "data and drop repeated times")
        bad_v = np.argwhere(~np.isfinite(v))
        if bad_v.size:
            k, i = bad_v[0]
            raise ConfigError(self.field, f"{self.source}: {self.columns[i]!r} at sample {k} "
                              f"(t={t[k]:.9g}) is {v[k, i]} (not finite); give finite values")
        resolution = SPAN_TOLERANCE * max(1.0, float(t[-1] - t[0])) if t.size else 0.0
        close = np.flatnonzero(np.diff(t) < resolution)
        if close.size:
            k = int(close[0])
            raise ConfigError(self.field, f"{self.source}: times {float(t[k])!r} and "
                              f"{float(t[k + 1])!r} (samples {k} and {k + 1}) are not distinct "
                              f"enough: {float(t[k + 1] - t[k]):.3g} s apart, below the "
                              f"{resolution:.3g} s (1e-9 of the span, at least 1e-9 s) a spline "
                              "through these data resolves; drop one of them or fix the times")
        need = self.degree + 1
        if t.size < need:
            name = {5: "quintic", 3: "cubic"}.get(self.degree, f"degree-{self.degree}")
            lower = " or interpolation: cubic" if self.degree > 3 else ""
            raise ConfigError(self.field, f"{self.source}: {t.size} samples are too few for a "
                              f"{name} spline (it needs at least {need}); give more "
                              f"samples{lower}")

    def _check_fit(self) -> None:
        """The spline and its two derivatives at this time scale are finite with room to spare
        (|S^(j)| <= max |coefficient| of a B-spline, so no evaluation overflows), or the
        column and the sample of its largest value are named."""
        for order, spline in enumerate(self._splines):
            with np.errstate(all="ignore"):
                bound = 2 * np.max(np.abs(spline.c), axis=0) / self.time_scale ** order
            bad = np.flatnonzero(~np.isfinite(np.atleast_1d(bound)))
            if bad.size:
                i = int(bad[0])
                k = int(np.argmax(np.abs(self.values[:, i])))
                what = ("the spline through it", "the spline's first derivative",
                        "the spline's second derivative")[order]
                scale = f" at time_scale {self.time_scale:g}" if self.time_scale != 1 else ""
                raise ConfigError(self.field, f"{self.source}: {self.columns[i]!r} at sample "
                                  f"{k} (t={self.times[k]:.9g}) is {self.values[k, i]:.6g}, too "
                                  f"large to fit: {what} overflows{scale}; fix the value or give "
                                  "the data in larger units")

    def _offsets(self, offset: float | Sequence[float]) -> np.ndarray:
        c = np.atleast_1d(np.asarray(offset, dtype=float))
        if c.size not in (1, self.count) or c.ndim != 1:
            raise ConfigError(f"{self.field}.offset", f"has {c.size} values for {self.count} "
                              "columns; give one number or one per column")
        if not np.all(np.isfinite(c)):
            raise ConfigError(f"{self.field}.offset", "must be finite")
        if np.any(np.abs(c) > MAX_OFFSET):
            raise ConfigError(f"{self.field}.offset", f"{np.abs(c).max():g} is beyond "
                              f"±{MAX_OFFSET:g}; give the shift added to the data's values")
        return np.broadcast_to(c, (self.count,)).copy()

    # ------------------------------------------------------------------ the run's span
    def span(self) -> tuple[float, float]:
        """The run times the data cover: [τ_0 s, τ_{N-1} s]."""
        return self.first * self.time_scale, self.last * self.time_scale

    def check_span(self, t_end: float) -> str | None:
        """The run lasts from 0 to ``t_end``: refuse (``extrapolate: error``) or warn about
        (``hold``, the warning returned) a run reaching beyond the data."""
        start, end = self.span()
        tol = self._tolerance * self.time_scale
        if start <= tol and end >= t_end - tol:
            return None
        if self.extrapolate == "error":
            raise ConfigError(self.field, f"{self.source} covers t in [{start:.6g}, {end:.6g}] s "
                              f"(time_scale {self.time_scale:g}) but the run lasts from 0 to "
                              f"{t_end:.6g} s; give data that cover the run, a shorter "
                              "simulation.duration, or extrapolate: hold")
        return (f"{self.field}: {self.source} covers t in [{start:.6g}, {end:.6g}] s of the "
                f"run's [0, {t_end:.6g}] s; beyond that it holds its end values with zero "
                "derivatives (extrapolate: hold), so ẏ_d or Ḟ may jump there")

    # ------------------------------------------------------------------ evaluation
    def fill(self, times: np.ndarray, out: np.ndarray) -> None:
        """Write value and two derivatives at the 1-D ``times`` into ``out`` of shape
        (3, count, len(times)): S^(j)(t/s)/s^j + (c if j = 0), held or NaN outside."""
        tau = np.asarray(times, dtype=float) / self.time_scale
        inside = (tau >= self.first - self._tolerance) & (tau <= self.last + self._tolerance)
        clipped = np.clip(tau, self.first, self.last)
        strictly = (tau >= self.first) & (tau <= self.last)
        for order, spline in enumerate(self._splines):
            vals = spline(clipped).T / self.time_scale ** order        # (count, len)
            if order == 0:
                vals = vals + self.offset[:, None]
            elif self.extrapolate == "hold":
                vals = np.where(strictly, vals, 0.0)
            if self.extrapolate == "error":
                vals = np.where(inside, vals, np.nan)
            out[order] = vals

    def evaluate(self, times: np.ndarray) -> np.ndarray:
        """Values and derivatives at ``times``: shape (len(times), 3, count)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        buf = np.empty((self.orders, self.count, times.size))
        self.fill(times, buf)
        return np.ascontiguousarray(buf.transpose(2, 0, 1))

    def check_finite(self, times: np.ndarray, vals: np.ndarray | None = None) -> None:
        """Refuse, naming ``field[i]`` and the time, a function undefined on ``times`` (only
        beyond the data with ``extrapolate: error``)."""
        vals = self.evaluate(times) if vals is None else vals
        bad = ~np.isfinite(vals)
        if not bad.any():
            return
        k, _, i = np.argwhere(bad)[0]
        start, end = self.span()
        tol = self._tolerance * self.time_scale
        if start - tol <= times[k] <= end + tol:        # inside the data: not a matter of span
            raise ConfigError(f"{self.field}[{i}]", f"{self.source} column "
                              f"{self.columns[i]!r} is not finite at t={times[k]:.6g}, inside "
                              f"its data ([{start:.6g}, {end:.6g}] s); fix the data")
        raise ConfigError(f"{self.field}[{i}]", f"{self.source} column {self.columns[i]!r} is "
                          f"undefined at t={times[k]:.6g} (its data cover [{start:.6g}, "
                          f"{end:.6g}] s); give data that cover the run or extrapolate: hold")


# ---------------------------------------------------------------------------- reading files
#: column names a "has no column" message lists, and the characters shown of each
LISTED_COLUMNS, SHOWN_CHARACTERS = 20, 40


def _one_line(exc: BaseException) -> str:
    return printable(" ".join(str(exc).split()) or type(exc).__name__)


def _missing(path: Path, name: str, have: Sequence[str], field: str) -> ConfigError:
    names = [str(c) for c in have]
    close = difflib.get_close_matches(name, names, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    listed = ", ".join(printable(c, SHOWN_CHARACTERS) for c in names[:LISTED_COLUMNS])
    if len(names) > LISTED_COLUMNS:
        listed += f", ... ({len(names)} in all)"
    return ConfigError(field, f"{path} has no column {name!r}; {hint}it has: "
                       f"{listed or 'none'}")


def _not_numbers(path: Path, name: str, kind: str, field: str, time: bool) -> ConfigError:
    """A column of times, dates, durations or booleans refused: never read as nanoseconds."""
    if kind == "boolean":
        return ConfigError(field, f"{path}: column {name!r} holds true/false values, not "
                           "numbers; give numbers")
    give = ("give the times as numbers of seconds (0.0, 0.01, ...)" if time else
            "give numbers (and the times as numbers of seconds)")
    return ConfigError(field, f"{path}: column {name!r} holds {kind} values (times, dates or "
                       f"durations), not numbers; {give}")


def _numeric(path: Path, name: str, column: Any, field: str, time: bool = False
             ) -> np.ndarray:
    """A column as finite floats, or the first cell that is not a number named; a column of
    datetimes, durations, dates or booleans is refused as a whole (pandas would give
    nanoseconds or 0/1)."""
    import pandas as pd

    series = pd.Series(column)
    kind = pd.api.types.infer_dtype(series, skipna=True)
    if kind in TEMPORAL_KINDS or kind == "boolean":
        raise _not_numbers(path, name, kind, field, time)
    numbers = pd.to_numeric(series, errors="coerce").to_numpy(dtype=float, na_value=np.nan)
    bad = np.flatnonzero(~np.isfinite(numbers))
    if bad.size:
        k = int(bad[0])
        cell = series.iloc[k]
        cell = cell.item() if isinstance(cell, np.generic) else cell     # nan, not np.float64
        shown = "an empty cell" if cell is None or cell is pd.NA else repr(cell)
        raise ConfigError(field, f"{path}: column {name!r} row {k + 1} is not a finite number "
                          f"(got {shown}); fix the data")
    return numbers


def _read_table(raw: bytes, path: Path, names: Sequence[str], field: str
                ) -> dict[str, np.ndarray]:
    """The columns ``names`` of the file's bytes, by its suffix."""
    suffix = path.suffix.lower()
    columns_field, file_field = f"{field}.columns", f"{field}.file"
    if suffix == ".npz":
        try:
            with np.load(io.BytesIO(raw), allow_pickle=False) as archive:
                have = list(archive.files)
                out = {}
                for name in names:
                    if name not in have:
                        raise _missing(path, name, have, f"{field}.time" if name == names[0]
                                       else columns_field)
                    arr = archive[name]
                    if arr.dtype.kind in "mM":         # timedelta64 is a numpy "number"
                        raise _not_numbers(path, name, str(arr.dtype), file_field,
                                           name == names[0])
                    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.number) \
                            or np.iscomplexobj(arr):
                        raise ConfigError(file_field, f"{path}: array {name!r} must be a 1-D "
                                          f"array of real numbers (it is {arr.dtype} of shape "
                                          f"{arr.shape})")
                    out[name] = _numeric(path, name, arr, file_field, name == names[0])
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise ConfigError(file_field, f"{path} cannot be read as npz "
                              f"({_one_line(exc)})") from None
        lengths = {len(v) for v in out.values()}
        if len(lengths) > 1:
            raise ConfigError(file_field, f"{path}: the arrays {', '.join(names)} have "
                              f"different lengths ({', '.join(str(len(out[n])) for n in names)})")
        return out
    if suffix == ".csv":
        import pandas as pd

        try:
            frame = pd.read_csv(io.BytesIO(raw), comment="#", skipinitialspace=True)
            # the header as written (pandas renames a repeated name x to x.1, which would
            # read one of them silently, or accept a name the file does not have)
            header = pd.read_csv(io.BytesIO(raw), comment="#", skipinitialspace=True,
                                 header=None, nrows=1, dtype=str, keep_default_na=False)
        except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError,
                UnicodeDecodeError) as exc:
            raise ConfigError(file_field, f"{path} cannot be read as CSV "
                              f"({_one_line(exc)})") from None
        written = [str(c).strip() for c in header.iloc[0]] if len(header) else []
        _refuse_repeated(path, written, file_field)
        if len(written) == len(frame.columns):
            frame.columns = written
        else:
            frame.columns = [str(c).strip() for c in frame.columns]
    elif suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.ParquetFile(io.BytesIO(raw))
            have = list(table.schema_arrow.names)
            _refuse_repeated(path, have, file_field)
            for name in names:
                if name not in have:
                    raise _missing(path, name, have, f"{field}.time" if name == names[0]
                                   else columns_field)
                kind = table.schema_arrow.field(name).type
                if pa.types.is_dictionary(kind):
                    kind = kind.value_type
                if pa.types.is_temporal(kind) or pa.types.is_boolean(kind):
                    raise _not_numbers(path, name, "boolean" if pa.types.is_boolean(kind)
                                       else str(kind), file_field, name == names[0])
            frame = table.read(columns=list(dict.fromkeys(names))).to_pandas()
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise ConfigError(file_field, f"{path} cannot be read as parquet "
                              f"({_one_line(exc)})") from None
    else:
        raise ConfigError(file_field, f"{path}: unknown format {suffix or '(no suffix)'!r}; "
                          f"give a {', '.join(FORMATS)} file")
    have = list(frame.columns)
    for name in names:
        if name not in have:
            raise _missing(path, name, have, f"{field}.time" if name == names[0]
                           else columns_field)
    return {name: _numeric(path, name, frame[name], file_field, name == names[0])
            for name in names}


def _refuse_repeated(path: Path, names: list[str], file_field: str) -> None:
    """A file whose header names a column twice is ambiguous: refused, naming it."""
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise ConfigError(file_field, f"{path}: the column {name!r} appears more than "
                              "once in its header; give each column its own name")
        seen.add(name)


def _formats() -> str:
    return f"{', '.join(FORMATS[:-1])} or {FORMATS[-1]}"


def _kind(mode: int) -> str:
    """What a file that is not a regular file is, for a message."""
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "of another kind"


def _check_regular(path: Path, info: os.stat_result, file_field: str) -> None:
    """A regular file of at most :data:`MAX_FILE_BYTES`, or one line saying what it is."""
    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(file_field, f"{path} is a folder, not a data file; give the path of "
                          f"a {_formats()} file")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(file_field, f"{path} is not a regular file (it is "
                          f"{_kind(info.st_mode)}); give the path of a {_formats()} file")
    if info.st_size > MAX_FILE_BYTES:
        raise ConfigError(file_field, f"{path} has {info.st_size / 2**20:.1f} MiB, over the "
                          f"{MAX_FILE_BYTES // 2**20} MiB a data file may have; give fewer "
                          "samples (decimate the recording) or a shorter one")


def _read_bytes(path: Path, file_field: str) -> bytes:
    """The bytes of a regular data file, checked by ``stat`` before it is opened (a folder, a
    FIFO or a device is named, never read, so never blocks) and by its size before it is read;
    opened without blocking and checked again on the open file (it may have been swapped)."""
    try:
        _check_regular(path, os.stat(path), file_field)
        fd = os.open(path, _open_flags())
    except (FileNotFoundError, NotADirectoryError):
        raise ConfigError(file_field, f"{path}: no such file (a relative path is relative to "
                          "the config file's folder)") from None
    except OSError as exc:
        raise ConfigError(file_field, f"{path} cannot be read "
                          f"({exc.strerror or _one_line(exc)})") from None
    try:
        try:
            _check_regular(path, os.fstat(fd), file_field)
        except BaseException:
            os.close(fd)
            raise
        raw = _read_fd(fd, MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(file_field, f"{path} cannot be read "
                          f"({exc.strerror or _one_line(exc)})") from None
    if len(raw) > MAX_FILE_BYTES:                       # it grew while being read
        raise ConfigError(file_field, f"{path} has more than {MAX_FILE_BYTES // 2**20} MiB, "
                          "the most a data file may have; give fewer samples")
    return raw


def read_columns(path: Path, time: str, columns: Sequence[str], field: str
                 ) -> tuple[np.ndarray, np.ndarray, str]:
    """(times (N,), values (N, len(columns)), sha256 of the bytes read) of a data file.

    Every problem is one :class:`ConfigError` naming ``field.file`` (cannot be read),
    ``field.time`` or ``field.columns`` (a column it lacks) and the path.
    """
    raw = _read_bytes(path, f"{field}.file")
    table = _read_table(raw, path, [time, *columns], field)
    values = np.column_stack([table[c] for c in columns])
    return table[time], values, hashlib.sha256(raw).hexdigest()


def data_functions(part: Any, field: str, resolve: Callable[[str], Path],
                   axis_names: Sequence[str]) -> SampledFunctions:
    """The functions of a config's data reference ``part`` (the attributes of
    :class:`udetask.config.DataReferenceConfig`), one per task axis in ``axis_names``;
    ``resolve`` turns the file's path into one relative to the config file."""
    m = len(axis_names)
    settings = dict(degree=DEGREES[part.interpolation], extrapolate=part.extrapolate,
                    time_scale=part.time_scale, offset=part.offset)
    if part.file is not None:
        columns = list(part.columns or [])
        if len(columns) != m:
            raise ConfigError(f"{field}.columns", f"names {len(columns)} columns but task.axes "
                              f"has {m} ({', '.join(axis_names)}); name one column per task axis")
        path = resolved_or_refused(resolve(part.file), f"{field}.file")
        times, values, digest = read_columns(path, part.time, columns, field)
        if part.sha256 is not None and part.sha256.lower() != digest:
            raise ConfigError(f"{field}.sha256", f"{path} has sha256 {digest}, not the "
                              f"{part.sha256} this config records: the data changed; use the "
                              "data of that run or drop sha256")
        return SampledFunctions(times, values, field, source=str(path), columns=columns,
                                sha256=digest, **settings)
    way = part.waypoints
    for k, row in enumerate(way.values):
        if len(row) != m:
            raise ConfigError(f"{field}.waypoints.values[{k}]", f"has {len(row)} values but "
                              f"task.axes has {m} ({', '.join(axis_names)}); give one per axis")
    if len(way.time) != len(way.values):
        raise ConfigError(f"{field}.waypoints", f"has {len(way.time)} times and "
                          f"{len(way.values)} rows of values; give one time per row")
    return SampledFunctions(way.time, way.values, field, source=f"{field}.waypoints",
                            columns=list(axis_names), **settings)
