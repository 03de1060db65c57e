"""Exact time derivatives of the config's expressions, computed by sympy once and cached.

The controller needs y_d and the constraint functions with two derivatives.  sympy
differentiates the parsed tree exactly (:func:`udetask.expressions.to_sympy`) and the answers
are turned back into trees of the same grammar (:func:`from_sympy`), which
:func:`udetask.expressions.evaluate` computes with numpy.  Importing sympy costs about 0.3 s,
so the derivative trees are kept in a JSON cache keyed by the expression's text, and sympy is
imported only when a text is not in it.  Values never depend on the cache: a hit and a miss
give the same trees.

The cache is ``$UDETASK_CACHE_DIR/derivatives.json`` (default ``$XDG_CACHE_HOME/udetask`` or
``~/.cache/udetask``).  It is written atomically, only by udetask (a file there that is not
udetask's cache is left alone and not used), and a damaged or foreign entry is recomputed; an
unwritable folder only costs the time sympy takes.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from udetask.errors import ConfigError
from udetask.expressions import Node, has_t, parameters_of, time_symbol, to_sympy, valid_tree

FORMAT = "udetask-derivatives-1"
#: the highest derivative kept (the NSDF needs two)
ORDERS = 2
_MEMORY: dict[str, list[Node]] = {}
_FILE_READ = [False]


def cache_file() -> Path:
    """Where the derivative cache lives (module docstring)."""
    base = os.environ.get("UDETASK_CACHE_DIR")
    if not base:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = str(Path(xdg) / "udetask")
    return Path(base) / "derivatives.json"


def _read() -> dict[str, Any] | None:
    """The cache file's entries, {} when there is none, None when the file is not ours."""
    path = cache_file()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != FORMAT \
            or not isinstance(data.get("entries"), dict):
        return None
    return data["entries"]


def _load_file() -> None:
    if _FILE_READ[0]:
        return
    _FILE_READ[0] = True
    entries = _read() or {}
    for key, value in entries.items():
        if isinstance(value, list) and len(value) == ORDERS:
            trees = [valid_tree(v) for v in value]
            if all(t is not None for t in trees):
                _MEMORY.setdefault(key, trees)  # type: ignore[arg-type]


def _write(key: str, trees: list[Node]) -> None:
    """Add one entry to the cache file (atomically; never over a file that is not ours)."""
    path = cache_file()
    with contextlib.suppress(OSError):
        entries = _read()
        if entries is None:
            return
        entries[key] = trees
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".derivatives-", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump({"format": FORMAT, "entries": entries}, f, separators=(",", ":"))
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise


def derivatives(text: str | float, tree: Node, field: str) -> list[Node]:
    """[dy/dt, d²y/dt²] of ``tree`` (parsed from ``text``) as trees."""
    if not has_t(tree):
        return [("int", 0)] * ORDERS
    key = repr(text) if not isinstance(text, str) else text.strip()
    used = parameters_of(tree)
    if used:         # the same text with other parameters is another expression
        key += "\x1f" + ",".join(sorted(used))
    _load_file()
    hit = _MEMORY.get(key)
    if hit is not None:
        return hit
    import sympy as sp

    expr = to_sympy(tree)
    trees = []
    for order in range(1, ORDERS + 1):
        expr = sp.diff(expr, time_symbol())
        try:
            trees.append(from_sympy(expr))
        except _NotInGrammar as exc:
            raise ConfigError(field, f"{text!r}: its derivative of order {order} needs {exc}, "
                              "which is not smooth; write a smooth expression (e.g. "
                              "sqrt(x**2 + 1e-6) for |x|)") from None
    _MEMORY[key] = trees
    _write(key, trees)
    return trees


class _NotInGrammar(Exception):
    pass


_FUNCTION_NAMES = {"sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos",
                   "atan": "atan", "atan2": "atan2", "sinh": "sinh", "cosh": "cosh",
                   "tanh": "tanh", "exp": "exp", "log": "log", "Abs": "abs", "sign": "sign"}


def from_sympy(expr: Any) -> Node:
    """A sympy expression of t as a tree of :mod:`udetask.expressions` (sqrt, 1/sqrt and
    rationals written as numpy computes them best)."""
    import sympy as sp

    if expr.is_Symbol:
        return ("t",) if expr.name == "t" else ("param", expr.name)
    if expr is sp.pi:
        return ("pi",)
    if expr is sp.E:
        return ("e",)
    if expr.is_Integer:
        return ("int", int(expr))
    if expr.is_Rational:
        return ("num", float(expr))
    if expr.is_Float:
        return ("num", float(expr))
    if expr in (sp.zoo, sp.nan) or (expr.is_number and not expr.is_real):
        return ("num", math.nan)
    if expr is sp.oo:
        return ("num", math.inf)
    if expr is sp.S.NegativeInfinity:
        return ("num", -math.inf)
    if expr.is_Add:
        return ("add", *[from_sympy(a) for a in expr.args])
    if expr.is_Mul:
        return ("mul", *[from_sympy(a) for a in expr.args])
    if expr.is_Pow:
        base, power = expr.args
        if power == sp.S.Half:
            return ("fn", "sqrt", from_sympy(base))
        if power == -sp.S.Half:
            return ("div", ("int", 1), ("fn", "sqrt", from_sympy(base)))
        return ("pow", from_sympy(base), from_sympy(power))
    if isinstance(expr, sp.Function):
        name = _FUNCTION_NAMES.get(type(expr).__name__)
        if name is None:
            raise _NotInGrammar(f"{type(expr).__name__}()")
        return ("fn", name, *[from_sympy(a) for a in expr.args])
    raise _NotInGrammar(type(expr).__name__)
