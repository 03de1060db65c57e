"""The cache of URDFs that passed the check (udetask/robot/urdf_check.py): a FIFO, a symlink, a
directory or a foreign file in its place is never blocked on, followed or written into; only
udetask's own file is replaced (atomically), and a cache that cannot be used costs only time."""

from __future__ import annotations

import hashlib
import os
import stat
import subprocess
import sys

import pytest
from conftest import ROOT

from udetask.errors import RobotError
from udetask.robot import urdf_check
from udetask.robot.urdf_check import CACHE_HEADER, check_urdf

TWOLINK = ROOT / "robots" / "twolink.urdf"
DIGEST = hashlib.sha1(TWOLINK.read_bytes()).hexdigest()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    folder.mkdir()
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(folder))
    return folder / "urdf-checked.txt"


def _parse_fails(monkeypatch):
    """Make the full (yourdfpy) parse fail: a check then passes only from the cache."""
    import yourdfpy

    def refuse(*args, **kwargs):
        raise ValueError("parsed although cached")
    monkeypatch.setattr(yourdfpy.URDF, "load", refuse)


def test_a_fifo_in_place_of_the_cache_does_not_block(cache):
    os.mkfifo(cache)
    code = f"from pathlib import Path; from udetask.robot.urdf_check import check_urdf; " \
           f"check_urdf(Path({str(TWOLINK)!r})); print('checked')"
    # a generous deadline: the check takes about a second; a blocking open never returns
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=os.environ | {"UDETASK_CACHE_DIR": str(cache.parent)})
    assert done.returncode == 0 and "checked" in done.stdout, done.stderr
    assert stat.S_ISFIFO(os.lstat(cache).st_mode)


def test_a_symlink_in_place_of_the_cache_is_not_followed(cache, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text(f"{DIGEST}\nsomeone's notes\n")
    cache.symlink_to(victim)
    check_urdf(TWOLINK)
    assert victim.read_text() == f"{DIGEST}\nsomeone's notes\n"
    assert cache.is_symlink() and os.readlink(cache) == str(victim)
    assert not urdf_check._already_checked(DIGEST), "a digest read through a symlink"


def test_a_directory_in_place_of_the_cache_is_left_alone(cache):
    cache.mkdir()
    (cache / "kept").write_text("x")
    check_urdf(TWOLINK)
    assert cache.is_dir() and [p.name for p in cache.iterdir()] == ["kept"]


def test_a_foreign_file_is_never_written_into(cache):
    cache.write_text("not udetask's\n")
    check_urdf(TWOLINK)
    assert cache.read_text() == "not udetask's\n"


def test_udetasks_file_is_replaced_atomically_and_spares_the_second_parse(cache, monkeypatch):
    other = "0" * 40
    cache.write_text(f"{other}\n")                 # the headerless format of earlier versions
    inode = os.lstat(cache).st_ino
    check_urdf(TWOLINK)
    data = cache.read_bytes()
    assert data == CACHE_HEADER + f"{other}\n{DIGEST}\n".encode()
    assert os.lstat(cache).st_ino != inode, "written in place, not replaced"
    assert sorted(p.name for p in cache.parent.iterdir()) == ["urdf-checked.txt"]
    _parse_fails(monkeypatch)
    check_urdf(TWOLINK)                            # from the cache: yourdfpy is not asked


def test_an_unwritable_cache_only_costs_time(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(blocker / "cache"))   # under a file
    check_urdf(TWOLINK)
    _parse_fails(monkeypatch)
    with pytest.raises(RobotError, match="parsed although cached"):
        check_urdf(TWOLINK)
