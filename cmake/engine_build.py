"""The engine build's helper, run by CMakeLists.txt with the build interpreter: what the user
sees while the engine compiles, what determines the binary, and the cache of built engines.

pip shows a build backend's output only with ``pip install -v``; without it the user sees
"still running..." for minutes.  So the few lines that say what the build does are written to
the terminal the user started pip from (``/dev/tty``), and to standard output when there is
none (a CI log; ``pip -v`` then shows them).

Sub-commands:

``say [--first] TEXT``
    one line ``udetask: TEXT`` (``--first``: the build's first, see :data:`CLEAR_LINE`).
``environment``
    the inputs of the binary CMake cannot see: every distribution on the build interpreter's
    path (``name==version``: pin, the cmeel headers, nanobind, ...), the C library and the
    machine, one per line.
``compile -- COMMAND...``
    the compiler launcher: runs COMMAND and says which source it compiled and how long it took.
``store BINARY KEY_FILE CACHE_DIR SHOWN STARTED``
    copies the linked engine and the description of its key into CACHE_DIR (written to a
    temporary sibling and renamed, so an entry is complete or absent) and says how long the
    build took since the time stamp STARTED (seconds since the epoch); SHOWN is CACHE_DIR as
    the user is told it.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import shutil
import subprocess
import sys
import time

#: on the terminal a line first clears the one the cursor is on, where pip's spinner (which
#: runs meanwhile) left its character; the first line of a build starts a new line instead,
#: below pip's "Building editable for udetask ..."
CLEAR_LINE = "\r\x1b[K"


def say(text: str, first: bool = False) -> None:
    """One line for the user: on the terminal when there is one, else on standard output."""
    line = f"udetask: {text}\n"
    try:
        with open("/dev/tty", "w", encoding="utf-8") as tty:
            tty.write(("\n" if first else CLEAR_LINE) + line)
    except OSError:
        sys.stdout.write(line)
        sys.stdout.flush()


def environment() -> list[str]:
    """The distributions on ``sys.path`` and the platform, sorted, one per line."""
    found = {f"python-dist {dist.metadata['Name']}=={dist.version}"
             for dist in importlib.metadata.distributions() if dist.metadata["Name"]}
    libc, libc_version = platform.libc_ver()
    return [*sorted(found), f"libc {libc} {libc_version}", f"machine {platform.machine()}"]


def minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def compile_source(command: list[str]) -> int:
    """Run one compile command and say what it compiled (the file after ``-c``)."""
    source = command[command.index("-c") + 1] if "-c" in command[:-1] else "?"
    shown = source
    for marker in ("/src/engine/", "/nanobind/"):
        if marker in source:
            shown = marker.strip("/") + "/" + source.split(marker, 1)[1]
    if shown.startswith("src/engine/"):
        say(f"compiling {shown}, the engine (one large file: minutes) ...")
    started = time.monotonic()
    status = subprocess.call(command)
    if status == 0:
        say(f"compiled {shown} in {minutes(time.monotonic() - started)}")
    return status


def store(binary: str, key_file: str, cache_dir: str, shown: str, started: str) -> None:
    """Keep the linked engine under CACHE_DIR (complete or absent), then say so.

    Nothing is kept when the build environment is no longer the one the key describes (a
    package changed after CMake ran, in a build outside pip): the key would not name this
    binary.
    """
    with open(key_file, encoding="utf-8") as file:
        described = [line for line in file.read().splitlines()
                     if line.startswith(("python-dist ", "libc ", "machine "))]
    took = minutes(time.time() - float(started))
    if described != environment():
        say(f"engine built in {took}; not cached (the build environment changed after "
            "CMake ran)")
        return
    if not os.path.isdir(cache_dir):
        partial = f"{cache_dir}.partial-{os.getpid()}"
        os.makedirs(partial)
        shutil.copy2(binary, os.path.join(partial, os.path.basename(binary)))
        shutil.copy2(key_file, os.path.join(partial, "key.txt"))
        try:
            os.rename(partial, cache_dir)
        except OSError:             # another build stored the same key meanwhile
            shutil.rmtree(partial)
    say(f"engine built in {took}; kept in {shown}, so the next install with the same "
        "sources, compiler, Python and Pinocchio reuses it")


def main(argv: list[str]) -> int:
    action, *rest = argv
    if action == "say":
        first = rest[:1] == ["--first"]
        say(" ".join(rest[first:]), first)
    elif action == "environment":
        print("\n".join(environment()))
    elif action == "compile":
        return compile_source(rest[1:] if rest[:1] == ["--"] else rest)
    elif action == "store":
        store(*rest)
    else:
        raise SystemExit(f"engine_build.py: unknown action {action!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
