"""``python -m udetask`` and the ``udetask`` command: the command line, with a Ctrl-C during
start-up (while modules are still being imported) a clean exit too."""

from __future__ import annotations

import sys


def main() -> None:
    """Entry point of the ``udetask`` command."""
    try:
        from udetask.interrupts import STANDALONE, interrupt_again, standalone_handler

        STANDALONE[0] = True
        import signal

        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, standalone_handler)
            sys.unraisablehook = interrupt_again
        from udetask.cli import main as cli
    except KeyboardInterrupt:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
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


def _exit(code: int) -> None:
    import contextlib
    import os

    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
