"""The viewer's server: a child of udetask that dies with it on any signal (SIGTERM, SIGKILL of
udetask, SIGHUP of a closed terminal), listens on 127.0.0.1 only unless --host says otherwise,
and prints the URL it binds.  Ctrl-C closes a finished run's viewer with exit 0; --open without
a usable browser says so in one line.

No test waits a fixed time: each waits for the readiness line on stderr, or polls for a
process's exit, with a generous deadline."""

from __future__ import annotations

import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import time

import pytest
from conftest import CONFIGS

psutil = pytest.importorskip("psutil")
pytestmark = pytest.mark.slow
DEADLINE_S = 60.0
UDETASK = [sys.executable, "-m", "udetask"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("server") / "run"
    subprocess.run([*UDETASK, "run", str(CONFIGS / "twolink.yaml"), "--set",
                    "simulation.duration=0.5", "--out", str(out), "--quiet"],
                   check=True, timeout=300, capture_output=True)
    return out


class Viewer:
    """``udetask ARGS`` in a session of its own (the test's signals reach only it), read
    until it prints the viewer's URL."""

    def __init__(self, args: list[str], env: dict[str, str] | None = None) -> None:
        self.proc = subprocess.Popen([*UDETASK, *args], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                     start_new_session=True, env=env)
        self.err = ""
        try:
            self.url = self._wait_for(r"meshcat: (http://\S+)").group(1)
            servers = [p for p in psutil.Process(self.proc.pid).children(recursive=True)
                       if "udetask.viz.server" in _cmdline(p)]
            assert len(servers) == 1, servers
        except BaseException:
            self.kill()
            raise
        self.server = servers[0]

    def _wait_for(self, pattern: str) -> re.Match:
        deadline = time.monotonic() + DEADLINE_S
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stderr, selectors.EVENT_READ)
            while (m := re.search(pattern, self.err)) is None:
                left = deadline - time.monotonic()
                assert left > 0, f"no {pattern!r} within {DEADLINE_S:g} s:\n{self.err}"
                if sel.select(timeout=left):
                    chunk = os.read(self.proc.stderr.fileno(), 65536)
                    assert chunk, f"udetask exited ({self.proc.wait()}):\n{self.err}"
                    self.err += chunk.decode()
        return m

    def listening(self) -> set[tuple[str, int]]:
        return {(c.laddr.ip, c.laddr.port) for c in self.server.net_connections("inet")
                if c.status == psutil.CONN_LISTEN}

    def finish(self) -> int:
        """udetask's exit code and everything it printed (waits with the deadline)."""
        _, rest = self.proc.communicate(timeout=DEADLINE_S)
        self.err += rest.decode()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _cmdline(proc) -> str:
    """A process's command line ("" for one that already exited, e.g. a browser that failed)."""
    try:
        return " ".join(proc.cmdline())
    except psutil.Error:
        return ""


def _gone(proc) -> bool:
    """Exited (a zombie waiting for its new parent to reap it holds no port either)."""
    try:
        return proc.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def _wait_gone(proc) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not _gone(proc):
        assert time.monotonic() < deadline, f"server {proc.pid} still running"
        time.sleep(0.05)         # polling interval, not a wait for something to happen


def test_the_server_listens_on_loopback_only_and_ctrl_c_closes_it_with_exit_0(run_dir):
    viewer = Viewer(["view", str(run_dir)])
    try:
        listening = viewer.listening()
        m = re.match(r"http://([\d.]+):(\d+)/static/", viewer.url)
        assert m, viewer.url
        assert (m.group(1), int(m.group(2))) in listening         # the URL is what it binds
        assert {ip for ip, _ in listening} == {"127.0.0.1"}, listening
        viewer.proc.send_signal(signal.SIGINT)
        assert viewer.finish() == 0, viewer.err
    finally:
        viewer.kill()
    assert "Traceback" not in viewer.err and "error" not in viewer.err, viewer.err
    _wait_gone(viewer.server)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL, signal.SIGHUP],
                         ids=["SIGTERM", "SIGKILL", "SIGHUP"])
def test_no_server_is_left_when_udetask_is_ended_by_a_signal(run_dir, sig):
    viewer = Viewer(["view", str(run_dir)])
    try:
        os.kill(viewer.proc.pid, sig)       # udetask alone: its server must follow by itself
        viewer.finish()
        _wait_gone(viewer.server)
    finally:
        viewer.kill()
        if not _gone(viewer.server):
            viewer.server.kill()


def test_host_sets_the_address_served_and_printed(run_dir):
    try:
        socket.getaddrinfo("::1", 0, socket.AF_INET6)
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
    except OSError:
        pytest.skip("no IPv6 loopback here")
    viewer = Viewer(["view", str(run_dir), "--host", "::1"])
    try:
        port = int(re.match(r"http://\[::1\]:(\d+)/static/", viewer.url).group(1))
        assert {ip for ip, p in viewer.listening() if p == port} == {"::1"}
        viewer.proc.send_signal(signal.SIGINT)
        assert viewer.finish() == 0, viewer.err
    finally:
        viewer.kill()


def test_ctrl_c_on_a_finished_runs_viewer_exits_0(tmp_path):
    viewer = Viewer(["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=0.2",
                     "--out", str(tmp_path / "run"), "--quiet", "--viz"])
    try:
        viewer.proc.send_signal(signal.SIGINT)
        assert viewer.finish() == 0, viewer.err
    finally:
        viewer.kill()
    assert "interrupted" not in viewer.err and "viewer closed" in viewer.err, viewer.err
    assert (tmp_path / "run" / "metrics.json").is_file()


def test_open_without_a_usable_browser_says_so_in_one_line(run_dir):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY",
                                                              "TERM")}
    env["BROWSER"] = "false"        # a browser that fails to start
    viewer = Viewer(["view", str(run_dir), "--open"], env=env)
    try:
        viewer._wait_for(r"--open: .*\n")
        viewer.proc.send_signal(signal.SIGINT)
        assert viewer.finish() == 0, viewer.err
    finally:
        viewer.kill()
    lines = [line for line in viewer.err.splitlines() if "browser" in line]
    assert len(lines) == 1 and lines[0].startswith("warning: --open: no usable browser"), \
        viewer.err
    assert viewer.url in lines[0]
