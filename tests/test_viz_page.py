"""``--html`` is checked like ``--out``: a path that cannot or must not be written is one line,
exit 2, before anything is simulated, nothing written; a file udetask did not write is never
overwritten.  The viewer's other options (--open, --host, --no-serve) are refused where they
would do nothing, also before the run."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess

import pytest
from click.testing import CliRunner
from conftest import CONFIGS

from udetask.cli import main
from udetask.errors import ConfigError
from udetask.viz.page import PAGE_MARKER, check_page, is_udetask_page, write_page

RUN = ["run", str(CONFIGS / "twolink.yaml"), "--set", "simulation.duration=0.05", "--quiet"]


def _refused(res, needle: str, where, before: list[str]) -> None:
    assert res.exit_code == 2, (res.exit_code, res.output, res.stderr)
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in res.output + res.stderr
    assert needle in err, err
    assert sorted(p.name for p in where.iterdir()) == before, "something was written"


@pytest.fixture
def no_simulation(monkeypatch):
    """Make any simulation a test failure: the refusals must come before the run."""
    from udetask.spec import RunSpec

    def simulated(*args, **kwargs):
        raise AssertionError("simulated before the options were checked")

    monkeypatch.setattr(RunSpec, "run", simulated)


@contextlib.contextmanager
def unwritable_folder(folder):
    """A folder this process cannot create files in: mode 0555 for a user, the immutable
    attribute for root (who ignores modes); skipped where neither works."""
    folder.mkdir()
    immutable = os.geteuid() == 0 and shutil.which("chattr") is not None
    if immutable:
        if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode:
            pytest.skip("chattr +i is not supported here")
    else:
        folder.chmod(0o555)
    try:
        if os.access(folder, os.W_OK):
            pytest.skip("cannot make a folder unwritable here")
        yield folder
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(folder)], check=False)
        folder.chmod(0o755)


def _foreign(tmp_path):
    f = tmp_path / "notes.html"
    f.write_text("<html>my own notes</html>")
    return f


@pytest.mark.parametrize("case", ["parent-is-a-file", "existing-folder", "foreign-file",
                                  "symlink", "empty"])
def test_a_bad_html_path_is_refused_before_the_run(tmp_path, no_simulation, case):
    if case == "parent-is-a-file":
        (tmp_path / "a-file").write_text("x")
        page, needle = tmp_path / "a-file" / "page.html", "is a file, not a folder"
    elif case == "existing-folder":
        (tmp_path / "folder").mkdir()
        page, needle = tmp_path / "folder", "is a folder"
    elif case == "foreign-file":
        page, needle = _foreign(tmp_path), "not a page udetask wrote"
    elif case == "symlink":
        target = _foreign(tmp_path)
        page, needle = tmp_path / "link.html", "symbolic link"
        page.symlink_to(target)
    else:
        page, needle = "", "is a folder"          # click reads "" as the folder "."
    before = sorted(p.name for p in tmp_path.iterdir())
    contents = {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    res = CliRunner().invoke(main, [*RUN, "--out", str(tmp_path / "out"), "--html", str(page)])
    _refused(res, needle, tmp_path, before)
    assert "--html" in res.stderr
    assert {p: p.read_bytes() for p in contents} == contents


def test_an_html_path_in_an_unwritable_folder_is_refused_before_the_run(tmp_path,
                                                                       no_simulation):
    with unwritable_folder(tmp_path / "ro") as ro:
        before = sorted(p.name for p in tmp_path.iterdir())
        res = CliRunner().invoke(main, [*RUN, "--out", str(tmp_path / "out"), "--html",
                                        str(ro / "deeper" / "page.html")])
        _refused(res, "not a writable folder", tmp_path, before)
        assert list(ro.iterdir()) == []


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_an_html_path_where_no_file_can_be_made_is_refused_even_for_root(tmp_path,
                                                                        no_simulation):
    # (an outside tester, as root: os.access said /proc was writable; the run was simulated
    # and written, then the page failed with exit 3)
    before = sorted(p.name for p in tmp_path.iterdir())
    res = CliRunner().invoke(main, [*RUN, "--out", str(tmp_path / "out"), "--html",
                                    "/proc/udetask-page.html"])
    _refused(res, "'/proc' is not a writable folder", tmp_path, before)


def test_view_checks_its_html_path_before_drawing(tmp_path):
    run = tmp_path / "run"
    assert CliRunner().invoke(main, [*RUN, "--out", str(run)]).exit_code == 0
    foreign = _foreign(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    res = CliRunner().invoke(main, ["view", str(run), "--html", str(foreign)])
    _refused(res, "not a page udetask wrote", tmp_path, before)
    assert foreign.read_text() == "<html>my own notes</html>"
    # a page udetask wrote is its own: writing it again replaces it
    page = tmp_path / "page.html"
    for _ in range(2):
        res = CliRunner().invoke(main, ["view", str(run), "--html", str(page)])
        assert res.exit_code == 0, res.stderr
        assert is_udetask_page(page)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*before, "page.html"])


@pytest.mark.parametrize("args,needle", [
    (["--open"], "--open: opens the viewer: add --viz"),
    (["--host", "127.0.0.1"], "--host: is the address --viz serves on"),
    (["--viz", "--host", "no-such-host.invalid"], "--host: cannot serve the viewer"),
])
def test_viewer_options_that_do_nothing_or_cannot_work_are_refused_before_the_run(
        tmp_path, no_simulation, args, needle):
    before = sorted(p.name for p in tmp_path.iterdir())
    res = CliRunner().invoke(main, [*RUN, "--out", str(tmp_path / "out"), *args])
    _refused(res, needle, tmp_path, before)


def test_view_with_no_serve_and_no_html_has_nothing_to_do(tmp_path):
    run = tmp_path / "run"
    assert CliRunner().invoke(main, [*RUN, "--out", str(run)]).exit_code == 0
    before = sorted(p.name for p in tmp_path.iterdir())
    res = CliRunner().invoke(main, ["view", str(run), "--no-serve"])
    _refused(res, "--no-serve: leaves nothing to do", tmp_path, before)


def test_write_page_marks_its_page_and_never_replaces_a_file_that_appeared(tmp_path):
    page = tmp_path / "sub" / "page.html"
    check_page(page)                                  # fine: a new file in a new folder
    write_page("<html><head></head><body>one</body></html>", page)
    assert PAGE_MARKER in page.read_text() and "one" in page.read_text()
    write_page("<html><head></head><body>two</body></html>", page)
    assert "two" in page.read_text()
    page.write_text("the user's file now")            # appeared while a run went on
    with pytest.raises(ConfigError) as info:
        write_page("<html><head></head></html>", page)
    assert info.value.field == "--html"
    assert page.read_text() == "the user's file now"
    assert sorted(p.name for p in page.parent.iterdir()) == ["page.html"]   # no temporary left
