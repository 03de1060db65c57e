"""The process that draws ``udetask compare``'s figures (Figs. 1-4), started first.

Loading matplotlib costs more than drawing any one figure (0.6-0.9 s of a 2-4 s compare on
the 2-core VM: importing it, its fonts and the mathtext parser) and drawing the four takes
about as long again.  So ``udetask compare`` forks this process before it imports anything
heavy: the child loads matplotlib on the second core while the parent imports numpy and
Pinocchio, validates the config and resolves the runs, then waits.  Given the finished runs,
it draws half of the figures and a fork of it (matplotlib already loaded) the other half,
while the parent writes the run folders; it answers with the titles it wrote.

Nothing depends on it: where it cannot start (one core, no ``fork``, a process limit),
fails or dies, the parent draws the missing figures itself, and the files are the same
either way.  The child ignores Ctrl-C (the parent decides what an interrupt means and still
wants its figures), writes nothing unless given a job, holds none of the caller's streams
(what it would say, matplotlib's warnings, is handed to the parent with its answer and said
there: nothing on a refused config), runs its own exit handlers only, and never outlives the
parent once it has a job; a child that has not answered by :data:`ANSWER_DEADLINE_S` is ended
and the parent draws.  Without a job (a refused config, Ctrl-C before any run finished)
it finishes loading matplotlib, reads the end of its job pipe and leaves, at most about a
second after the parent: it is not killed, since matplotlib may be writing its font cache
(in place, under a lock file) the first time it runs on a machine.

This module imports nothing heavy at its top: forking early is its point.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

#: the titles of Figs. 1-4 in the order they are drawn (udetask.results.plots.FIGURES)
TITLES = ("Fig. 1: tracking performance", "Fig. 2: tracking error", "Fig. 3: control input",
          "Fig. 4: disturbance estimation")
#: the child's half and its fork's: Figs. 1 and 3 against 2 and 4 (2 has six axes for a
#: two-axis task, 1 three; 3 and 4 are lighter), about equal work
HALVES = (frozenset({TITLES[0], TITLES[2]}), frozenset({TITLES[1], TITLES[3]}))
#: how long the parent waits for the child's answer before it ends the child and draws the
#: figures itself (drawing takes about a second; the first run on a machine builds
#: matplotlib's font cache, up to some tens of seconds on a slow one)
ANSWER_DEADLINE_S = 300.0
#: a job is its length (8 bytes, little-endian) then the pickle; length 0: no job
_LENGTH = 8


class FigureProcess:
    """A started figure process, or none (``pid`` None: :meth:`draw` draws everything here).

    Use as a context manager: leaving it ends an unused child (no job) and reaps it."""

    def __init__(self, pid: int | None = None, jobs: int = -1, answers: int = -1) -> None:
        self.pid = pid
        self._jobs = jobs          # the write end of the job pipe (closed once sent)
        self._answers = answers    # the read end of the answer pipe
        self._sender: threading.Thread | None = None

    @classmethod
    def start(cls) -> FigureProcess:
        """Fork the child (none with one core or no ``fork``).  Call it before the parent
        starts threads: only the calling thread lives on in the child."""
        if (os.cpu_count() or 1) < 2 or not hasattr(os, "fork"):
            return cls()
        from udetask.interrupts import WORKER_SIGNALS

        job_read, job_write = (_above_stdio(fd) for fd in os.pipe())
        answer_read, answer_write = (_above_stdio(fd) for fd in os.pipe())
        parent = os.getpid()
        # born with Ctrl-C and SIGTERM blocked (no KeyboardInterrupt can reach the child
        # before it is inside the try below), then ignoring Ctrl-C
        masking = hasattr(signal, "pthread_sigmask")
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, WORKER_SIGNALS) if masking else None
        try:
            pid = os.fork()
        except OSError:                             # (a process limit): drawn here instead
            if mask is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            for fd in (job_read, job_write, answer_read, answer_write):
                os.close(fd)
            return cls()
        if pid == 0:                                # the child: serve, then leave at once
            code = 1
            try:
                import atexit

                atexit._clear()          # the parent's exit handlers are the parent's to run
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)   # not the parent's handler
                if mask is not None:
                    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
                os.close(job_write)
                os.close(answer_read)
                _serve(parent, job_read, answer_write)
                code = 0
            finally:
                _leave(code)
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        os.close(job_read)
        os.close(answer_write)
        return cls(pid, job_write, answer_read)

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def draw(self, results: Mapping[str, Any], folder: Path,
             meanwhile: Callable[[], None] | None = None) -> dict[str, str]:
        """Write Figs. 1-4 of ``results`` into ``folder`` (the child draws them while this
        process calls ``meanwhile``, the caller's other writing; this process draws what the
        child did not write, a partial file of it replaced); returns {title: file name}."""
        from udetask.results import plots

        folder = Path(folder)
        self.send(results, folder)
        try:
            if meanwhile is not None:
                meanwhile()
        finally:            # the child is waited for whatever happened here (no orphan writer)
            written = self.wait()
        missing = [title for title in TITLES if title not in written]
        for title in missing:     # a part the child wrote (``folder`` is the temporary
            (folder / plots.FILES[title]).unlink(missing_ok=True)   # one udetask made)
        plots.draw(dict(results), folder, missing)
        return {t: plots.FILES[t] for t in TITLES if (folder / plots.FILES[t]).exists()}

    def send(self, results: Mapping[str, Any], folder: Path) -> None:
        """Give the child its job: draw Figs. 1-4 of ``results`` into ``folder``.  The job is
        written by a thread (the child may still be loading matplotlib): the caller goes on
        at once and collects the answer with :meth:`wait`."""
        if self.pid is None or self._jobs < 0:
            return
        job = pickle.dumps((dict(results), str(folder)), protocol=pickle.HIGHEST_PROTOCOL)
        fd, self._jobs = self._jobs, -1

        def write() -> None:
            # (a dead child: wait() says so.)  The length first: the child reads that much,
            # not to the pipe's end, which a process forked since (another figure process,
            # a pool's worker) may hold open
            with contextlib.suppress(OSError), os.fdopen(fd, "wb") as pipe:
                pipe.write(len(job).to_bytes(_LENGTH, "little") + job)

        self._sender = threading.Thread(target=write, name="udetask-figure-job", daemon=True)
        self._sender.start()

    def wait(self) -> frozenset[str]:
        """The titles the child wrote (empty if it failed or died), once it has ended."""
        if self.pid is None:
            return frozenset()
        self._no_job()                                  # never sent: the child ends unused
        chunks = []
        deadline = time.monotonic() + ANSWER_DEADLINE_S
        with contextlib.suppress(OSError):
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([self._answers], [], [], left)[0]:
                    self._end_child()                   # stuck: drawn here instead
                    chunks = []
                    break
                chunk = os.read(self._answers, 1 << 16)
                if not chunk:
                    break
                chunks.append(chunk)
        if self._sender is not None:
            self._sender.join()
        self._reap(block=True)
        try:
            titles, said = pickle.loads(b"".join(chunks))
        except Exception:                               # nothing or a part: none written
            return frozenset()
        if said:                                        # the child's warnings, said here
            import sys

            sys.stderr.write(said)
        return frozenset(t for t in titles if t in TITLES)

    def close(self) -> None:
        """End the child if it got no job (it reads the end of the pipe after loading) and
        reap it; nothing to do after :meth:`wait`."""
        if self.pid is None:
            return
        self._no_job()
        self._reap(block=False)

    def _no_job(self) -> None:
        """Tell a child that got no job so (it then leaves), and close the job pipe."""
        if self._jobs < 0:
            return
        with contextlib.suppress(OSError):
            os.write(self._jobs, bytes(_LENGTH))
        os.close(self._jobs)
        self._jobs = -1

    def _end_child(self) -> None:
        """A child that did not answer in time: ended (its fork dies with it)."""
        if self.pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)

    def _reap(self, block: bool) -> None:
        pid, self.pid = self.pid, None
        if self._answers >= 0:
            os.close(self._answers)
            self._answers = -1
        if pid is None:
            return
        with contextlib.suppress(ChildProcessError):
            if block:
                os.waitpid(pid, 0)
            elif os.waitpid(pid, os.WNOHANG)[0] == 0:     # still loading: reaped when done
                threading.Thread(target=_reap_later, args=(pid,), daemon=True,
                                 name="udetask-figure-reaper").start()


def _above_stdio(fd: int) -> int:
    """``fd`` moved to 3 or above (a caller started with 0, 1 or 2 closed gets them from
    ``os.pipe``, and the child puts /dev/null there)."""
    if fd > 2:
        return fd
    import fcntl

    moved = fcntl.fcntl(fd, fcntl.F_DUPFD, 3)
    os.close(fd)
    return moved


def _read_exactly(fd: int, size: int) -> bytes:
    """``size`` bytes of ``fd``, or fewer if it ends first."""
    parts, left = [], size
    while left > 0:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            break
        parts.append(chunk)
        left -= len(chunk)
    return b"".join(parts)


def _reap_later(pid: int) -> None:
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)


def _serve(parent: int, jobs: int, answers: int) -> None:
    """The child: load matplotlib, read the job (to the pipe's end), draw, answer with the
    titles written and what was said meanwhile (warnings, log lines), which the parent
    prints.  The child holds none of the caller's streams (0, 1 and 2 are /dev/null: a caller
    reading the command's output sees its end when the parent exits) and runs only its own
    exit handlers (matplotlib's, which removes a temporary cache folder it made)."""
    import io
    import sys

    quiet = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(quiet, fd)
    os.close(quiet)
    said = io.StringIO()
    sys.stdout = sys.stderr = said
    from udetask.results import plots

    plots.preload()
    size = int.from_bytes(_read_exactly(jobs, _LENGTH).ljust(_LENGTH, b"\0"), "little")
    job = _read_exactly(jobs, size) if size else b""
    os.close(jobs)
    if len(job) != size or not job:               # the parent needed no figures (or died)
        return
    results, folder = pickle.loads(job)
    written = draw_halves(results, Path(folder), plots.draw, parent)
    with os.fdopen(answers, "wb") as pipe:
        pipe.write(pickle.dumps((sorted(written), said.getvalue())))


def _leave(code: int) -> None:
    """The child's end: its exit handlers, then out without Python's finalisation."""
    import atexit

    with contextlib.suppress(BaseException):
        atexit._run_exitfuncs()
    os._exit(code)


def draw_halves(results: Mapping[str, Any], folder: Path,
                draw: Callable[[Mapping[str, Any], Path, Iterable[str]], None],
                parent: int | None = None) -> set[str]:
    """Draw :data:`HALVES` [0] here and [1] in a fork of this process, at once; the titles
    whose files are complete.  Both die with ``parent`` (if given) from then on, this
    process's fork with it.  What the fork says (to ``sys.stderr``, a text buffer in the
    figure process) comes back to this process's ``sys.stderr``.  The fork leaves without
    exit handlers (they are this process's: matplotlib's removes a cache folder this process
    still reads).  Forking first, before any thread of ``die_with_parent`` starts."""
    import io
    import sys

    from udetask.interrupts import die_with_parent

    me = os.getpid()
    words_read, words_write = os.pipe()
    fork = os.fork()
    if fork == 0:
        code, said = 1, None
        try:
            os.close(words_read)
            said = sys.stderr if isinstance(sys.stderr, io.StringIO) else None
            if said is not None:                    # (a copy of this process's so far)
                said.seek(0)
                said.truncate()
            die_with_parent(me)
            draw(results, folder, HALVES[1])
            code = 0
        finally:
            with contextlib.suppress(BaseException):
                if said is not None and said.getvalue():
                    os.write(words_write, said.getvalue().encode())
            os._exit(code)
    os.close(words_write)
    if parent is not None:
        die_with_parent(parent)
    written: set[str] = set()
    try:
        draw(results, folder, HALVES[0])
        written |= HALVES[0]
    except Exception:                               # the parent draws what is missing
        pass
    finally:                                        # the fork is waited for in any case
        words = b""
        with contextlib.suppress(OSError):
            while chunk := os.read(words_read, 1 << 16):
                words += chunk
        os.close(words_read)
        _, status = os.waitpid(fork, 0)
    if words:
        sys.stderr.write(words.decode(errors="replace"))
    if status == 0:
        written |= HALVES[1]
    return written
