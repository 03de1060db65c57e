"""Expressions of time from a config, parsed by an explicit grammar: data, never code.

A config writes y_d(t), F(t) and τ_d(t) as text such as ``0.21 - 0.03*sin(pi*t)``.  The text is
parsed with Python's ``ast`` in ``eval`` mode and then *only read*: every node must belong to
the grammar below, and a plain tree of tuples (:data:`Node`) is built from it here.  Nothing
from the text reaches ``eval``, ``exec`` or a parser that evaluates: :func:`evaluate` walks the
tree with numpy functions.  sympy sees the tree only to differentiate it
(:mod:`udetask.derivatives`, whose answers are cached as trees of the same kind).

Grammar::

    expr   := number | name | expr OP expr | ("-" | "+") expr | call
    OP     := + | - | * | / | **
    name   := t | pi | e | a parameter of the config's ``parameters`` section
    call   := FUNCTION "(" expr ["," expr] ")"     positional arguments only

``FUNCTION`` is one of :data:`FUNCTIONS` (atan2 takes two arguments, the others one).  Numbers
are finite reals, and so must be every constant part of an expression, computed in float64
while parsing: a tower of powers such as ``2**2**2**2**2**2`` (whose exact value has 2**65536
bits, which sympy would try to compute), ``exp(exp(exp(100)))`` or ``10**400`` overflows and is
refused, naming the field; the tree itself keeps the exact numbers for sympy.  Names other
than those above, attributes, subscripts, strings, lambdas, comprehensions, comparisons and
keyword arguments are refused, as are texts longer than :data:`MAX_LENGTH` characters or
nested deeper than :data:`MAX_DEPTH`.

The controller needs y_d and F twice differentiable (α̇1 of eq. 20 uses their second
derivatives), so functions that are not (abs, sign, min, max, floor, ceiling, Heaviside, ...)
are refused with a smooth alternative.
"""

from __future__ import annotations

import ast
import math
from typing import Any

import numpy as np

from udetask.errors import ConfigError

MAX_LENGTH = 500
MAX_DEPTH = 40

#: a parsed expression: ("t",), ("num", float), ("int", int), ("pi",), ("e",), ("param", name),
#: ("add" | "mul", a, b, ...), ("sub" | "div" | "pow", a, b), ("neg", a), ("fn", name, *args)
Node = tuple[Any, ...]

#: the functions an expression may call, with their number of arguments and numpy function
FUNCTIONS: dict[str, tuple[int, Any]] = {
    "sin": (1, np.sin), "cos": (1, np.cos), "tan": (1, np.tan),
    "asin": (1, np.arcsin), "acos": (1, np.arccos), "atan": (1, np.arctan),
    "atan2": (2, np.arctan2),
    "sinh": (1, np.sinh), "cosh": (1, np.cosh), "tanh": (1, np.tanh),
    "exp": (1, np.exp), "log": (1, np.log), "sqrt": (1, np.sqrt),
}
#: functions only a derivative may contain (d|x|/dx of a smooth |x| written by sympy)
DERIVATIVE_FUNCTIONS: dict[str, tuple[int, Any]] = {"abs": (1, np.abs), "sign": (1, np.sign)}
#: the names an expression may use
NAMES: dict[str, Node] = {"t": ("t",), "pi": ("pi",), "e": ("e",)}
#: refused because they are not twice differentiable, with what to write instead
NOT_SMOOTH = {
    "abs": "sqrt(x**2 + 1e-6) for a smooth |x|",
    "Abs": "sqrt(x**2 + 1e-6) for a smooth |x|",
    "sign": "tanh(x/0.01) for a smooth sign",
    "min": "(a + b - sqrt((a - b)**2 + 1e-6))/2 for a smooth min",
    "max": "(a + b + sqrt((a - b)**2 + 1e-6))/2 for a smooth max",
    "Min": "(a + b - sqrt((a - b)**2 + 1e-6))/2 for a smooth min",
    "Max": "(a + b + sqrt((a - b)**2 + 1e-6))/2 for a smooth max",
    "floor": "a smooth ramp", "ceiling": "a smooth ramp", "ceil": "a smooth ramp",
    "round": "a smooth ramp", "Heaviside": "(1 + tanh(x/0.01))/2 for a smooth step",
    "step": "(1 + tanh(x/0.01))/2 for a smooth step",
}
_OPS = {ast.Add: "add", ast.Sub: "sub", ast.Mult: "mul", ast.Div: "div", ast.Pow: "pow"}
#: the largest whole number kept exact (as sympy's own parser keeps it)
EXACT_INT = 10**6


def function_list() -> str:
    """The allowed functions and names, for messages and the README."""
    return ", ".join([*FUNCTIONS, *[n for n in NAMES if n != "t"]])


class _Refused(Exception):
    pass


def is_number(node: Node) -> bool:
    """True for a number leaf."""
    return node[0] in ("num", "int")


def has_t(node: Node) -> bool:
    """True when ``node`` depends on t."""
    if node[0] == "t":
        return True
    return any(isinstance(c, tuple) and has_t(c) for c in node[1:])


def _power_of_numbers(left: Node, right: Node) -> Node:
    """A power of two numbers, bounded: kept exact for small whole numbers, else computed in
    floating point (exact arithmetic would take forever on 9**9**9**9)."""
    a, b = left[1], right[1]
    if left[0] == right[0] == "int" and abs(b) <= 64 and abs(a) <= EXACT_INT:
        return ("pow", left, right)
    try:
        value = math.pow(float(a), float(b))
    except (OverflowError, ValueError):
        raise _Refused("has a power of numbers that overflows or is undefined") from None
    if not math.isfinite(value):
        raise _Refused("has a power of numbers that overflows")
    return ("num", value)


#: math's functions for the value of a constant sub-expression (exp(exp(100)) is refused)
_MATH = {"sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin,
         "acos": math.acos, "atan": math.atan, "atan2": math.atan2, "sinh": math.sinh,
         "cosh": math.cosh, "tanh": math.tanh, "exp": math.exp, "log": math.log,
         "sqrt": math.sqrt}
#: log2 of the smallest positive float64 (a subnormal): an exact power below it underflows
_LOG2_TINY = -1074.0


def _refuse_overflow(node: ast.AST) -> _Refused:
    return _Refused(f"has the constant {ast.unparse(node)!r}, which overflows floating point "
                    "(|value| > 1.8e308: a tower of powers or a huge exponent); write a "
                    "smaller constant")


def _constant_power(a: float, b: float, node: ast.AST) -> float:
    """a**b of two constants that stay an exact ``pow`` for sympy: the value must fit a
    float64 at both ends, because sympy would compute it exactly (2**-(2**1000) has 2**1000
    bits, which no machine holds).  The magnitude is bounded through log2|a**b| = b*log2|a|,
    which is never large to compute."""
    if a not in (0.0, 1.0, -1.0) and b * math.log2(abs(a)) < _LOG2_TINY:
        raise _Refused(f"has the constant {ast.unparse(node)!r}, which underflows floating "
                       "point (|value| < 5e-324); write 0 or a larger constant")
    return math.pow(a, b)


def _constant_value(tree: Node, values: list[float | None], node: ast.AST) -> float | None:
    """The float64 value of a constant ``tree`` built from ``node`` whose operands have
    ``values`` (None: depends on t or a parameter, or undefined).  The tree itself is kept
    as it is (sympy differentiates it exactly); only its magnitude is bounded, so that sympy
    is never asked to compute a number that overflows (``2**2**2**2**2**2``, whose exact
    value has 2**65536 bits) and numpy never gets an infinity from a constant."""
    if any(v is None for v in values):
        return None
    tag = tree[0]
    try:
        if tag == "add":
            out = values[0] + values[1]  # type: ignore[operator]
        elif tag == "sub":
            out = values[0] - values[1]  # type: ignore[operator]
        elif tag == "mul":
            out = values[0] * values[1]  # type: ignore[operator]
        elif tag == "div":
            out = values[0] / values[1]  # type: ignore[operator]
        elif tag == "pow":
            out = _constant_power(values[0], values[1], node)  # type: ignore[arg-type]
        elif tag == "neg":
            out = -values[0]  # type: ignore[operator]
        else:
            out = _MATH[tree[1]](*values)
    except OverflowError:
        raise _refuse_overflow(node) from None
    except (ValueError, ZeroDivisionError):
        return None             # undefined: numpy's NaN is then refused where it is used
    if math.isinf(out):
        raise _refuse_overflow(node)
    return None if math.isnan(out) else out


def _build(node: ast.AST, depth: int, names: frozenset[str] = frozenset()
           ) -> tuple[Node, float | None]:
    """The tree of ``node`` and, when it is a constant, its float64 value (else None)."""
    if depth > MAX_DEPTH:
        raise _Refused(f"is nested deeper than {MAX_DEPTH} levels")
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _Refused(f"contains {type(v).__name__} {v!r}; only real numbers are allowed")
        if not math.isfinite(float(v)):
            raise _Refused(f"contains the non-finite number {v!r}")
        if isinstance(v, int) and abs(v) <= EXACT_INT:
            return ("int", v), float(v)
        return ("num", float(v)), float(v)
    if isinstance(node, ast.Name):
        if node.id in NAMES:
            tree = NAMES[node.id]
            return tree, None if tree[0] == "t" else float(_CONSTANTS[tree[0]])
        if node.id in names:
            return ("param", node.id), None
        known = ", ".join(["t", "pi", "e", *sorted(names)])
        raise _Refused(f"uses the unknown name {node.id!r}; the names defined are {known} "
                       "(add a number to the config's parameters section to define one)")
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        (left, lv), (right, rv) = (_build(node.left, depth + 1, names),
                                   _build(node.right, depth + 1, names))
        op = _OPS[type(node.op)]
        if op == "pow" and is_number(left) and is_number(right):
            tree = _power_of_numbers(left, right)
            if is_number(tree):
                return tree, float(tree[1])
        else:
            tree = (op, left, right)
        return tree, _constant_value(tree, [lv, rv], node)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        arg, value = _build(node.operand, depth + 1, names)
        if isinstance(node.op, ast.UAdd):
            return arg, value
        tree = ("neg", arg)
        return tree, _constant_value(tree, [value], node)
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name):
            raise _Refused("calls something that is not a plain function name")
        name = node.func.id
        if name in NOT_SMOOTH:
            raise _Refused(f"uses {name}(), which is not twice differentiable (the NSDF needs "
                           f"y_d and F with two derivatives); write {NOT_SMOOTH[name]}")
        if name not in FUNCTIONS:
            raise _Refused(f"calls the unknown function {name!r}; use one of "
                           f"{', '.join(FUNCTIONS)}")
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
            raise _Refused(f"passes keyword or starred arguments to {name}()")
        arity = FUNCTIONS[name][0]
        if len(node.args) != arity:
            raise _Refused(f"gives {name}() {len(node.args)} arguments; it takes {arity}")
        built = [_build(a, depth + 1, names) for a in node.args]
        tree = ("fn", name, *[b[0] for b in built])
        return tree, _constant_value(tree, [b[1] for b in built], node)
    what = type(node).__name__
    if isinstance(node, ast.BinOp):
        what = f"the operator {type(node.op).__name__}"
    raise _Refused(f"contains {what}, which the expression grammar does not allow (numbers, t, "
                   "pi, e, + - * / ** and the listed functions)")


def parse_tree(text: str | float | int, field: str, parameters: Any = ()) -> Node:
    """``text`` as a :data:`Node` tree, by the grammar of the module docstring; the names in
    ``parameters`` (a collection of str) stand for numbers given at evaluation.

    Raises :class:`ConfigError` naming ``field`` when the text is not in the grammar.
    """
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise ConfigError(field, f"expected an expression of t or a number, got {text!r}")
    if isinstance(text, (int, float)):
        if not math.isfinite(float(text)):
            raise ConfigError(field, f"{text!r} is not finite")
        return ("num", float(text))
    if len(text) > MAX_LENGTH:
        raise ConfigError(field, f"the expression is {len(text)} characters long; at most "
                          f"{MAX_LENGTH} are allowed")
    if "\x00" in text:
        raise ConfigError(field, "the expression contains a NUL character")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        raise ConfigError(field, f"cannot parse {text!r}; write an expression of t such as "
                          "'0.2*sin(pi*t)'") from None
    try:
        return _build(tree.body, 0, frozenset(parameters))[0]
    except _Refused as exc:
        raise ConfigError(field, f"{text!r} {exc}") from None
    except (OverflowError, ValueError, TypeError, ZeroDivisionError, RecursionError) as exc:
        raise ConfigError(field, f"{text!r} cannot be evaluated ({type(exc).__name__})") from None


def evaluate(node: Node, t: np.ndarray, memo: dict[Node, Any] | None = None,
             values: dict[str, float] | None = None) -> np.ndarray:
    """The value of ``node`` at the times ``t`` (numpy arithmetic: NaN or inf where it is
    undefined; the caller sets ``np.errstate``), with the parameters' ``values``.  Repeated
    subtrees are computed once (``memo`` is for one set of ``values``)."""
    memo = {} if memo is None else memo
    if values:
        for name, value in values.items():
            memo.setdefault(("param", name), np.float64(value))
    value = np.broadcast_to(_value(node, t, memo), t.shape)
    return np.array(value, dtype=float)


_CONSTANTS = {"pi": np.float64(math.pi), "e": np.float64(math.e)}


def _value(node: Node, t: np.ndarray, memo: dict[Node, Any]) -> Any:
    hit = memo.get(node)
    if hit is not None:
        return hit
    tag = node[0]
    if tag == "t":
        out: Any = t
    elif tag in ("num", "int"):
        out = np.float64(node[1])
    elif tag in _CONSTANTS:
        out = _CONSTANTS[tag]
    elif tag == "add":
        out = _value(node[1], t, memo)
        for c in node[2:]:
            out = out + _value(c, t, memo)
    elif tag == "mul":
        out = _value(node[1], t, memo)
        for c in node[2:]:
            out = out * _value(c, t, memo)
    elif tag == "sub":
        out = _value(node[1], t, memo) - _value(node[2], t, memo)
    elif tag == "div":
        out = _value(node[1], t, memo) / _value(node[2], t, memo)
    elif tag == "pow":
        out = np.power(_value(node[1], t, memo), _value(node[2], t, memo))
    elif tag == "neg":
        out = -_value(node[1], t, memo)
    elif tag == "param":
        raise KeyError(f"no value for the parameter {node[1]!r}")
    elif tag == "fn":
        fn = (FUNCTIONS.get(node[1]) or DERIVATIVE_FUNCTIONS[node[1]])[1]
        out = fn(*[_value(c, t, memo) for c in node[2:]])
    else:
        raise ValueError(f"not an expression node: {tag!r}")
    memo[node] = out
    return out


def valid_tree(obj: Any, depth: int = 0) -> Node | None:
    """``obj`` (JSON lists, e.g. read from the derivative cache) as a :data:`Node` when it is
    one of this module's trees, else None: a damaged cache is never trusted."""
    if depth > 400 or not isinstance(obj, (list, tuple)) or not obj:
        return None
    tag = obj[0]
    if tag in ("t", "pi", "e") and len(obj) == 1:
        return (tag,)
    if tag == "num" and len(obj) == 2 and isinstance(obj[1], (int, float)) \
            and not isinstance(obj[1], bool):
        return ("num", float(obj[1]))
    if tag == "int" and len(obj) == 2 and isinstance(obj[1], int) \
            and not isinstance(obj[1], bool):
        return ("int", obj[1])
    if tag == "param" and len(obj) == 2 and isinstance(obj[1], str) and obj[1].isidentifier():
        return ("param", obj[1])
    arity = {"add": None, "mul": None, "sub": 2, "div": 2, "pow": 2, "neg": 1}
    if tag in arity:
        args = obj[1:]
        if (arity[tag] is None and len(args) < 2) or (arity[tag] and len(args) != arity[tag]):
            return None
        kids = [valid_tree(a, depth + 1) for a in args]
        return None if any(k is None for k in kids) else (tag, *kids)
    if tag == "fn" and len(obj) >= 3 and isinstance(obj[1], str):
        spec = FUNCTIONS.get(obj[1]) or DERIVATIVE_FUNCTIONS.get(obj[1])
        if spec is None or len(obj) - 2 != spec[0]:
            return None
        kids = [valid_tree(a, depth + 1) for a in obj[2:]]
        return None if any(k is None for k in kids) else ("fn", obj[1], *kids)
    return None


# ------------------------------------------------------------------ sympy, for derivatives
def to_sympy(node: Node) -> Any:
    """The exact sympy expression of a tree (sympy is imported here, not before)."""
    import sympy as sp

    tag = node[0]
    if tag == "t":
        return time_symbol()
    if tag == "int":
        return sp.Integer(node[1])
    if tag == "num":
        return sp.Float(node[1])
    if tag == "pi":
        return sp.pi
    if tag == "e":
        return sp.E
    if tag == "param":
        return sp.Symbol(node[1], real=True)
    if tag == "neg":
        return -to_sympy(node[1])
    if tag == "fn":
        fn = getattr(sp, {"abs": "Abs"}.get(node[1], node[1]))
        return fn(*[to_sympy(c) for c in node[2:]])
    kids = [to_sympy(c) for c in node[1:]]
    if tag == "add":
        return sp.Add(*kids)
    if tag == "mul":
        return sp.Mul(*kids)
    if tag == "sub":
        return kids[0] - kids[1]
    if tag == "div":
        return kids[0] / kids[1]
    if tag == "pow":
        return kids[0] ** kids[1]
    raise ValueError(f"not an expression node: {tag!r}")


def parse_time_expression(text: str | float | int, field: str, parameters: Any = ()) -> Any:
    """``text`` as an exact sympy expression of ``t`` (the tree of :func:`parse_tree`)."""
    return to_sympy(parse_tree(text, field, parameters))


def parameters_of(node: Node) -> set[str]:
    """The parameter names a tree uses."""
    if node[0] == "param":
        return {node[1]}
    out: set[str] = set()
    for c in node[1:]:
        if isinstance(c, tuple):
            out |= parameters_of(c)
    return out



def time_symbol() -> Any:
    """sympy's real symbol ``t`` (sympy keeps one object per name and assumptions)."""
    import sympy as sp

    return sp.Symbol("t", real=True)


def __getattr__(name: str) -> Any:
    """``T``, the sympy symbol of time, imported with sympy only when asked for."""
    if name == "T":
        return time_symbol()
    raise AttributeError(name)
