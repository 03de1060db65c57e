"""meshcat's server as a child of udetask that never outlives it and listens on one address.

meshcat starts its server (``meshcat.servers.zmqserver``) in a session of its own, killed only
by an ``atexit`` hook: after SIGTERM, SIGKILL or a closed terminal it stays, orphaned, on ports
7000/6000, and its web server listens on every interface (``0.0.0.0`` and ``[::]``) whatever
URL it prints.  Here the same bridge (meshcat's ``ZMQWebSocketBridge``) runs in a child that

* dies with udetask: it stays in udetask's process group (a closed terminal's SIGHUP reaches
  both), and :func:`udetask.interrupts.die_with_parent` has the kernel kill it when udetask
  dies by any signal, SIGKILL included (``PR_SET_PDEATHSIG``; a watchdog elsewhere);
* ignores Ctrl-C: udetask decides when the viewer closes, then terminates it;
* serves the web page on ``--host`` only (default ``127.0.0.1``), trying the next port while
  one is taken; the ZeroMQ channel, which only udetask talks to, is always on ``127.0.0.1``;
* prints ``zmq_url=...`` and ``web_url=...`` on stdout once it listens (the readiness lines),
  the web URL naming the address it bound; or ``bind_error=...`` if ``--host`` cannot be
  listened on.

Run as ``python -m udetask.viz.server --parent PID --host HOST``; :func:`start_server` does it.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import selectors
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from udetask.errors import ConfigError, UdetaskError

LOOPBACK = "127.0.0.1"
#: the web server's first port (meshcat's default); the next free one is taken if in use
FIRST_WEB_PORT = 7000
PORT_ATTEMPTS = 100
#: how long udetask waits for the server's readiness lines (generous: a loaded 2-core machine)
READY_TIMEOUT_S = 60.0
#: how long a terminated server may take to exit before it is killed
STOP_TIMEOUT_S = 5.0


class ViewerServerError(UdetaskError):
    """The viewer's server could not be started (it exited, or never said it was ready)."""


def web_url(host: str, port: int) -> str:
    """The page's URL on ``host`` (an IPv6 address in brackets)."""
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/static/"


def check_host(host: str) -> str:
    """Refuse, before anything is simulated, a ``--host`` that cannot be listened on (not an
    address of this machine, or a name that does not resolve): every address it names is
    bound once on a free port and released."""
    import socket

    try:
        infos = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
        for family, kind, proto, _, address in infos:
            with socket.socket(family, kind, proto) as probe:
                probe.bind(address)
    except OSError as exc:
        raise ConfigError("--host", f"cannot serve the viewer on {host!r} "
                          f"({exc.strerror or exc}); give an address of this machine, "
                          f"e.g. {LOOPBACK}") from None
    return host


def _bridge_class():
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class HostBridge(ZMQWebSocketBridge):
        """meshcat's bridge, its ZeroMQ socket on the loopback address and its web server
        listening on ``web_host`` only, from :data:`FIRST_WEB_PORT` on."""

        def __init__(self, web_host: str) -> None:
            self.web_host = web_host
            self.web_port: int | None = None
            # meshcat formats the ZeroMQ address from ``host`` and calls app.listen(port) once
            super().__init__(host=LOOPBACK, port=FIRST_WEB_PORT)
            self.web_url = web_url(web_host, self.web_port)

        def make_app(self):
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port: int, **kwargs):
                for candidate in range(port, port + PORT_ATTEMPTS):
                    try:
                        server = listen(candidate, address=self.web_host, **kwargs)
                    except OSError as exc:
                        if exc.errno == errno.EADDRINUSE:
                            continue
                        raise
                    self.web_port = candidate
                    return server
                raise OSError(errno.EADDRINUSE, f"ports {port}-{port + PORT_ATTEMPTS - 1} "
                                                "are all in use")

            app.listen = listen_on_host
            return app

    return HostBridge


def main(argv: list[str] | None = None) -> None:
    """The server process: die with the parent, listen, say so, serve until terminated."""
    parser = argparse.ArgumentParser(prog="python -m udetask.viz.server")
    parser.add_argument("--parent", type=int, required=True)
    parser.add_argument("--host", default=LOOPBACK)
    args = parser.parse_args(argv)
    from udetask.interrupts import die_with_parent

    die_with_parent(args.parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        bridge = _bridge_class()(args.host)
    except OSError as exc:          # the address is not this machine's, or every port is taken
        print(f"bind_error={exc.strerror or exc}", flush=True)
        sys.exit(1)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    bridge.run()


@dataclass
class ViewerServer:
    """A running server child: where to send the scene (``zmq_url``) and the page's URL."""

    process: subprocess.Popen
    zmq_url: str
    web_url: str

    def wait(self) -> int:
        """Block until the server exits (it does not on its own: Ctrl-C ends the wait)."""
        return self.process.wait()

    def stop(self) -> None:
        """Terminate the server and reap it (killed if it does not exit in time)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        with contextlib.suppress(OSError):
            self.process.stdout.close()


def _readiness(proc: subprocess.Popen, deadline: float) -> dict[str, str]:
    """The ``key=value`` lines the server prints until both URLs are known."""
    found: dict[str, str] = {}
    buffer = b""
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while not {"zmq_url", "web_url"} <= found.keys() and "bind_error" not in found:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            if not sel.select(timeout=left):
                continue
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:               # the server exited
                break
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                key, sep, value = line.decode("utf-8", "replace").strip().partition("=")
                if sep:
                    found[key] = value
    return found


def start_server(host: str = LOOPBACK, timeout: float = READY_TIMEOUT_S) -> ViewerServer:
    """Start the server child and wait (at most ``timeout`` s) until it listens.

    Raises :class:`ConfigError` (``--host``) when ``host`` cannot be listened on, and
    :class:`ViewerServerError` when the server exits or stays silent.  The kernel's
    parent-death signal follows the calling *thread*: call this from the thread that keeps the
    viewer (the command line's main thread).
    """
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "udetask.viz.server", "--parent", str(os.getpid()),
         "--host", host],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    server = ViewerServer(proc, "", "")
    try:
        found = _readiness(proc, time.monotonic() + timeout)
    except TimeoutError:
        server.stop()
        raise ViewerServerError(f"the viewer's server did not start within {timeout:g} s"
                                ) from None
    except BaseException:
        server.stop()
        raise
    if "bind_error" in found:
        server.stop()
        raise ConfigError("--host", f"cannot serve the viewer on {host!r} "
                          f"({found['bind_error']}); give an address of this machine, "
                          f"e.g. {LOOPBACK}")
    if not {"zmq_url", "web_url"} <= found.keys():
        server.stop()
        raise ViewerServerError(f"the viewer's server exited before it listened "
                                f"(exit code {proc.returncode}); is meshcat installed?")
    server.zmq_url, server.web_url = found["zmq_url"], found["web_url"]
    return server


if __name__ == "__main__":
    main()
