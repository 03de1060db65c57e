"""The compiled engine's build (CMakeLists.txt, cmake/engine_build.py) and what a user sees
without it (udetask.engine.core)."""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from udetask import engine
from udetask.engine import EngineMissingError

ROOT = Path(__file__).resolve().parents[1]


def load_helper():
    path = ROOT / "cmake" / "engine_build.py"
    spec = importlib.util.spec_from_file_location("engine_build", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------- without the engine

@pytest.fixture
def fresh_core():
    engine.core.cache_clear()
    yield
    engine.core.cache_clear()


def test_a_missing_engine_is_an_error_saying_how_to_get_it(monkeypatch, fresh_core):
    monkeypatch.setitem(sys.modules, "udetask._engine", None)    # the import fails
    with pytest.raises(EngineMissingError) as caught:
        engine.core()
    text = str(caught.value)
    assert "not installed" in text and "apt-get install g++" in text
    assert "pip install -e ." in text and "\n" not in text
    assert caught.value.exit_code == 2


def test_an_engine_that_does_not_load_is_not_called_unbuilt(monkeypatch, fresh_core):
    def broken(name):
        raise ImportError("libpinocchio_default.so.4.1.0: cannot open shared object file")

    monkeypatch.setattr(engine.importlib, "import_module", broken)
    with pytest.raises(EngineMissingError, match=r"does not load .*libpinocchio_default"):
        engine.core()


def test_the_command_line_says_so_in_one_line_and_exits_2(tmp_path):
    probe = ("import sys; sys.modules['udetask._engine'] = None; "
             "from udetask.__main__ import main; sys.argv = ['udetask', 'run', sys.argv[1], "
             "'--out', sys.argv[2]]; main()")
    done = subprocess.run([sys.executable, "-c", probe, str(ROOT / "configs" / "twolink.yaml"),
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "apt-get install g++" in lines[0], done.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_without_a_compiler_the_build_stops_saying_so(tmp_path):
    source = tmp_path / "src"
    for part in ("CMakeLists.txt", "cmake", "src/engine"):
        copy = shutil.copytree if (ROOT / part).is_dir() else shutil.copy2
        (source / part).parent.mkdir(parents=True, exist_ok=True)
        copy(ROOT / part, source / part)
    env = {**os.environ, "CXX": str(tmp_path / "no-such-compiler")}
    done = subprocess.run(["cmake", "-S", str(source), "-B", str(tmp_path / "build"),
                           f"-DPython_EXECUTABLE={sys.executable}"], capture_output=True,
                          text=True, timeout=300, env=env, start_new_session=True)
    assert done.returncode != 0
    assert "no C++ compiler found" in done.stderr and "apt-get install g++" in done.stderr


# ---------------------------------------------------------------- the build's helper

def test_say_writes_one_line_to_stdout_without_a_terminal(monkeypatch, capsys):
    helper = load_helper()
    real_open = open

    def no_tty(path, *args, **kwargs):
        if path == "/dev/tty":
            raise OSError(6, "No such device or address")
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr("builtins.open", no_tty)
    helper.say("compiling")
    assert capsys.readouterr().out == "udetask: compiling\n"


def test_store_keeps_a_complete_entry_and_only_for_the_environment_of_its_key(tmp_path):
    helper = load_helper()
    binary = tmp_path / "_engine.cpython-311-x86_64-linux-gnu.so"
    binary.write_bytes(b"\x7fELF engine")
    key = tmp_path / "engine-key.txt"
    key.write_text("file src/engine/module.cpp 00\n" + "\n".join(helper.environment()) + "\n")
    entry = tmp_path / "cache" / "k1"
    helper.store(str(binary), str(key), str(entry), "k1", "0")
    assert (entry / binary.name).read_bytes() == binary.read_bytes()
    assert (entry / "key.txt").read_text() == key.read_text()
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["k1"]   # no partial left

    key.write_text("file src/engine/module.cpp 00\npython-dist pin==0.0.1\n")
    other = tmp_path / "cache" / "k2"
    helper.store(str(binary), str(key), str(other), "k2", "0")
    assert not other.exists()


# ---------------------------------------------------------------- CMake's cache of engines

def cmake_configure(source: Path, build: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["cmake", "-S", str(source), "-B", str(build),
                           f"-DPython_EXECUTABLE={sys.executable}", "-DCMAKE_BUILD_TYPE=Release"],
                          capture_output=True, text=True, timeout=300,
                          start_new_session=True)   # no terminal: its lines go to stdout


@pytest.mark.skipif(shutil.which("cmake") is None or shutil.which("g++") is None,
                    reason="needs cmake and g++")
def test_cmake_reuses_an_engine_only_for_the_same_key(tmp_path):
    source = tmp_path / "src"
    for part in ("CMakeLists.txt", "cmake", "src/engine"):
        copy = shutil.copytree if (ROOT / part).is_dir() else shutil.copy2
        (source / part).parent.mkdir(parents=True, exist_ok=True)
        copy(ROOT / part, source / part)
    build = tmp_path / "build"
    cmake_configure(source, build)     # computes the key (it may then fail: no nanobind here)
    key = (build / "engine-key.txt").read_text()
    assert "file src/engine/module.cpp" in key and "python-dist pin==" in key
    entry = build / "engine-cache" / hashlib.sha256(key.encode()).hexdigest()[:16]
    entry.mkdir(parents=True)
    engine = entry / "_engine.cpython-test.so"
    engine.write_bytes(b"a previously built engine")
    (entry / "key.txt").write_text(key + "compiler something else\n")
    assert "the compiled engine is reused" not in cmake_configure(source, build).stdout
    (entry / "key.txt").write_text(key)

    done = cmake_configure(source, build)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "the compiled engine is reused from" in done.stdout
    prefix = tmp_path / "prefix"
    subprocess.run(["cmake", "--install", str(build), "--prefix", str(prefix)], check=True,
                   capture_output=True, timeout=300)
    assert (prefix / "udetask" / engine.name).read_bytes() == engine.read_bytes()

    with open(source / "src" / "engine" / "module.cpp", "a") as file:
        file.write("\n// an edit\n")
    edited = cmake_configure(source, build)
    assert "the compiled engine is reused" not in edited.stdout
    assert (build / "engine-key.txt").read_text() != key
