"""Shared fixtures: the paper's two-link arm and its closed forms (section 4.1)."""

from __future__ import annotations

import contextlib
import os
import pty
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

# udetask's loop is the compiled engine: without it the suite fails here (never skips); the
# error says how to build it
from udetask.engine import core

core()

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
DATA = Path(__file__).resolve().parent / "data"

# Table I, with l_ci = l_i / 2
m1, m2, l1, l2, I1, I2, g0 = 2.0, 0.85, 0.35, 0.31, 0.06125, 0.02042, 9.81
lc1, lc2 = l1 / 2, l2 / 2


def closed_form(q: np.ndarray, dq: np.ndarray):
    """M0, C0, G0 and J of section 4.1, written out independently of Pinocchio."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
    M12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
    M22 = m2 * lc2**2 + I2
    M = np.array([[M11, M12], [M12, M22]])
    h = m2 * l1 * lc2 * s2
    C = np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])
    G = np.array([(m1 * lc1 + m2 * l1) * g0 * np.cos(q[0]) + m2 * lc2 * g0 * np.cos(q[0] + q[1]),
                  m2 * lc2 * g0 * np.cos(q[0] + q[1])])
    s1, s12, c1, c12 = np.sin(q[0]), np.sin(q[0] + q[1]), np.cos(q[0]), np.cos(q[0] + q[1])
    J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    return M, C, G, J


@pytest.fixture(scope="session")
def twolink():
    from udetask.robot import Robot

    return Robot.from_urdf(ROOT / "robots" / "twolink.urdf", "tip", ["x", "z"],
                           load_visuals=False)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def load(name: str = "twolink.yaml", *overrides: str):
    """A config from configs/ with --set style overrides."""
    from udetask.loading import load_config

    return load_config(CONFIGS / name, list(overrides))


@pytest.fixture(autouse=True, scope="session")
def _private_derivative_cache(tmp_path_factory):
    """The tests write their own derivative cache, never the user's."""
    os.environ["UDETASK_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    yield


# --- a udetask command as a user runs it, watched for the moments a test needs -------------

#: how long a test waits for a process to reach a moment it synchronises on.  Generous: the
#: machine may be loaded (the suite shares 2 cores with other work); a readiness signal ends
#: the wait, never the clock.
DEADLINE_S = 600.0

_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
_BAR = re.compile(r"t=\s*(\d+(?:\.\d+)?)/\S+ s")


def imported(module: str) -> re.Pattern[str]:
    """The ``-X importtime`` line Python writes on stderr when ``module``'s import finishes."""
    return re.compile(rf"^import time:[^\n]*\|\s*{re.escape(module)}\s*$", re.M)


def caught_signals(pid: int) -> set[int]:
    """The signals ``pid`` has a handler for (SigCgt of /proc/PID/status; Linux)."""
    return _signal_set(pid, "SigCgt")


def _signal_set(pid: int, field: str) -> set[int]:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    mask = int(line.split()[1], 16)
                    return {s for s in range(1, 65) if mask >> (s - 1) & 1}
    except (FileNotFoundError, ProcessLookupError):
        pass
    return set()


def children(pid: int) -> list[int]:
    """The process ids whose parent is ``pid``."""
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True).stdout
    return [int(p) for p in out.split()]


def wait_until(condition, what: str, seconds: float = DEADLINE_S):
    """Poll ``condition()`` until it returns something true (returned); fail after
    ``seconds`` naming ``what``."""
    deadline = time.monotonic() + seconds
    while not (value := condition()):
        assert time.monotonic() < deadline, f"no sign of {what} within {seconds:g} s"
        time.sleep(0.1)
    return value


def ready_workers(pid: int) -> list[int]:
    """``compare``'s worker processes of ``pid`` that ran their initializer, which installs a
    SIGTERM handler (so a Ctrl-C from then on stops their run instead of killing them)."""
    return [w for w in children(pid) if signal.SIGTERM in caught_signals(w)]


class Command:
    """``python -m udetask ARGS`` in its own session (a signal to its group is what a
    terminal's Ctrl-C sends), with its stderr on a pseudo-terminal, read as it comes.

    Two readiness signals the command gives anyway, so no test waits a fixed time:

    * Python's ``-X importtime`` writes a line naming each module when its import finishes,
      which marks the command's start-up phases (:func:`imported`);
    * on a terminal, ``run`` draws its progress bar once its loop has called back, with the
      simulated time ``t=``: :meth:`wait_for_run` returns when it shows t > 0.
    """

    def __init__(self, args: list[str], cwd: Path | str | None = None) -> None:
        master, terminal = pty.openpty()
        env = {**os.environ, "TERM": "xterm", "COLUMNS": "120"}
        self.proc = subprocess.Popen(
            [sys.executable, "-X", "importtime", "-m", "udetask", *args],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=terminal, cwd=cwd,
            env=env, start_new_session=True)
        os.close(terminal)
        self.pid = self.proc.pid
        self._raw = bytearray()
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, args=(master,), daemon=True)
        self._reader.start()

    def _read(self, fd: int) -> None:
        try:
            while True:
                try:
                    chunk = os.read(fd, 65536)
                except OSError:              # EIO: every writer closed the terminal
                    break
                if not chunk:
                    break
                with self._changed:
                    self._raw.extend(chunk)
                    self._changed.notify_all()
        finally:
            os.close(fd)

    @property
    def output(self) -> str:
        """Everything written on stderr so far, terminal control sequences removed."""
        with self._changed:
            raw = bytes(self._raw)
        return _ANSI.sub("", raw.decode("utf-8", errors="replace"))

    def wait_for(self, pattern: re.Pattern[str], what: str,
                 accept=lambda match: True) -> re.Match[str]:
        """Block until ``pattern`` appears on stderr (and ``accept`` takes the match)."""
        deadline = time.monotonic() + DEADLINE_S
        while True:
            for match in pattern.finditer(self.output):
                if accept(match):
                    return match
            if self.proc.poll() is not None and not self._reader.is_alive():
                raise AssertionError(f"the command ended (exit {self.proc.returncode}) before "
                                     f"{what}:\n{self.messages()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no sign of {what} within {DEADLINE_S:g} s")
            with self._changed:
                self._changed.wait(timeout=0.5)

    def wait_for_run(self) -> float:
        """Block until the run's loop is under way (its progress bar shows t > 0); return t."""
        match = self.wait_for(_BAR, "the run's progress bar",
                              accept=lambda m: float(m.group(1)) > 0)
        return float(match.group(1))

    def signal(self, sig: int, group: bool = True) -> None:
        """Send ``sig`` (to the whole group, as a terminal does, unless ``group`` is False)
        and return once the kernel delivered it to the command, so a second one is a second
        delivery rather than merged with the first while pending."""
        try:
            (os.killpg if group else os.kill)(self.pid, sig)
        except ProcessLookupError:            # it has already exited: nothing to deliver
            return
        deadline = time.monotonic() + DEADLINE_S
        while self.proc.poll() is None and time.monotonic() < deadline and (
                sig in _signal_set(self.pid, "SigPnd") | _signal_set(self.pid, "ShdPnd")):
            time.sleep(0.01)

    def finish(self, timeout: float = DEADLINE_S) -> tuple[int, str]:
        """(exit code, the lines udetask wrote on stderr: no import times, no bar)."""
        code = self.proc.wait(timeout=timeout)
        self._reader.join(timeout=timeout)
        return code, self.messages()

    def messages(self) -> str:
        """What udetask itself said on stderr (Python's import times and the bar left out)."""
        lines = re.split(r"\r\n|\r|\n", self.output)
        return "\n".join(line for line in lines if line.strip()
                         and not line.startswith("import time:") and not _BAR.search(line))

    def kill(self) -> None:
        """End the command's whole group (what a test leaves running when it fails)."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.pid, signal.SIGKILL)
            self.proc.wait(timeout=60)


@pytest.fixture
def udetask_command():
    """Start :class:`Command` objects; any still running when the test ends are killed."""
    started: list[Command] = []

    def start(*args: str, cwd: Path | str | None = None) -> Command:
        cmd = Command(list(args), cwd)
        started.append(cmd)
        return cmd

    yield start
    for cmd in started:
        cmd.kill()
