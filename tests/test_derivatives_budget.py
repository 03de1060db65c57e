"""sympy has a budget: its worker is killed past it and the expression refused naming the
field; a worker never outlives the process that started it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

from udetask import derivatives
from udetask.errors import ConfigError
from udetask.references import TimeFunctions

#: legal (463 characters, 40 levels deep) and slow: four towers t**...**(t+i) multiplied take
#: sympy 40 s on the 2-core VM, whose second derivative is 3 MB of JSON
HEAVY = "*".join("(" + "t**" * 36 + f"(t+{i}))" for i in range(1, 5))
#: how long a test waits for a process to reach the state it checks (a bound, not a wait)
PATIENCE_S = 600.0

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """An empty cache, nothing in memory and no worker."""
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    derivatives._stop_worker()
    yield
    derivatives._stop_worker()


def _workers(parent: int) -> list[int]:
    """The live derivative workers whose parent is ``parent``."""
    found = []
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                command = fh.read()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[1]) == parent \
                and derivatives._WORKER_MAIN.encode() in command:
            found.append(pid)
    return found


def test_the_text_is_refused_naming_the_field_when_sympy_overruns_its_budget(fresh,
                                                                            monkeypatch):
    assert len(HEAVY) <= 500
    monkeypatch.setattr(derivatives, "DERIVATIVE_BUDGET_S", 2.0)
    with pytest.raises(ConfigError, match=r"within 2 s \(the expression is too large\); write "
                                          r"a shorter one") as info:
        TimeFunctions(["sin(t)", HEAVY], "reference.desired")
    assert info.value.field == "reference.desired[1]"
    assert _workers(os.getpid()) == []                      # killed, and reaped
    vals = TimeFunctions(["t*sin(t)"], "f").evaluate(np.array([0.0]))   # a new worker
    assert vals[0, 2, 0] == 2.0


def test_the_caller_never_imports_sympy_and_one_worker_serves_its_texts(fresh):
    probe = ("import sys\nfrom udetask import derivatives\n"
             "from udetask.references import TimeFunctions\n"
             "TimeFunctions(['sin(t)', 'cos(2*t)', 't**3'], 'f')\n"
             "print('sympy' in sys.modules, len(derivatives._WORKER))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env=dict(os.environ), cwd=ROOT, timeout=PATIENCE_S, check=True)
    assert out.stdout.split() == ["False", "1"]


def _wait_until(condition) -> bool:
    deadline = time.monotonic() + PATIENCE_S
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("how", ["killed", "interrupted"])
def test_a_worker_never_outlives_its_caller(fresh, how):
    probe = ("from udetask.references import TimeFunctions\n"
             f"TimeFunctions([{HEAVY!r}], 'f')\n")
    proc = subprocess.Popen([sys.executable, "-c", probe], env=dict(os.environ), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        _wait_until(lambda: _workers(proc.pid) or proc.poll() is not None)
        assert _workers(proc.pid), "no worker started"
        worker = _workers(proc.pid)[0]
        if how == "killed":
            proc.kill()
        else:                                   # Ctrl-C reaches the whole process group
            os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=PATIENCE_S)
        assert _wait_until(lambda: not os.path.exists(f"/proc/{worker}/cmdline")
                           or not _alive(worker)), "the worker outlived its caller"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_an_idle_worker_leaves_and_is_replaced_when_needed(fresh, monkeypatch):
    monkeypatch.setattr(derivatives, "WORKER_IDLE_S", 0.2)
    TimeFunctions(["sin(3*t)"], "f")
    first = derivatives._WORKER[0].proc
    assert first.wait(timeout=PATIENCE_S) == 0              # it left on its own
    vals = TimeFunctions(["t**2*cos(t)"], "f").evaluate(np.array([0.0]))
    assert vals[0, 2, 0] == 2.0
    assert derivatives._WORKER[0].proc is not first
