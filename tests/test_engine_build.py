"""The compiled engine's build (CMakeLists.txt, cmake/engine_build.py) and what a user sees
without it (udetask.sim.compiled.engine_module, the numba kernels' first compile)."""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from udetask import jit
from udetask.sim import compiled

ROOT = Path(__file__).resolve().parents[1]


def load_helper():
    path = ROOT / "cmake" / "engine_build.py"
    spec = importlib.util.spec_from_file_location("engine_build", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------- without the engine

def test_a_missing_engine_says_how_to_get_it_in_one_line(monkeypatch, capsys):
    monkeypatch.setattr(compiled, "_LOADED", [])
    monkeypatch.setattr(compiled, "_NOTICED", [False])
    monkeypatch.setitem(sys.modules, "udetask._engine", None)    # the import fails
    module, why = compiled.engine_module()
    assert module is None
    assert "apt-get install g++" in why and "pip install -e ." in why
    monkeypatch.setattr(compiled, "why_not_compiled", lambda *closed_loop: None)
    assert compiled.choose_engine("auto", None, None, None) == "python"
    assert compiled.choose_engine("auto", None, None, None) == "python"
    err = capsys.readouterr().err
    notice = [line for line in err.splitlines() if "compiled engine is not available" in line]
    assert len(notice) == 1 and "apt-get install g++" in notice[0], err


def test_an_engine_that_does_not_load_is_not_called_unbuilt(monkeypatch):
    def broken(name):
        raise ImportError("libpinocchio_default.so.4.1.0: cannot open shared object file")

    monkeypatch.setattr(compiled, "_LOADED", [])
    monkeypatch.setattr(compiled.importlib, "import_module", broken)
    module, why = compiled.engine_module()
    assert module is None
    assert "does not load" in why and "libpinocchio_default" in why
    assert "reinstall with pip install -e ." in why


KERNEL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    import kernel_module
    print(kernel_module.twice(21.0))
""")
KERNEL_MODULE = textwrap.dedent("""
    from udetask.jit import njit

    @njit(cache=True)
    def twice(x):
        return 2.0 * x
""")


def test_the_first_kernel_compile_says_so_and_a_warm_cache_says_nothing(tmp_path):
    (tmp_path / "kernel_module.py").write_text(KERNEL_MODULE)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    env.pop("NUMBA_DISABLE_JIT", None)

    def run():
        done = subprocess.run([sys.executable, "-c", KERNEL_SCRIPT, str(tmp_path)], env=env,
                              capture_output=True, text=True, timeout=300, check=True)
        assert done.stdout.strip() == "42.0"
        return done.stderr

    first, second = run(), run()
    assert first.count(jit.COMPILING_NOTICE) == 1, first
    assert jit.COMPILING_NOTICE not in second, second      # loaded from numba's cache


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
