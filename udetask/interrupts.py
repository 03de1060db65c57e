"""Ctrl-C and SIGTERM as a flag: a run stops at its next step, a writer finishes its folder.

Raising KeyboardInterrupt asynchronously is not safe inside the loop: the signal may land while
compiled kernels are calling back into Python (which turns it into a SystemError), or while a
results folder is half written.  During a run or a write, the handlers below only set a flag;
the loop checks it once per step, and a writer checks it when its folder is complete.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

_FLAG = [False]
#: set by the ``udetask`` command itself (not when the CLI runs inside another program)
STANDALONE = [False]
#: any Ctrl-C or SIGTERM seen in this process (the command then exits without Python's
#: finalisation, during which a further Ctrl-C would kill it with the default action)
RECEIVED = [False]


def standalone_handler(signum: int | None = None, frame: object = None) -> None:
    """SIGINT and SIGTERM handler of the ``udetask`` command outside runs and writes: the
    first Ctrl-C or SIGTERM raises KeyboardInterrupt (handled into one line and exit 130),
    later ones are ignored, so a second one while the first is being handled cannot kill the
    process mid-message (SIGTERM's default action killed it without a word)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    RECEIVED[0] = True
    _FLAG[0] = True      # should a library swallow the KeyboardInterrupt, the run still stops
    raise KeyboardInterrupt


def interrupt_again(unraisable) -> None:
    """``sys.unraisablehook`` of the ``udetask`` command: the KeyboardInterrupt that
    :func:`standalone_handler` raised inside a callback Python cannot raise from (an import's
    module-lock cleanup, a finaliser) would be printed as "Exception ignored" and lost; it is
    delivered again instead, where the main thread can raise it.  Anything else goes to the
    default hook."""
    import _thread
    import sys

    if issubclass(unraisable.exc_type, KeyboardInterrupt) and STANDALONE[0]:
        signal.signal(signal.SIGINT, standalone_handler)
        # from another thread, a moment later: delivered once this hook has returned (a
        # signal raised here would be raised inside the hook, and ignored again)
        later = threading.Timer(0.01, _thread.interrupt_main, args=(signal.SIGINT,))
        later.daemon = True
        later.start()
        return
    sys.__unraisablehook__(unraisable)


#: the signals a worker process handles itself (and that its start-up must not see)
WORKER_SIGNALS = {signal.SIGINT, signal.SIGTERM}


@contextlib.contextmanager
def workers_start_deaf() -> Iterator[None]:
    """Around the calls that fork worker processes (a pool's first submit): SIGINT and
    SIGTERM are blocked in this thread, so a child inherits them blocked and a Ctrl-C that
    lands during its start-up waits for it to install its own handlers
    (:func:`worker_listens`) instead of running the parent's handler there (a traceback of
    multiprocessing's bootstrap).  The parent handles a signal that came meanwhile as soon as
    this block ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, WORKER_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def worker_listens(handler) -> None:
    """In a worker's initializer: install ``handler`` for SIGINT and SIGTERM, then take the
    signals that :func:`workers_start_deaf` kept back (one that came meanwhile is handled
    now, by ``handler``)."""
    for sig in WORKER_SIGNALS:
        signal.signal(sig, handler)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, WORKER_SIGNALS)


def request_interrupt(signum: int | None = None, frame: object = None) -> None:
    """Signal handler: ask the current run (or writer) to stop when it safely can."""
    _FLAG[0] = True
    RECEIVED[0] = True


def clear() -> None:
    """Forget an interrupt that was already acted on (the run stopped and says so)."""
    _FLAG[0] = False


def ignore_further() -> None:
    """In the ``udetask`` process, once its work is done or Ctrl-C was handled: further
    Ctrl-Cs while it prints and exits change nothing (a no-op inside another program)."""
    if STANDALONE[0] and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


def interrupted() -> bool:
    """True once Ctrl-C or SIGTERM arrived under :func:`as_flag`."""
    return _FLAG[0]


@contextlib.contextmanager
def as_flag(reset: bool = True) -> Iterator[None]:
    """On the main thread, make SIGINT and SIGTERM set the flag instead of raising or killing
    (where they still have their default handlers).  ``reset`` clears a flag left from before
    (a worker process keeps one set before its run began: it installed the handler itself)."""
    installed = []
    if threading.current_thread() is threading.main_thread():
        for sig, defaults in ((signal.SIGINT, (signal.default_int_handler, standalone_handler)),
                              (signal.SIGTERM, (signal.SIG_DFL, standalone_handler))):
            if signal.getsignal(sig) in defaults:
                installed.append((sig, signal.signal(sig, request_interrupt)))
        if reset and any(sig == signal.SIGINT for sig, _ in installed):
            _FLAG[0] = False
    try:
        yield
    finally:
        for sig, previous in installed:
            signal.signal(sig, previous)


@contextlib.contextmanager
def deferred() -> Iterator[list[bool]]:
    """On the main thread, SIGINT and SIGTERM are only remembered while the body runs (a
    summary, a report: what must be whole once begun); yields ``[came]``, True once one came,
    for the caller to act on afterwards.  The handlers before are put back."""
    came = [False]

    def remember(signum: int | None = None, frame: object = None) -> None:
        came[0] = True
        RECEIVED[0] = True

    installed = []
    if threading.current_thread() is threading.main_thread():
        installed = [(sig, signal.signal(sig, remember))
                     for sig in (signal.SIGINT, signal.SIGTERM)]
    try:
        yield came
    finally:
        for sig, previous in installed:
            signal.signal(sig, previous)


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """On the main thread, SIGTERM raises KeyboardInterrupt as Ctrl-C does (where it still
    has its default action, which kills the process without a word): for work that handles
    KeyboardInterrupt itself (a tune's study tells the cut trial and writes its report)."""
    previous = None
    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, standalone_handler):
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _terminate(signum: int | None = None, frame: object = None) -> None:
    RECEIVED[0] = True
    raise KeyboardInterrupt


def die_with_parent(parent: int) -> None:
    """In a worker process: never outlive ``parent``.  On Linux the kernel kills the worker when
    the parent dies (PR_SET_PDEATHSIG); elsewhere a watchdog thread notices and exits."""
    import ctypes
    import os
    import time

    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:          # the parent died before the line above
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="udetask-parent-watch", daemon=True).start()
