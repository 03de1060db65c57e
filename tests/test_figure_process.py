"""compare's figure process (udetask.figure_process): the files are the same whoever draws
them (the child and its fork, or this process alone), a child that fails, dies or is
interrupted leaves the missing figures to this process, and an unused child ends."""

from __future__ import annotations

import os
import signal
import time

import pytest
from conftest import load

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
