"""``python -m udetask`` and the ``udetask`` command: the command line, with a Ctrl-C during
start-up (while modules are still being imported) a clean exit too."""

from __future__ import annotations

import sys


def main() -> None:
    """Entry point of the ``udetask`` command."""
    try:
        from udetask.interrupts import STANDALONE

        STANDALONE[0] = True
        from udetask.cli import main as cli
    except KeyboardInterrupt:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
        sys.stderr.write("error: interrupted; nothing was written\n")
        sys.exit(130)
    cli()


if __name__ == "__main__":
    main()
