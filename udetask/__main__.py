"""``python -m udetask`` and the ``udetask`` command: the command line, with a Ctrl-C during
start-up (while modules are still being imported) a clean exit too, and no time spent after
the work on Python's finalisation (:func:`command`)."""

from __future__ import annotations

import sys


def _terminated(signum: int | None = None, frame: object = None) -> None:
    """SIGTERM before udetask's own handlers are in place: as Ctrl-C (its default action
    killed the process without a word)."""
    raise KeyboardInterrupt


def main() -> None:
    """Entry point of the ``udetask`` command."""
    import signal

    try:
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _terminated)
        from udetask.interrupts import STANDALONE, interrupt_again, standalone_handler

        STANDALONE[0] = True
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, standalone_handler)
            sys.unraisablehook = interrupt_again
        if signal.getsignal(signal.SIGTERM) is _terminated:      # SIGTERM: as Ctrl-C
            signal.signal(signal.SIGTERM, standalone_handler)
        from udetask.cli import main as cli
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        sys.stderr.write("error: interrupted; nothing was written\n")
        _exit(130)
    try:
        cli()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    from udetask.interrupts import RECEIVED

    if RECEIVED[0]:     # everything is written and said: leave before Python's finalisation,
        _exit(code)     # which restores the default SIGINT action a late Ctrl-C would meet
    sys.exit(code)


def command() -> None:
    """The ``udetask`` program: :func:`main`, then out of the process as soon as everything is
    written and said.  Python's finalisation (tearing down some 45,000 objects and the
    modules of numpy, Pinocchio, pydantic and matplotlib) took 0.12-0.2 s of a 1.0-1.5 s
    ``udetask run`` on the 2-core VM and did nothing a user can see: the exit handlers still
    run (the derivative worker is stopped, log handlers are flushed), the standard streams are
    flushed and every file udetask writes is closed by then.  While another non-daemon thread
    is alive, the ordinary exit waits for it.

    BLAS runs one thread per process unless the user's environment sets a thread count
    (OPENBLAS_, MKL_, OMP_ or GOTO_NUM_THREADS): udetask's matrices are small (the step-size
    check's closed-loop Jacobian, a few hundred rows at most), where OpenBLAS's threads cost
    more than they give (the adaptive NN's 173 x 173 eigenproblem: 29 ms in one thread, 36-93
    ms in two on the 2-core VM), and a compare or a campaign already keeps every core busy
    with processes (as Dask's workers do).

    pydantic's plugins are off unless the environment says otherwise
    (``PYDANTIC_DISABLE_PLUGINS``): looking for them reads the entry points of every installed
    distribution (20-40 ms of each command's start-up, and of each compare or campaign
    worker's), and udetask's command validates its configs with none (a plugin controller's
    own code may still use pydantic as it likes: only pydantic's validation hooks are off)."""
    import os

    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "1")

    counts = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS", "GOTO_NUM_THREADS")
    if not any(name in os.environ for name in counts):      # before numpy is loaded
        os.environ["OPENBLAS_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = "1"
    try:
        main()
    except SystemExit as exc:     # main() always ends so, with an int code
        import threading

        if any(t.is_alive() and not t.daemon for t in threading.enumerate()
               if t is not threading.main_thread()):
            raise
        import atexit

        atexit._run_exitfuncs()
        _exit(exc.code if isinstance(exc.code, int) else 1)


def _exit(code: int) -> None:
    import contextlib
    import os

    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    command()
