"""The derivative cache: the same answers from sympy and from the cache, sympy and numba left
unimported by a run the cache and the compiled engine serve (sympy runs in a worker), and a
cache that is never trusted blindly nor written over a file that is not udetask's.  The cache's
trust rules are tested in test_derivatives_cache.py, the budget in test_derivatives_budget.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import CONFIGS, ROOT

from udetask import derivatives
from udetask.errors import ConfigError
from udetask.references import Reference, TimeFunctions

TEXTS = ["0.2*sin(pi*t) + exp(-t/3)*atan2(t, 2)", "0.21 - 0.03*cos(pi*t + pi/2)", "0.5",
         "sqrt(1 + t**2)/cosh(t)"]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh, empty cache folder and no derivatives held in memory."""
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(derivatives, "_MEMORY", {})
    return tmp_path / "derivatives"


def _forget(monkeypatch):
    monkeypatch.setattr(derivatives, "_MEMORY", {})


def _entry(text):
    return json.loads(derivatives.entry_path(text).read_text())


def test_a_cache_hit_gives_exactly_what_sympy_gave(cache, monkeypatch):
    times = np.linspace(-1.0, 3.0, 101)
    fresh = TimeFunctions(TEXTS, "reference.desired").evaluate(times)
    assert cache.is_dir()
    assert len(list(cache.glob("*.json"))) == len(TEXTS) - 1       # constants are not cached
    data = _entry(TEXTS[0])
    assert data["format"] == derivatives.FORMAT and data["key"] == TEXTS[0]
    assert data["producer"] == derivatives.producer()
    _forget(monkeypatch)
    monkeypatch.setitem(sys.modules, "sympy", None)       # a hit must not need sympy
    monkeypatch.setattr(derivatives, "_compute", None)    # nor the worker
    cached = TimeFunctions(TEXTS, "reference.desired").evaluate(times)
    np.testing.assert_array_equal(cached, fresh)


def test_the_cached_derivatives_are_the_exact_ones(cache):
    times = np.linspace(0.1, 2.0, 7)
    vals = TimeFunctions(["exp(-t/3)*sin(2*t)"], "f").evaluate(times)[:, :, 0]
    e, s, c = np.exp(-times / 3), np.sin(2 * times), np.cos(2 * times)
    np.testing.assert_allclose(vals[:, 1], e * (2 * c - s / 3), rtol=1e-14)
    np.testing.assert_allclose(vals[:, 2], e * (-4 * s - 4 * c / 3 + s / 9), rtol=1e-13)


def test_a_damaged_entry_is_recomputed_and_a_foreign_file_left_alone(cache, monkeypatch):
    times = np.linspace(0.0, 1.0, 5)
    want = TimeFunctions(TEXTS[:1], "f").evaluate(times)
    path = derivatives.entry_path(TEXTS[0])
    data = _entry(TEXTS[0])
    data["trees"] = [["fn", "__import__", ["t"]], ["t"]]           # not a tree of ours
    path.write_text(json.dumps(data, separators=(",", ":")))
    _forget(monkeypatch)
    with pytest.warns(derivatives.DerivativeCacheWarning, match=r"^f\[0\]: .*damaged"):
        np.testing.assert_array_equal(TimeFunctions(TEXTS[:1], "f").evaluate(times), want)
    assert _entry(TEXTS[0])["trees"][0][0] != "fn"                   # rewritten
    path.write_text("my own notes\n")                     # not udetask's: never written over
    _forget(monkeypatch)
    np.testing.assert_array_equal(TimeFunctions(TEXTS[:1], "f").evaluate(times), want)
    assert path.read_text() == "my own notes\n"


def test_a_derivative_outside_the_grammar_names_the_field(cache):
    # t is real, so sympy writes sqrt(t**2) as |t|: its second derivative is a Dirac delta
    with pytest.raises(ConfigError, match="derivative of order 2 needs DiracDelta") as info:
        Reference(["sqrt(t**2)"], ["1"], ["1"])
    assert info.value.field == "reference.desired[0]"


def test_an_unwritable_cache_folder_only_costs_time(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("UDETASK_CACHE_DIR", str(blocker / "sub"))     # under a file
    _forget(monkeypatch)
    vals = TimeFunctions(["sin(t)"], "f").evaluate(np.array([0.0]))
    assert vals[0, 1, 0] == 1.0


PROBE = """
import sys
from udetask.api import simulate
r = simulate(sys.argv[1], ["simulation.duration=0.3"])
print(r.engine, 'numba' in sys.modules, 'sympy' in sys.modules)
"""


@pytest.mark.slow
def test_a_run_served_by_the_engine_and_the_cache_imports_neither_sympy_nor_numba(tmp_path):
    # numba left udetask's dependencies: nothing may import it (where it is still installed)
    env = {**os.environ, "UDETASK_CACHE_DIR": str(tmp_path)}
    cold = subprocess.run([sys.executable, "-c", PROBE, str(CONFIGS / "twolink.yaml")],
                          capture_output=True, text=True, env=env, cwd=ROOT, check=True)
    assert cold.stdout.split() == ["compiled", "False", "False"]    # sympy: in its worker
    warm = subprocess.run([sys.executable, "-c", PROBE, str(CONFIGS / "twolink.yaml")],
                          capture_output=True, text=True, env=env, cwd=ROOT, check=True)
    assert warm.stdout.split() == ["compiled", "False", "False"]
    check = ("import sys; from udetask.__main__ import main\n"
             "try:\n    main()\nexcept SystemExit:\n    pass\n"
             "print('numba' in sys.modules, 'sympy' in sys.modules)")
    for args in (["--help"], ["validate", str(CONFIGS / "twolink.yaml")]):
        out = subprocess.run([sys.executable, "-c", check, *args], capture_output=True,
                             text=True, env=env, cwd=ROOT, check=True)
        assert out.stdout.split()[-2:] == ["False", "False"], (args, out.stdout)


def test_parameters_are_constants_of_the_expressions(cache):
    times = np.linspace(0.0, 2.0, 9)
    f = TimeFunctions(["A*sin(w*t)"], "plant.disturbance", parameters={"A": 2.0, "w": 3.0})
    vals = f.evaluate(times)[:, :, 0]
    np.testing.assert_allclose(vals[:, 0], 2 * np.sin(3 * times), rtol=1e-15)
    np.testing.assert_allclose(vals[:, 1], 6 * np.cos(3 * times), rtol=1e-15)
    np.testing.assert_allclose(vals[:, 2], -18 * np.sin(3 * times), rtol=1e-14, atol=1e-14)
    other = TimeFunctions(["A*sin(w*t)"], "f", parameters={"A": -1.0, "w": 0.5})  # cache hit
    np.testing.assert_allclose(other.evaluate(times)[:, 1, 0], -0.5 * np.cos(0.5 * times))
    with pytest.raises(ConfigError, match=r"unknown name 'B'.*parameters section"):
        TimeFunctions(["B*t"], "f", parameters={"A": 1.0})


@pytest.mark.parametrize("name", ["t", "sin", "pi", "abs", "_x", "a-b"])
def test_a_parameter_cannot_take_a_name_of_the_grammar(name):
    from udetask.loading import load_config

    with pytest.raises(ConfigError, match="parameters"):
        load_config(CONFIGS / "twolink.yaml", [f"parameters={{'{name}': 1.0}}"])
