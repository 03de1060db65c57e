"""Exact time derivatives of the config's expressions: sympy in a worker with a deadline, and a
cache that can only make them faster.

The controller needs y_d and the constraint functions with two derivatives (α̇1 of eq. 20
uses ÿ_d, F̈_i1 and F̈_i2).  sympy differentiates the parsed tree exactly
(:func:`udetask.expressions.to_sympy`) and the answers are turned back into trees of the same
grammar (:func:`from_sympy`), which :func:`udetask.expressions.evaluate` computes with numpy.

**Budget.**  sympy runs in a worker process (``python -c`` of :func:`_serve`, started on the
first text it is needed for and kept while texts keep coming), so the caller never
imports it (0.3 s) and a legal but huge text cannot run for minutes: the worker gets
:data:`DERIVATIVE_BUDGET_S` per expression, is killed past it, and the expression is refused
naming its field.  Where no worker can be started the derivatives are computed in-process.

**Cache.**  Each text's derivative trees are one file of ``<cache>/derivatives/`` (``<cache>``
is ``$UDETASK_CACHE_DIR``, else ``$XDG_CACHE_HOME/udetask``, else ``~/.cache/udetask``), named
by the SHA-256 of the text, its parameter names and :func:`producer` (udetask's version and
source digest, sympy's version), so an entry another udetask or sympy wrote is never found.
An entry is used only when it is a regular file (read with ``O_NONBLOCK | O_NOFOLLOW``: a
FIFO, a device or a symlink is never opened in a way that can block, nor followed), written
by udetask (its header), holds valid trees for the same text and producer sealed with the
cache's secret (an HMAC: :func:`_checksum`), and agrees with
central finite differences of the parsed expression (:func:`agrees_with_differences`, both
derivatives).  Anything else is recomputed by sympy: a damaged or altered entry with one
warning (:class:`DerivativeCacheWarning`) naming the field and the text, after which it is
written again.  Writes are atomic (a temporary file, then ``os.replace``), never replace a file
udetask did not write, and an unwritable folder only costs the time sympy takes.  A hit
refreshes the entry's modification time; past :data:`MAX_CACHE_BYTES` the least recently used
entries are deleted (only files of that folder with udetask's name and header).
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import hmac
import importlib.util
import json
import math
import os
import re
import select
import stat
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from udetask.errors import ConfigError
from udetask.expressions import (
    Node,
    evaluate,
    has_t,
    parameters_of,
    time_symbol,
    to_sympy,
    valid_tree,
)
from udetask.files import read_regular, write_atomic
from udetask.version import __version__

FORMAT = "udetask-derivatives-3"
#: how every entry udetask writes begins (``json.dumps`` keeps the key order)
HEADER = f'{{"format":"{FORMAT}",'.encode()
#: the highest derivative kept (the NSDF needs two)
ORDERS = 2
#: seconds sympy may take for one expression's derivatives; measured on the 2-core VM, the
#: slowest legal texts found (a tower t**t**...**t of 38 levels) take 4-9 s
DERIVATIVE_BUDGET_S = 30.0
#: seconds a worker may take to start (import sympy: 0.3-1 s, more on a loaded machine)
WORKER_START_S = 300.0
#: seconds a worker waits for its next text before it ends (a config's texts come within
#: milliseconds of each other; a long run should not keep sympy's 100 MB)
WORKER_IDLE_S = 10.0
#: the cache folder's bound (entries of udetask's own; a typical entry is 1-10 kB)
MAX_CACHE_BYTES = 16 * 2**20
#: an entry larger than this is neither written nor read (the tree is recomputed); the
#: largest legal texts found give 2-3 MB (three or four towers t**...**t multiplied)
MAX_ENTRY_BYTES = MAX_CACHE_BYTES // 4
#: where an entry is checked: 15 times spread geometrically over 0.1-110 s (steps of e^½,
#: away from the round numbers where periodic texts such as sin(pi*t) vanish)
CHECK_TIMES = tuple(0.1 * math.exp(k / 2) for k in range(15))
#: relative tolerance of the check (sympy's trees are exact; the differences agree to ~1e-9)
CHECK_RTOL = 1e-6
#: how many float64 roundings the evaluation of an expression may accumulate, for the check's
#: absolute tolerance ROUNDINGS·eps·max|y|/h**k of a k-th difference with step h
CHECK_ROUNDINGS = 1000.0
_ENTRY_NAME = re.compile(r"[0-9a-f]{64}\.json")
_MEMORY: dict[str, list[Node]] = {}


class DerivativeCacheWarning(UserWarning):
    """A cache entry was damaged or altered: it was recomputed by sympy (the values are
    sympy's either way)."""


# ------------------------------------------------------------------------------ public entry
def derivatives(text: str | float, tree: Node, field: str) -> list[Node]:
    """[dy/dt, d²y/dt²] of ``tree`` (parsed from ``text``) as trees.

    Raises :class:`ConfigError` naming ``field`` when a derivative leaves the grammar (it is
    not smooth) or cannot be computed within :data:`DERIVATIVE_BUDGET_S`.
    """
    if not has_t(tree):
        return [("int", 0)] * ORDERS
    key = repr(text) if not isinstance(text, str) else text.strip()
    used = parameters_of(tree)
    if used:         # the same text with other parameters is another expression
        key += "\x1f" + ",".join(sorted(used))
    hit = _MEMORY.get(key)
    if hit is not None:
        return hit
    path = entry_path(key)
    state, cached = _read_entry(path, key) if path is not None else ("missing", None)
    if state == "ours" and agrees_with_differences(tree, cached):  # type: ignore[arg-type]
        _touch(path)  # type: ignore[arg-type]
        _MEMORY[key] = cached  # type: ignore[assignment]
        return cached  # type: ignore[return-value]
    trees = _compute(text, tree, field)
    _MEMORY[key] = trees
    if state == "ours" and cached == trees:
        _touch(path)  # type: ignore[arg-type]  # right, though the check could not tell
    elif state in ("ours", "damaged"):
        warnings.warn(f"{field}: the derivative cache entry for {text!r} ({path}) was damaged "
                      "or altered; it was recomputed by sympy and written again",
                      DerivativeCacheWarning, stacklevel=2)
        _write(path, key, trees)  # type: ignore[arg-type]
    elif state == "missing" and path is not None:
        _write(path, key, trees)
    return trees


# ----------------------------------------------------------------------- the entry's check
def _check_values(names: set[str]) -> dict[str, float]:
    """Values for the parameters while checking (the trees are exact in them, so any generic
    values do: sqrt(k + 1.5)/2 for the k-th name, 0.61, 0.79, 0.94, ...)."""
    return {name: math.sqrt(k + 1.5) / 2 for k, name in enumerate(sorted(names))}


def _differences(tree: Node, t: np.ndarray, h: np.ndarray, order: int,
                 values: dict[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Richardson's extrapolations R(h) and R(h/2) of the central ``order``-th differences of
    ``tree`` at ``t``, and max|y| over the points used:

        D₁(h) = (y(t+h) − y(t−h)) / 2h,   D₂(h) = (y(t+h) − 2y(t) + y(t−h)) / h²,
        R(h) = D(h/2) + (D(h/2) − D(h)) / 3      (error O(h⁴))."""
    steps = (h, h / 2, h / 4)
    points = np.concatenate([t, *[t + s for s in steps], *[t - s for s in steps]])
    y = evaluate(tree, points, None, values).reshape(7, -1)
    y0, plus, minus = y[0], y[1:4], y[4:7]
    if order == 1:
        d = [(plus[i] - minus[i]) / (2 * s) for i, s in enumerate(steps)]
    else:
        d = [(plus[i] - 2 * y0 + minus[i]) / s**2 for i, s in enumerate(steps)]
    coarse, fine = (d[i + 1] + (d[i + 1] - d[i]) / 3 for i in range(2))
    magnitude = np.where(np.isfinite(y).all(axis=0), np.abs(y).max(axis=0), np.nan)
    return coarse, fine, magnitude


def agrees_with_differences(tree: Node, trees: list[Node]) -> bool:
    """True when ``trees`` ([y', y'']) agree with central differences of ``tree`` (y) at the
    :data:`CHECK_TIMES` where y is finite nearby (False when there is no such time).

    At each time t the k-th derivative is estimated by R(h/2) of :func:`_differences` with
    h = (ROUNDINGS·eps)^(1/(4+k))·max(1, |t|) (the step that balances the O(h⁴) truncation
    with the rounding), and the entry's value v must satisfy

        |v − R(h/2)| ≤ RTOL·max(|v|, |R(h/2)|) + |R(h/2) − R(h)|
                       + ROUNDINGS·eps·max|y|/(h/4)^k:

    relative, plus the truncation that the two extrapolations show, plus the rounding of y
    scaled to its magnitude near t.  A NaN where R is finite is a mismatch.
    """
    names = parameters_of(tree)
    for d in trees:
        names |= parameters_of(d)
    values = _check_values(names)
    t = np.asarray(CHECK_TIMES)
    eps = np.finfo(float).eps
    try:
        with np.errstate(all="ignore"):
            for order, d in enumerate(trees, start=1):
                h = (CHECK_ROUNDINGS * eps) ** (1.0 / (4 + order)) * np.maximum(1.0, np.abs(t))
                coarse, estimate, magnitude = _differences(tree, t, h, order, values)
                usable = np.isfinite(magnitude) & np.isfinite(estimate) & np.isfinite(coarse)
                if not usable.any():
                    return False        # cannot be checked: sympy decides
                given = evaluate(d, t, None, values)
                tolerance = (CHECK_RTOL * np.maximum(np.abs(estimate), np.abs(given))
                             + np.abs(estimate - coarse)
                             + CHECK_ROUNDINGS * eps * magnitude / (h / 4) ** order)
                close = np.abs(given - estimate) <= tolerance
                if not close[usable].all():
                    return False
    except (KeyError, ValueError, TypeError, ArithmeticError, RecursionError):
        return False                    # a tree that cannot be evaluated is not trusted
    return True


# ---------------------------------------------------------------------------- the cache files
def cache_dir() -> Path:
    """The folder of the derivative cache (module docstring)."""
    base = os.environ.get("UDETASK_CACHE_DIR")
    if not base:
        xdg = os.environ.get("XDG_CACHE_HOME", "")
        if not os.path.isabs(xdg):      # the XDG spec: a relative path is ignored
            xdg = str(Path.home() / ".cache")
        base = str(Path(xdg) / "udetask")
    return Path(base) / "derivatives"


_PRODUCER: list[str | None] = []


def producer() -> str | None:
    """What produces the trees: udetask's version and a digest of the two modules that build
    them, and sympy's version (read from its ``release.py``, without importing sympy).  None
    when that cannot be read (then nothing is cached on disk)."""
    if not _PRODUCER:
        try:
            digest = hashlib.sha256()
            for module in (__file__, sys.modules[to_sympy.__module__].__file__):
                digest.update(Path(module).read_bytes())  # type: ignore[arg-type]
            spec = importlib.util.find_spec("sympy")
            release = Path(spec.origin).with_name("release.py")  # type: ignore[union-attr,arg-type]
            found = re.search(r"__version__\s*=\s*['\"]([^'\"]+)", release.read_text("utf-8"))
            sympy_version = found.group(1) if found else \
                hashlib.sha256(release.read_bytes()).hexdigest()[:16]
            _PRODUCER.append(f"udetask {__version__} ({digest.hexdigest()[:16]}); "
                             f"sympy {sympy_version}")
        except (OSError, AttributeError, TypeError, ValueError, ImportError):
            _PRODUCER.append(None)
    return _PRODUCER[0]


def entry_path(key: str) -> Path | None:
    """The file of the entry for ``key`` (None when the producer is unknown)."""
    made_by = producer()
    if made_by is None:
        return None
    name = hashlib.sha256(f"{made_by}\x00{key}".encode()).hexdigest()
    return cache_dir() / f"{name}.json"


def _read_entry(path: Path, key: str) -> tuple[str, list[Node] | None]:
    """("ours", trees) for a well-formed entry of ``key``; ("damaged", None) for a file of
    udetask's (its header) that is not one; ("missing", None) when there is no file;
    ("foreign", None) for anything else (left alone: never used, never written over)."""
    try:
        os.lstat(path)
    except FileNotFoundError:
        return "missing", None
    except OSError:
        return "foreign", None
    data = read_regular(path, MAX_ENTRY_BYTES)
    if data is None or len(data) > MAX_ENTRY_BYTES or not data.startswith(HEADER):
        return "foreign", None
    try:
        entry = json.loads(data)
    except (ValueError, RecursionError):
        return "damaged", None
    if not isinstance(entry, dict) or entry.get("producer") != producer() \
            or entry.get("key") != key or not isinstance(entry.get("trees"), list) \
            or len(entry["trees"]) != ORDERS \
            or (seal := _checksum(entry["trees"])) is None \
            or not hmac.compare_digest(str(entry.get("hmac")), seal):
        return "damaged", None
    trees = [valid_tree(v) for v in entry["trees"]]
    if any(t is None for t in trees):
        return "damaged", None
    return "ours", trees  # type: ignore[return-value]


#: the cache's secret: 32 random bytes in hex, a file of the cache folder readable only by
#: its owner, made once (a file written whole, then linked into place: two processes that
#: make it at once agree on the one that was linked first)
SECRET = ".secret"


def _secret() -> bytes | None:
    """The cache's secret key (made on first use); None where it can be neither read nor
    made (then no entry is trusted and none is written)."""
    folder = cache_dir()
    path = folder / SECRET
    for _ in range(2):
        data = read_regular(path, 64)
        if data is not None and re.fullmatch(rb"[0-9a-f]{64}", data):
            try:
                seen = os.lstat(path)
            except OSError:
                return None
            # this user's, and no one else's to read or change (a secret another account
            # could have planted or read seals nothing)
            if seen.st_uid != os.geteuid() or seen.st_mode & 0o077:
                return None
            return data
        if data is not None or os.path.lexists(path):
            return None                  # not a secret udetask made: trust nothing here
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".secret-", dir=folder)   # mode 0o600
            try:
                os.write(fd, os.urandom(32).hex().encode())
            finally:
                os.close(fd)
            try:
                os.link(tmp, path)       # never over a file that exists (another process's)
            except FileExistsError:
                pass
            finally:
                os.unlink(tmp)
        except OSError:
            return None
    return None


def _checksum(trees: object) -> str | None:
    """The HMAC-SHA256 of the trees as written, keyed by the cache's secret: an entry whose
    numbers were edited, however slightly, or one written with a recomputed plain checksum
    (an outside tester forged one whose derivative had a bump between the check times) no
    longer matches.  None without a secret."""
    key = _secret()
    if key is None:
        return None
    return hmac.new(key, json.dumps(trees, separators=(",", ":")).encode(),
                    hashlib.sha256).hexdigest()


def _is_ours(path: Path) -> bool:
    """True for a regular file that begins with udetask's entry header."""
    data = read_regular(path, len(HEADER))
    return data is not None and data.startswith(HEADER)


def _touch(path: Path) -> None:
    """Mark an entry as just used (its modification time orders the eviction)."""
    with contextlib.suppress(OSError):
        os.utime(path, follow_symlinks=False)


def _write(path: Path, key: str, trees: list[Node]) -> None:
    """Write one entry atomically (a temporary file of the folder, then ``os.replace``), never
    over a file udetask did not write, then keep the folder within :data:`MAX_CACHE_BYTES`."""
    seal = _checksum(trees)
    data = json.dumps({"format": FORMAT, "producer": producer(), "key": key, "trees": trees,
                       "hmac": seal}, separators=(",", ":")).encode()
    if seal is None or len(data) > MAX_ENTRY_BYTES:
        return
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        if os.path.lexists(path) and not _is_ours(path):
            return
        write_atomic(path, data)
        _evict(path.parent, keep=path.name)


def _evict(folder: Path, keep: str) -> None:
    """Delete the least recently used entries until udetask's entries of ``folder`` fit in
    :data:`MAX_CACHE_BYTES` (only regular files with udetask's entry name and header count,
    and only they are deleted)."""
    entries = []
    with os.scandir(folder) as listing:
        for item in listing:
            if _ENTRY_NAME.fullmatch(item.name):
                info = item.stat(follow_symlinks=False)
                if stat.S_ISREG(info.st_mode):
                    entries.append((info.st_mtime_ns, item.name, info.st_size))
    if sum(size for _, _, size in entries) <= MAX_CACHE_BYTES:
        return
    ours = [e for e in sorted(entries) if _is_ours(folder / e[1])]
    total = sum(size for _, _, size in ours)
    for _, name, size in ours:
        if total <= MAX_CACHE_BYTES:
            break
        if name != keep:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(folder / name)
            total -= size


# ------------------------------------------------------------------- sympy, with a deadline
class _NotInGrammar(Exception):
    def __init__(self, what: str, order: int = 0) -> None:
        super().__init__(what)
        self.what, self.order = what, order


class _WorkerFailed(Exception):
    """The worker could not start or broke its protocol (then sympy runs in-process)."""


class _OverBudget(Exception):
    pass


def _differentiate(tree: Node) -> list[Node]:
    """The trees of the first :data:`ORDERS` derivatives of ``tree`` (sympy, in this
    process)."""
    import sympy as sp

    expr = to_sympy(tree)
    trees = []
    for order in range(1, ORDERS + 1):
        expr = sp.diff(expr, time_symbol())
        try:
            trees.append(from_sympy(expr))
        except _NotInGrammar as exc:
            raise _NotInGrammar(exc.what, order) from None
    return trees


def _compute(text: str | float, tree: Node, field: str) -> list[Node]:
    """sympy's derivatives of ``tree``, from the worker within the budget (in-process where
    no worker can run), as :class:`ConfigError` naming ``field`` when they cannot be had."""
    try:
        try:
            reply = _ask_worker(tree)
        except _WorkerFailed:
            reply = {"trees": _differentiate(tree)}
    except _NotInGrammar as exc:
        reply = {"not_smooth": [exc.order, exc.what]}
    except _OverBudget:
        raise ConfigError(field, f"{text!r}: sympy could not differentiate it within "
                          f"{DERIVATIVE_BUDGET_S:g} s (the expression is too large); write a "
                          "shorter one, with fewer nested powers and functions") from None
    if "not_smooth" in reply:
        order, what = reply["not_smooth"]
        raise ConfigError(field, f"{text!r}: its derivative of order {order} needs {what}, "
                          "which is not smooth; write a smooth expression (e.g. "
                          "sqrt(x**2 + 1e-6) for |x|)")
    if "trees" not in reply:
        raise RuntimeError(f"sympy failed on {text!r}: {reply.get('error')}")
    trees = [valid_tree(v) for v in reply["trees"]]
    if len(trees) != ORDERS or any(t is None for t in trees):
        raise RuntimeError(f"sympy's derivatives of {text!r} are not expression trees")
    return trees  # type: ignore[return-value]


_WORKER_MAIN = "from udetask.derivatives import _serve; _serve()"
_WORKER: list[_Worker] = []
_WORKER_LOCK = threading.Lock()


class _Worker:
    """A ``python -c`` process answering one JSON line per request (the request: a tree; the
    reply: its derivative trees, or why not).  It ignores Ctrl-C (the caller handles it) and
    ends when the caller closes its input or dies."""

    def __init__(self) -> None:
        root = str(Path(__file__).resolve().parent.parent)
        path = os.environ.get("PYTHONPATH")
        env = {**os.environ, "PYTHONPATH": root + (os.pathsep + path if path else "")}
        try:
            self.proc = subprocess.Popen([sys.executable, "-c", _WORKER_MAIN,
                                          repr(WORKER_IDLE_S)],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=subprocess.DEVNULL, env=env)
        except OSError as exc:
            raise _WorkerFailed(str(exc)) from None
        self._pending = b""
        try:
            if self._line(WORKER_START_S) != b"ready":
                raise _WorkerFailed("no ready line")
        except (_WorkerFailed, _OverBudget):
            self.close()
            raise _WorkerFailed("the worker did not start") from None

    def _line(self, seconds: float) -> bytes:
        """The worker's next line, waiting at most ``seconds`` (:class:`_OverBudget`)."""
        deadline = time.monotonic() + seconds
        fd = self.proc.stdout.fileno()  # type: ignore[union-attr]
        while b"\n" not in self._pending:
            left = deadline - time.monotonic()
            if left <= 0:
                raise _OverBudget
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                chunk = os.read(fd, 1 << 20)
                if not chunk:
                    raise _WorkerFailed("the worker ended")
                self._pending += chunk
        line, _, self._pending = self._pending.partition(b"\n")
        return line

    def ask(self, tree: Node) -> dict:
        pipe = self.proc.stdin
        try:
            pipe.write(json.dumps({"tree": tree}).encode() + b"\n")  # type: ignore[union-attr]
            pipe.flush()  # type: ignore[union-attr]
        except OSError:
            raise _WorkerFailed("the worker's input is closed") from None
        reply = json.loads(self._line(DERIVATIVE_BUDGET_S))
        if not isinstance(reply, dict):
            raise _WorkerFailed("not a reply")
        return reply

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.proc.kill()
        with contextlib.suppress(OSError, subprocess.TimeoutExpired):
            self.proc.wait(timeout=WORKER_START_S)
        for pipe in (self.proc.stdin, self.proc.stdout):
            with contextlib.suppress(OSError):
                pipe.close()  # type: ignore[union-attr]


def _ask_worker(tree: Node) -> dict:
    """The worker's reply for ``tree`` (a new worker when there is none or it ended; killed
    when it overruns the budget)."""
    if os.name != "posix":
        raise _WorkerFailed("no select() on pipes")
    with _WORKER_LOCK:
        for attempt in range(2):        # a worker that ended since its last answer: once more
            if not _WORKER:
                _WORKER.append(_Worker())
            worker = _WORKER[0]
            try:
                reply = worker.ask(tree)
            except _OverBudget:
                _stop_worker()
                raise
            except (_WorkerFailed, ValueError):
                _stop_worker()
                if attempt:
                    raise _WorkerFailed("the worker broke its protocol") from None
                continue
            if "not_smooth" in reply:
                order, what = reply["not_smooth"]
                raise _NotInGrammar(what, order)
            return reply
    raise _WorkerFailed("unreachable")


def _stop_worker() -> None:
    while _WORKER:
        _WORKER.pop().close()


def _forget_worker_in_child() -> None:
    """A forked process (a campaign's or compare's pool worker) starts its own worker: the
    parent's pipes are the parent's."""
    global _WORKER_LOCK
    _WORKER.clear()
    _WORKER_LOCK = threading.Lock()


atexit.register(_stop_worker)
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_worker_in_child)


def _die_with_parent() -> None:
    """Ask Linux to kill this process when its parent ends (PR_SET_PDEATHSIG)."""
    parent = os.getppid()
    with contextlib.suppress(OSError, AttributeError, ImportError):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)
    if os.getppid() != parent:
        os._exit(0)


def _requests(fd: int, idle: float) -> Iterator[bytes]:
    """The lines read from ``fd``, until it ends or stays silent for ``idle`` seconds (an
    idle worker leaves: its caller starts another when it needs one)."""
    pending = b""
    while True:
        while b"\n" not in pending:
            ready, _, _ = select.select([fd], [], [], idle)
            chunk = os.read(fd, 1 << 20) if ready else b""
            if not chunk:
                return
            pending += chunk
        line, _, pending = pending.partition(b"\n")
        yield line


def _serve() -> None:
    """The worker's loop: one JSON request per line on stdin, one reply per line on stdout."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    import sympy  # noqa: F401  (imported before "ready", so the budget is sympy's work only)

    out = sys.stdout.buffer
    out.write(b"ready\n")
    out.flush()
    idle = float(sys.argv[1]) if len(sys.argv) > 1 else WORKER_IDLE_S
    for line in _requests(sys.stdin.buffer.fileno(), idle):
        try:
            tree = valid_tree(json.loads(line)["tree"])
            if tree is None:
                raise ValueError("not an expression tree")
            reply: dict[str, Any] = {"trees": _differentiate(tree)}
        except _NotInGrammar as exc:
            reply = {"not_smooth": [exc.order, exc.what]}
        except Exception as exc:
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        try:
            answer = json.dumps(reply).encode()
        except ValueError as exc:       # an integer past Python's 4300-digit conversion limit
            answer = json.dumps({"error": f"ValueError: {exc}"}).encode()
        out.write(answer + b"\n")
        out.flush()


# ------------------------------------------------------------------- sympy's answers as trees
_FUNCTION_NAMES = {"sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos",
                   "atan": "atan", "atan2": "atan2", "sinh": "sinh", "cosh": "cosh",
                   "tanh": "tanh", "exp": "exp", "log": "log", "Abs": "abs", "sign": "sign"}


def from_sympy(expr: Any) -> Node:
    """A sympy expression of t as a tree of :mod:`udetask.expressions` (sqrt, 1/sqrt and
    rationals written as numpy computes them best)."""
    import sympy as sp

    if expr.is_Symbol:
        return ("t",) if expr.name == "t" else ("param", expr.name)
    if expr is sp.pi:
        return ("pi",)
    if expr is sp.E:
        return ("e",)
    if expr.is_Integer:
        return ("int", int(expr))
    if expr.is_Rational:
        return ("num", float(expr))
    if expr.is_Float:
        return ("num", float(expr))
    if expr in (sp.zoo, sp.nan) or (expr.is_number and not expr.is_real):
        return ("num", math.nan)
    if expr is sp.oo:
        return ("num", math.inf)
    if expr is sp.S.NegativeInfinity:
        return ("num", -math.inf)
    if expr.is_Add:
        return ("add", *[from_sympy(a) for a in expr.args])
    if expr.is_Mul:
        return ("mul", *[from_sympy(a) for a in expr.args])
    if expr.is_Pow:
        base, power = expr.args
        if power == sp.S.Half:
            return ("fn", "sqrt", from_sympy(base))
        if power == -sp.S.Half:
            return ("div", ("int", 1), ("fn", "sqrt", from_sympy(base)))
        return ("pow", from_sympy(base), from_sympy(power))
    if isinstance(expr, sp.Function):
        name = _FUNCTION_NAMES.get(type(expr).__name__)
        if name is None:
            raise _NotInGrammar(f"{type(expr).__name__}()")
        return ("fn", name, *[from_sympy(a) for a in expr.args])
    raise _NotInGrammar(type(expr).__name__)
