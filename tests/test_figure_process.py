"""compare's figure process (udetask.figure_process): the files are the same whoever draws
them (the child and its fork, or this process alone), a child that fails, dies or is
interrupted leaves the missing figures to this process, an unused child ends, a fork that
cannot start leaves the signals as they were, and the child holds none of the caller's
streams and leaves no folder of matplotlib's behind."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time

import pytest
from conftest import CONFIGS, ROOT, load

from udetask.figure_process import HALVES, TITLES, FigureProcess
from udetask.results import plots
from udetask.spec import resolve_many

pytestmark = pytest.mark.skipif(not hasattr(os, "fork") or (os.cpu_count() or 1) < 2,
                                reason="the figure process needs fork and two cores")


@pytest.fixture(scope="module")
def compared():
    specs = resolve_many(load("twolink.yaml", "simulation.duration=1"), ["ude", "idcsmc"])
    return {s.controller_name: s.run() for s in specs}


@pytest.fixture(scope="module")
def drawn_here(compared, tmp_path_factory):
    """The four files as this process alone draws them (no figure process)."""
    folder = tmp_path_factory.mktemp("alone")
    with FigureProcess() as nobody:
        written = nobody.draw(compared, folder)
    assert set(written.values()) == set(plots.FILES.values())
    return {name: (folder / name).read_bytes() for name in plots.FILES.values()}


def _same_files(folder, drawn_here):
    for name, expected in drawn_here.items():
        assert (folder / name).read_bytes() == expected, name


def test_the_titles_are_the_figures_in_order():
    assert tuple(title for title, _ in plots.FIGURES) == TITLES
    assert HALVES[0] | HALVES[1] == set(TITLES) and not HALVES[0] & HALVES[1]


def test_the_child_and_its_fork_write_the_same_files(compared, drawn_here, tmp_path):
    with FigureProcess.start() as child:
        assert child.pid is not None
        child.send(compared, tmp_path)
        assert child.wait() == frozenset(TITLES)          # all four drawn over there
    _same_files(tmp_path, drawn_here)


def test_what_meanwhile_writes_goes_on_while_the_child_draws(compared, drawn_here, tmp_path):
    called = []
    with FigureProcess.start() as child:
        written = child.draw(compared, tmp_path, meanwhile=lambda: called.append(1))
    assert called == [1] and set(written.values()) == set(plots.FILES.values())
    _same_files(tmp_path, drawn_here)


@pytest.mark.parametrize("failing", ["both halves", "the fork's half"])
def test_a_failing_child_leaves_its_figures_to_this_process(compared, drawn_here, tmp_path,
                                                            monkeypatch, failing):
    parent = os.getpid()
    draw = plots.draw

    def fails_over_there(results, folder, titles):
        titles = set(titles)
        if os.getpid() != parent and (failing == "both halves" or titles == HALVES[1]):
            (folder / plots.FILES[sorted(titles)[0]]).write_bytes(b"half a file")
            raise RuntimeError("the child fails")
        return draw(results, folder, titles)

    monkeypatch.setattr(plots, "draw", fails_over_there)     # inherited by the fork
    with FigureProcess.start() as child:
        written = child.draw(compared, tmp_path)
    assert set(written.values()) == set(plots.FILES.values())
    _same_files(tmp_path, drawn_here)                  # the partial file was replaced


def test_a_killed_child_leaves_every_figure_to_this_process(compared, drawn_here, tmp_path):
    with FigureProcess.start() as child:
        os.kill(child.pid, signal.SIGKILL)
        written = child.draw(compared, tmp_path)
    assert set(written.values()) == set(plots.FILES.values())
    _same_files(tmp_path, drawn_here)


def test_ctrl_c_does_not_reach_the_child(compared, drawn_here, tmp_path):
    with FigureProcess.start() as child:
        os.kill(child.pid, signal.SIGINT)       # at once: it is born with SIGINT blocked
        child.send(compared, tmp_path)
        assert child.wait() == frozenset(TITLES)
    _same_files(tmp_path, drawn_here)


def test_an_unused_child_ends_and_writes_nothing(tmp_path):
    before = set(tmp_path.iterdir())
    child = FigureProcess.start()
    pid = child.pid
    child.close()
    deadline = time.monotonic() + 120.0          # it ends once it has loaded matplotlib
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)                      # still there (or not yet reaped)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the unused figure process did not end")
    assert set(tmp_path.iterdir()) == before


def test_a_fork_that_fails_draws_here_and_leaves_the_signals_as_they_were(monkeypatch):
    def no_more_processes():
        raise BlockingIOError(11, "Resource temporarily unavailable")

    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    monkeypatch.setattr(os, "fork", no_more_processes)
    with FigureProcess.start() as nobody:
        assert nobody.pid is None
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before


def _read_to_the_end(pipe) -> bytes | None:
    """What ``pipe`` holds, if it reaches its end without waiting (nobody holds its writing
    end any more), else None."""
    os.set_blocking(pipe.fileno(), False)
    data = b""
    while select.select([pipe], [], [], 0)[0]:
        chunk = os.read(pipe.fileno(), 65536)
        if not chunk:
            return data
        data += chunk
    return None


def test_a_refused_compare_says_one_line_and_holds_no_stream_after_it_exits(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "udetask", "compare",
                             str(CONFIGS / "twolink.yaml"), "--set", "simulation.dt=-1",
                             "--out", str(tmp_path / "cmp")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "MPLCONFIGDIR": "/proc/none/mpl"})
    assert proc.wait(timeout=300) == 2
    # the figure process (still loading matplotlib) holds neither the stdout nor the stderr,
    # and says nothing (matplotlib's warning of an unwritable config folder included)
    out, err = _read_to_the_end(proc.stdout), _read_to_the_end(proc.stderr)
    assert out == b"" and err is not None, (out, err)
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: simulation.dt"), lines
    proc.stdout.close()
    proc.stderr.close()
    assert not (tmp_path / "cmp").exists()


@pytest.mark.slow
def test_matplotlibs_temporary_cache_folder_is_removed_and_its_warning_said_once(tmp_path):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "MPLCONFIGDIR": "/proc/none/mpl", "TMPDIR": str(scratch)}
    done = subprocess.run([sys.executable, "-m", "udetask", "compare",
                           str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=0.5",
                           "--out", str(tmp_path / "cmp"), "--quiet"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 1), done.stderr
    assert len(list((tmp_path / "cmp").glob("fig*.png"))) == 4
    assert not list(scratch.glob("matplotlib-*"))           # removed by the child's exit
    assert done.stderr.count("temporary cache directory") == 1, done.stderr


def test_a_job_reaches_the_child_while_a_later_process_holds_its_pipe(compared, drawn_here,
                                                                      tmp_path, monkeypatch):
    # every process forked after the child (here a second figure process, in a program a
    # pool's worker) holds the job pipe's writing end: the job is read by its length
    from udetask import figure_process

    monkeypatch.setattr(figure_process, "ANSWER_DEADLINE_S", 120.0)
    with FigureProcess.start() as first, FigureProcess.start() as later:
        first.send(compared, tmp_path)
        assert first.wait() == frozenset(TITLES)       # not after the deadline, drawn here
        assert later.pid is not None
    _same_files(tmp_path, drawn_here)


def test_a_stuck_child_is_ended_at_the_deadline_and_the_figures_drawn_here(
        compared, drawn_here, tmp_path, monkeypatch):
    from udetask import figure_process

    monkeypatch.setattr(figure_process, "ANSWER_DEADLINE_S", 1.0)
    with FigureProcess.start() as child:
        pid = child.pid
        os.kill(pid, signal.SIGSTOP)
        written = child.draw(compared, tmp_path)
    assert set(written.values()) == set(plots.FILES.values())
    _same_files(tmp_path, drawn_here)
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)                   # ended and reaped


def test_what_the_child_and_its_fork_say_is_said_here(compared, tmp_path, monkeypatch,
                                                      capsys):
    draw = plots.draw

    def saying(results, folder, titles):
        for title in sorted(titles):
            print(f"drawing {title}", file=sys.stderr)
        return draw(results, folder, titles)

    monkeypatch.setattr(plots, "draw", saying)             # inherited by both
    with FigureProcess.start() as child:
        child.send(compared, tmp_path)
        assert child.wait() == frozenset(TITLES)
    said = capsys.readouterr().err
    assert sorted(line for line in said.splitlines() if line.startswith("drawing")) == \
        sorted(f"drawing {title}" for title in TITLES)


def test_a_caller_with_its_stdout_closed_still_has_the_child_draw(tmp_path):
    record = tmp_path / "drawn.json"
    program = ("import json, sys\n"
               "import udetask.figure_process as fp\n"
               "wait = fp.FigureProcess.wait\n"
               "def recorded(self):\n"
               "    titles = wait(self)\n"
               f"    open({str(record)!r}, 'w').write(json.dumps(sorted(titles)))\n"
               "    return titles\n"
               "fp.FigureProcess.wait = recorded\n"
               f"sys.argv = ['udetask', 'compare', {str(CONFIGS / 'twolink.yaml')!r}, "
               f"'--set', 'simulation.duration=0.3', '--out', {str(tmp_path / 'cmp')!r}, "
               "'--quiet']\n"
               "from udetask.__main__ import command\n"
               "command()\n")
    done = subprocess.run([sys.executable, "-c", program], cwd=ROOT, timeout=600,
                          stderr=subprocess.PIPE, text=True,
                          preexec_fn=lambda: os.close(1))     # started without a stdout
    assert done.returncode in (0, 1), done.stderr
    assert json.loads(record.read_text()) == sorted(TITLES)     # the child drew all four
