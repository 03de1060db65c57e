"""Expressions of time from a config, parsed by an explicit grammar: data, never code.

A config writes y_d(t), F(t) and τ_d(t) as text such as ``0.21 - 0.03*sin(pi*t)``.  The text is
parsed with Python's ``ast`` in ``eval`` mode and then *only read*: every node must belong to
the grammar below, and the sympy expression is built from the tree here.  Nothing from the
text reaches ``eval``, ``exec`` or a parser that evaluates.

Grammar::

    expr   := number | name | expr OP expr | ("-" | "+") expr | call
    OP     := + | - | * | / | **
    name   := t | pi | e
    call   := FUNCTION "(" expr ["," expr] ")"     positional arguments only

``FUNCTION`` is one of :data:`FUNCTIONS` (atan2 takes two arguments, the others one).  Numbers
are finite reals.  Names other than those above, attributes, subscripts, strings, lambdas,
comprehensions, comparisons and keyword arguments are refused, as are texts longer than
:data:`MAX_LENGTH` characters or nested deeper than :data:`MAX_DEPTH`.

The controller needs y_d and F twice differentiable (α̇1 of eq. 20 uses their second
derivatives), so functions that are not (abs, sign, min, max, floor, ceiling, Heaviside, ...)
are refused with a smooth alternative.
"""

from __future__ import annotations

import ast
import math

import sympy as sp

from udetask.errors import ConfigError

T = sp.Symbol("t", real=True)
MAX_LENGTH = 500
MAX_DEPTH = 40

#: the functions an expression may call, with their number of arguments
FUNCTIONS: dict[str, tuple[object, int]] = {
    "sin": (sp.sin, 1), "cos": (sp.cos, 1), "tan": (sp.tan, 1),
    "asin": (sp.asin, 1), "acos": (sp.acos, 1), "atan": (sp.atan, 1), "atan2": (sp.atan2, 2),
    "sinh": (sp.sinh, 1), "cosh": (sp.cosh, 1), "tanh": (sp.tanh, 1),
    "exp": (sp.exp, 1), "log": (sp.log, 1), "sqrt": (sp.sqrt, 1),
}
#: the names an expression may use
NAMES = {"t": T, "pi": sp.pi, "e": sp.E}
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
_OPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
        ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b,
        ast.Pow: lambda a, b: a ** b}


def function_list() -> str:
    """The allowed functions and names, for messages and the README."""
    return ", ".join([*FUNCTIONS, *[n for n in NAMES if n != "t"]])


class _Refused(Exception):
    pass


def _build(node: ast.AST, depth: int) -> sp.Expr:
    if depth > MAX_DEPTH:
        raise _Refused(f"is nested deeper than {MAX_DEPTH} levels")
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _Refused(f"contains {type(v).__name__} {v!r}; only real numbers are allowed")
        if not math.isfinite(float(v)):
            raise _Refused(f"contains the non-finite number {v!r}")
        if isinstance(v, int) and abs(v) <= 10**6:
            return sp.Integer(v)       # exact, as sympy's own parser reads a whole number
        return sp.Float(float(v))
    if isinstance(node, ast.Name):
        if node.id in NAMES:
            return NAMES[node.id]
        raise _Refused(f"uses the unknown name {node.id!r}; only t, pi and e are defined")
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        left, right = _build(node.left, depth + 1), _build(node.right, depth + 1)
        if isinstance(node.op, ast.Pow) and left.is_Number and right.is_Number and not (
                left.is_Integer and right.is_Integer and abs(int(right)) <= 64
                and abs(int(left)) <= 10**6):
            # a power of two numbers is computed here in floating point, bounded: sympy's
            # exact arithmetic would take forever on 9**9**9**9
            try:
                value = math.pow(float(left), float(right))
            except (OverflowError, ValueError):
                raise _Refused("has a power of numbers that overflows or is undefined") from None
            if not math.isfinite(value):
                raise _Refused("has a power of numbers that overflows")
            return sp.Float(value)
        return _OPS[type(node.op)](left, right)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        arg = _build(node.operand, depth + 1)
        return -arg if isinstance(node.op, ast.USub) else arg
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
        fn, arity = FUNCTIONS[name]
        if len(node.args) != arity:
            raise _Refused(f"gives {name}() {len(node.args)} arguments; it takes {arity}")
        return fn(*[_build(a, depth + 1) for a in node.args])  # type: ignore[operator]
    what = type(node).__name__
    if isinstance(node, ast.BinOp):
        what = f"the operator {type(node.op).__name__}"
    raise _Refused(f"contains {what}, which the expression grammar does not allow (numbers, t, "
                   "pi, e, + - * / ** and the listed functions)")


def parse_time_expression(text: str | float | int, field: str) -> sp.Expr:
    """``text`` as a sympy expression of ``t`` alone, by the grammar of the module docstring.

    Raises :class:`ConfigError` naming ``field`` when the text is not in the grammar.
    """
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise ConfigError(field, f"expected an expression of t or a number, got {text!r}")
    if isinstance(text, (int, float)):
        if not math.isfinite(float(text)):
            raise ConfigError(field, f"{text!r} is not finite")
        return sp.Float(float(text))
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
        expr = _build(tree.body, 0)
    except _Refused as exc:
        raise ConfigError(field, f"{text!r} {exc}") from None
    except (OverflowError, ValueError, TypeError, ZeroDivisionError, RecursionError) as exc:
        raise ConfigError(field, f"{text!r} cannot be evaluated ({type(exc).__name__})") from None
    if not isinstance(expr, sp.Expr) or expr.free_symbols - {T}:
        raise ConfigError(field, f"{text!r} is not a real expression of t")
    return expr
