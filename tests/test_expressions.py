"""Expressions are data: the grammar refuses code, never runs it, and refuses functions
without two derivatives."""

from __future__ import annotations

import math

import pytest
import sympy as sp
from click.testing import CliRunner
from conftest import CONFIGS

from udetask.cli import main
from udetask.errors import ConfigError
from udetask.expressions import MAX_DEPTH, MAX_LENGTH, T, parse_time_expression

ATTACKS = [
    "__import__('os').system('touch {f}')",
    "open('{f}', 'w')",
    "exec(\"open('{f}', 'w')\")",
    "eval(\"open('{f}', 'w')\")",
    "(lambda: open('{f}', 'w'))()",
    "[open('{f}', 'w') for _ in (1,)][0]",
    "sin.__globals__['os'].system('touch {f}')",
    "t.__class__.__mro__",
    "getattr(t, 'x')",
    "Symbol('t')",
    "sympify(\"open('{f}', 'w')\")",
]


@pytest.mark.parametrize("attack", ATTACKS)
def test_code_in_an_expression_is_refused_and_never_runs(tmp_path, attack):
    target = tmp_path / "pwned"
    text = attack.format(f=target)
    override = ["--set", f"reference.desired=[{text!r}, '0.2*cos(pi*t)']"]
    for args in (["validate", str(CONFIGS / "twolink.yaml")],
                 ["run", str(CONFIGS / "twolink.yaml"), "--out", str(tmp_path / "out")]):
        res = CliRunner().invoke(main, [*args, *override])
        command = args[0]
        assert res.exit_code == 2, (command, res.output, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1
        assert not target.exists()
        assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text", ["abs(t)", "sign(t)", "min(t, 1)", "max(t, 1)", "floor(t)",
                                  "ceiling(t)", "Heaviside(t)", "Abs(t)"])
def test_functions_without_two_derivatives_are_refused_with_a_smooth_alternative(text):
    with pytest.raises(ConfigError, match=r"not twice differentiable.*write"):
        parse_time_expression(text, "reference.desired[0]")


def test_the_grammar_builds_the_expected_sympy_expression():
    got = parse_time_expression("0.21 - 0.03*sin(pi*t) + atan2(t, 2)**2 / -e", "f")
    f = sp.lambdify(T, got, modules="math")
    for t in (0.0, 0.3, 1.7, -2.0):
        want = 0.21 - 0.03 * math.sin(math.pi * t) + math.atan2(t, 2) ** 2 / -math.e
        assert f(t) == pytest.approx(want, rel=1e-14, abs=1e-15)


def test_length_and_depth_are_bounded():
    with pytest.raises(ConfigError, match="characters long"):
        parse_time_expression("t+" * (MAX_LENGTH // 2) + "t", "f")
    deep = "sin(" * (MAX_DEPTH + 1) + "t" + ")" * (MAX_DEPTH + 1)
    with pytest.raises(ConfigError, match="nested deeper"):
        parse_time_expression(deep, "f")


@pytest.mark.parametrize("text", ["'a'", "True", "1j", "t < 1", "t if t else 1", "[t][0]",
                                  "sin(x=t)", "atan2(t)", "t @ t", "t // 2", "nan", "inf"])
def test_anything_outside_the_grammar_is_one_named_error(text):
    with pytest.raises(ConfigError) as info:
        parse_time_expression(text, "reference.desired[0]")
    assert info.value.field == "reference.desired[0]"


def test_the_readme_lists_the_parsers_functions():
    import re

    from conftest import ROOT

    from udetask.expressions import FUNCTIONS

    readme = (ROOT / "README.md").read_text()
    line = re.search(r"^function := (.*?)\s+\(", readme, re.M)
    assert line, "the README's grammar block"
    assert line.group(1).split() == list(FUNCTIONS)


@pytest.mark.parametrize(("text", "constant"), [
    ("2**2**2**2**2**2*t", "2 ** 2 ** 2 ** 2 ** 2"),      # 2**65536 has 65537 bits
    ("exp(exp(exp(100)))*t", "exp(exp(100))"),
    ("t + 1/(1e200*1e200)", "1e+200 * 1e+200"),
    ("sin(t) + cosh(1000)", "cosh(1000)"),
])
def test_a_constant_that_overflows_is_refused_naming_it(text, constant):
    with pytest.raises(ConfigError, match="overflows floating point") as info:
        parse_time_expression(text, "reference.desired[0]")
    assert info.value.field == "reference.desired[0]"
    assert repr(constant) in info.value.detail


def test_an_exact_power_that_underflows_is_refused():
    # 2**-(2**1000) is exact for sympy: a number of 2**1000 bits
    with pytest.raises(ConfigError, match="underflows floating point"):
        parse_time_expression("t*2**-(2**1000)", "f")


@pytest.mark.parametrize("text", ["10**300*t", "t*2**-1000", "log(-1)*t + 1", "t/exp(700)",
                                  "A**A**A**A*t", "2**2**2**2**t", "(1/3)**100*t"])
def test_constants_within_floating_point_are_kept_exact(text):
    parse_time_expression(text, "f", ["A"])


@pytest.mark.parametrize("tower", ["2**2**2**2**2**2*t", "2**2**2**2**2**2**t"])
def test_validating_a_power_tower_ends_at_once_with_one_line(tower):
    """A process, so that a hang fails (at the bound) instead of stopping the suite: sympy
    computing 2**(2**65536) exactly grows without end."""
    import subprocess
    import sys

    from conftest import ROOT

    res = subprocess.run([sys.executable, "-m", "udetask", "validate",
                          str(CONFIGS / "twolink.yaml"), "--set",
                          f"reference.desired=[{tower!r}, 'cos(pi*t)']"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: reference.desired[0]: "), lines
