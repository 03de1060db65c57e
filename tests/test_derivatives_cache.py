"""The derivative cache can only make things faster: an altered, NaN, stale or misplaced entry
is recomputed (with one warning when it was udetask's), a FIFO or symlink is never opened in a
way that can block nor followed, the folder stays within its bound (least recently used entries
go, and only udetask's), and an unwritable folder never fails a run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CONFIGS, ROOT

from udetask import derivatives
from udetask.cli import main
from udetask.references import TimeFunctions

TEXT = "0.2*sin(pi*t) + exp(-t/3)*atan2(t, 2)"
TIMES = np.linspace(0.0, 20.0, 401)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache folder holding the entry of TEXT, and nothing in memory."""
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    TimeFunctions([TEXT], "f")
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    return tmp_path / "derivatives"


def _fresh(monkeypatch, texts=(TEXT,)):
    """sympy's values of ``texts`` on TIMES (computed without any cache)."""
    with monkeypatch.context() as m:
        m.setattr(derivatives, "entry_path", lambda key: None)
        m.setattr(derivatives, "_MEMORY", {})
        return TimeFunctions(list(texts), "f").evaluate(TIMES)


def _values(monkeypatch, texts=(TEXT,)):
    """The values of ``texts`` through the cache, with the warnings it gave."""
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vals = TimeFunctions(list(texts), "reference.desired").evaluate(TIMES)
    return vals, [w for w in caught if issubclass(w.category, derivatives.DerivativeCacheWarning)]


def _rewrite(text, change):
    path = derivatives.entry_path(text)
    data = json.loads(path.read_text())
    change(data["trees"])
    path.write_text(json.dumps(data, separators=(",", ":")))
    return path


@pytest.mark.parametrize("order", [0, 1])
@pytest.mark.parametrize("factor", [1.5, 1.001])
def test_an_altered_entry_is_recomputed_with_one_warning(cache, monkeypatch, order, factor):
    want = _fresh(monkeypatch)
    path = _rewrite(TEXT, lambda trees: trees.__setitem__(order, ["mul", ["num", factor],
                                                                  trees[order]]))
    altered = path.read_bytes()
    got, warned = _values(monkeypatch)
    np.testing.assert_array_equal(got, want)
    assert len(warned) == 1
    assert str(warned[0].message).startswith(f"reference.desired[0]: the derivative cache "
                                             f"entry for {TEXT!r}")
    assert path.read_bytes() != altered                        # written again, right
    assert _values(monkeypatch)[1] == []                       # and then trusted


def test_an_entry_edited_below_any_numerical_check_is_recomputed(cache, monkeypatch):
    # 1e-12 relative: far below what finite differences can tell, caught by the checksum
    want = _fresh(monkeypatch)
    path = _rewrite(TEXT, lambda trees: trees.__setitem__(0, ["mul", ["num", 1 + 1e-12],
                                                              trees[0]]))
    altered = path.read_bytes()
    got, _ = _values(monkeypatch)
    np.testing.assert_array_equal(got, want)                 # exactly sympy's, not the edit
    assert path.read_bytes() != altered


def test_a_nan_entry_is_recomputed(cache, monkeypatch):
    want = _fresh(monkeypatch)
    _rewrite(TEXT, lambda trees: trees.__setitem__(1, ["num", float("nan")]))
    got, warned = _values(monkeypatch)
    np.testing.assert_array_equal(got, want)
    assert len(warned) == 1


def test_nan_entries_do_not_fail_a_valid_config(tmp_path, monkeypatch):
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    args = ["validate", str(CONFIGS / "twolink.yaml")]
    assert CliRunner().invoke(main, args).exit_code == 0
    entries = list((tmp_path / "derivatives").glob("*.json"))
    assert entries
    for path in entries:
        data = json.loads(path.read_text())
        data["trees"] = [["num", float("nan")], ["num", float("nan")]]
        path.write_text(json.dumps(data, separators=(",", ":")))
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", derivatives.DerivativeCacheWarning)
        res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output


def test_an_entry_of_another_udetask_or_sympy_is_never_used(cache, monkeypatch):
    want = _fresh(monkeypatch)
    monkeypatch.setattr(derivatives, "_PRODUCER", ["udetask 0.0.1 (old); sympy 1.0"])
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    TimeFunctions([TEXT], "f")                                 # the old producer's entry
    _rewrite(TEXT, lambda trees: trees.__setitem__(0, ["num", 0.0]))    # and a wrong one
    monkeypatch.setattr(derivatives, "_PRODUCER", [])
    got, warned = _values(monkeypatch)
    np.testing.assert_array_equal(got, want)
    assert warned == []                                   # not damaged: another key
    assert len(list(cache.glob("*.json"))) == 2


def test_an_entry_of_another_text_is_not_used(cache, monkeypatch):
    other = "0.1*cos(t)"
    want = _fresh(monkeypatch, [other])
    derivatives.entry_path(other).write_bytes(derivatives.entry_path(TEXT).read_bytes())
    got, warned = _values(monkeypatch, [other])
    np.testing.assert_array_equal(got, want)
    assert len(warned) == 1


def test_a_truncated_entry_is_recomputed_and_rewritten(cache, monkeypatch):
    want = _fresh(monkeypatch)
    path = derivatives.entry_path(TEXT)
    path.write_bytes(path.read_bytes()[:60])
    got, warned = _values(monkeypatch)
    np.testing.assert_array_equal(got, want)
    assert len(warned) == 1
    assert json.loads(path.read_text())["key"] == TEXT


PROBE = """
import os, sys
from udetask import derivatives
from udetask.references import TimeFunctions
v = TimeFunctions([sys.argv[1]], "f").evaluate([0.5])
print(float(v[0, 1, 0]))
"""


def _run_probe(tmp_path, text=TEXT):
    """TimeFunctions of ``text`` in a fresh process on the cache of ``tmp_path`` (a process,
    so that a read that blocks fails the test instead of hanging it)."""
    env = {**os.environ, "UDETASK_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", PROBE, text], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr
    return float(out.stdout)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs")
@pytest.mark.parametrize("where", ["entry", "folder", "old file"])
def test_a_fifo_named_like_the_cache_never_blocks_and_is_left_alone(tmp_path, monkeypatch,
                                                                     where):
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path))
    want = _run_probe(tmp_path)                        # fills the cache of TEXT
    path = derivatives.entry_path(TEXT)
    path = path if where == "entry" else (path.parent if where == "folder"
                                          else tmp_path / "derivatives.json")
    if where == "folder":
        for item in path.iterdir():
            item.unlink()
        path.rmdir()
    elif where == "entry":
        path.unlink()
    os.mkfifo(path)
    assert _run_probe(tmp_path) == want
    assert path.is_fifo()


def test_a_symlink_is_not_followed_nor_replaced(cache, monkeypatch, tmp_path):
    want = _fresh(monkeypatch)
    path = derivatives.entry_path(TEXT)
    target = tmp_path / "elsewhere.json"
    target.write_bytes(path.read_bytes())
    path.unlink()
    path.symlink_to(target)
    _rewrite(TEXT, lambda trees: trees.__setitem__(0, ["num", 0.0]))   # through the link
    wrong = target.read_bytes()
    got, warned = _values(monkeypatch)
    np.testing.assert_array_equal(got, want)
    assert warned == [] and path.is_symlink() and target.read_bytes() == wrong


def test_a_full_cache_drops_its_least_recently_used_entries(cache, monkeypatch):
    derivatives.entry_path(TEXT).unlink()
    texts = [f"{k + 1}*sin(t) + t**{k + 2}" for k in range(6)]
    sizes = []
    for k, text in enumerate(texts):
        monkeypatch.setattr(derivatives, "_MEMORY", {})
        TimeFunctions([text], "f")
        path = derivatives.entry_path(text)
        os.utime(path, ns=(10**18 + k * 10**9,) * 2)   # written in this order, a second apart
        sizes.append(path.stat().st_size)
    notes = cache / "notes.txt"
    notes.write_text("mine")
    impostor = cache / ("0" * 64 + ".json")             # named like an entry, not udetask's
    impostor.write_text("x" * 10 * max(sizes))
    os.utime(impostor, ns=(1, 1))
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    TimeFunctions([texts[0]], "f")                       # a hit: now the most recent
    bound = sizes[0] + sum(sizes[4:]) + 2 * max(sizes)   # room for sin(t)'s and one more
    monkeypatch.setattr(derivatives, "MAX_CACHE_BYTES", bound)
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    TimeFunctions(["sin(t)"], "f")                        # one more entry: eviction
    kept = {t for t in texts if derivatives.entry_path(t).exists()}
    assert kept == {texts[0], *texts[3:]}, kept
    assert notes.read_text() == "mine" and impostor.exists()
    ours = [p for p in cache.iterdir() if p.read_bytes().startswith(derivatives.HEADER)]
    assert sum(p.stat().st_size for p in ours) <= bound


def test_an_unwritable_cache_never_fails_a_run_and_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path))
    want = _fresh(monkeypatch)

    def refuse(*args, **kwargs):
        raise PermissionError("read-only")

    for name in ("mkstemp", "replace"):
        from udetask import files

        target = files.tempfile if name == "mkstemp" else files.os
        with monkeypatch.context() as m:
            m.setattr(target, name, refuse)
            got, warned = _values(m)
        np.testing.assert_array_equal(got, want)
        assert warned == []
        leftover = [p for p in (tmp_path / "derivatives").iterdir()
                    if p.name != derivatives.SECRET]
        assert leftover == [], leftover          # no entry, no temporary file


def test_the_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("UDETASK_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert derivatives.cache_dir() == tmp_path / "udetask" / "derivatives"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/path")        # ignored, as XDG says
    assert derivatives.cache_dir().parent.parent.is_absolute()
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path / "mine"))
    assert derivatives.cache_dir() == tmp_path / "mine" / "derivatives"


@pytest.mark.parametrize("seal", ["sha256", "hmac"])
def test_an_entry_forged_with_a_recomputed_checksum_is_not_used(cache, monkeypatch, seal):
    # (an outside tester's forgery: the first derivative plus a narrow bump between the
    # finite-difference check's times, with the entry's plain SHA-256 recomputed, passed and
    # changed a run's results) the entries are sealed with an HMAC keyed by the cache's
    # secret, which a forger without it cannot recompute
    import hashlib

    want = _fresh(monkeypatch)
    bump = ["mul", ["num", 0.5], ["fn", "exp", ["neg", ["pow", ["div", ["sub", ["t"],
            ["num", 1.5]], ["num", 0.03]], ["int", 2]]]]]
    path = derivatives.entry_path(TEXT)
    data = json.loads(path.read_text())
    data["trees"][1] = ["add", data["trees"][1], bump]
    digest = hashlib.sha256(json.dumps(data["trees"], separators=(",", ":")).encode())
    data[seal] = digest.hexdigest()
    path.write_text(json.dumps(data, separators=(",", ":")))
    got, warned = _values(monkeypatch)
    np.testing.assert_array_equal(got, want)
    assert len(warned) == 1


def test_the_secret_is_the_owners_and_a_foreign_one_trusts_nothing(cache, monkeypatch):
    secret = cache / derivatives.SECRET
    assert secret.stat().st_mode & 0o077 == 0                 # readable by its owner only
    for mode in (0o644, 0o660):                              # readable or writable by others
        secret.chmod(mode)
        assert derivatives._secret() is None
    secret.chmod(0o600)
    assert derivatives._secret() is not None
    secret.unlink()
    secret.symlink_to(cache / "elsewhere")                  # not a secret udetask made
    want = _fresh(monkeypatch)
    got, _ = _values(monkeypatch)                             # computed: no entry is trusted
    np.testing.assert_array_equal(got, want)
    assert not (cache / "elsewhere").exists()                # nothing written through it
