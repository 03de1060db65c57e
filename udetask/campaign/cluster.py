"""Connecting to a Dask scheduler (``udetask campaign --scheduler``) with a deadline.

Dask's own ``timeout`` bounds the TCP connection, not the handshake: a peer that accepts the
connection and never answers (a wrong port, a stuck scheduler) would hang the campaign
forever.  The connection is therefore made in a daemon thread that is given ``timeout``
seconds in all; past it the campaign gives up with one line (and the thread dies with the
process).
"""

from __future__ import annotations

import threading
from typing import Any

from udetask.errors import ConfigError

#: how long ``--scheduler-timeout`` waits by default for the scheduler to answer, s
DEFAULT_TIMEOUT = 30.0


def connect(address: str, timeout: float = DEFAULT_TIMEOUT) -> Any:
    """A ``dask.distributed.Client`` of the scheduler at ``address``, or :class:`ConfigError`
    naming ``--scheduler`` when Dask is missing, the address is unreachable, or the scheduler
    does not answer within ``timeout`` seconds."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ConfigError("--scheduler", "needs Dask: pip install 'udetask[cluster]'") from None
    box: dict[str, Any] = {}

    def attempt() -> None:
        try:
            box["client"] = Client(address, timeout=f"{timeout}s")
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=attempt, name="udetask-scheduler-connect", daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        raise ConfigError("--scheduler", f"{address!r} accepted the connection but did not "
                          f"answer within {timeout:g} s; check that a Dask scheduler listens "
                          "there, or give it longer with --scheduler-timeout")
    error = box.get("error")
    if isinstance(error, (OSError, TimeoutError, ValueError)):
        raise ConfigError("--scheduler", f"cannot reach {address!r} ({error})") from None
    if error is not None:
        raise error
    return box["client"]
