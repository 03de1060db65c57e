"""Desired trajectories and constraint functions written as expressions of time.

The paper needs y_d(t) and the constraint functions F_i1(t), F_i2(t) with derivatives up to the
second order (Assumptions 2-3, eq. 20's α̇1).  Each is written in the config as a string such as
``0.21 - 0.03*sin(pi*t)``, read by the grammar of :mod:`udetask.expressions` (parsed, never
evaluated) into a tree, differentiated exactly by sympy (:mod:`udetask.derivatives`, cached by
text, so sympy is imported only for a text it has not seen) and computed by walking the trees
with numpy.  Because the integrator's step is fixed, every time at
which a stage is evaluated is known in advance: :meth:`Reference.table` evaluates all of them in
one vectorised call, and the simulation then only indexes arrays.

Each of y_d, F_i1 and F_i2 may instead be a family of functions built elsewhere with the same
``fill``/``evaluate``/``check_finite`` interface (:class:`FunctionFamily`): a reference from
data (:class:`udetask.data_reference.SampledFunctions`, a spline through samples with its exact
derivatives) is one.  :class:`Reference` tabulates either kind the same way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from udetask.derivatives import derivatives
from udetask.errors import ConfigError
from udetask.expressions import evaluate, parse_time_expression, parse_tree

__all__ = [
    "FunctionFamily",
    "Reference",
    "ReferenceSample",
    "ReferenceTable",
    "TimeFunctions",
    "parse_time_expression",
]


#: Rows of a tabulated reference sample (``ReferenceSample.row``, what compiled kernels take):
#: y_d, ẏ_d, ÿ_d, then F_i1 (``lower``) and F_i2 (``upper``) with their two derivatives.
YD, YD_DOT, YD_DDOT, LOWER, LOWER_DOT, LOWER_DDOT, UPPER, UPPER_DOT, UPPER_DDOT = range(9)
ROWS = 9


class ReferenceSample:
    """Desired output and constraint functions at one time, each an array of length m.

    The constraint is ``-lower <= y <= upper`` (the paper's -F_i1 <= y_i <= F_i2).  ``row`` is
    the (9, m) array of all nine, indexed by the row constants :data:`YD` ... :data:`UPPER_DDOT`.
    """

    __slots__ = ("row",)
    FIELDS = ("yd", "yd_dot", "yd_ddot", "lower", "lower_dot", "lower_ddot", "upper",
              "upper_dot", "upper_ddot")

    def __init__(self, row: np.ndarray) -> None:
        self.row = row

    yd = property(lambda self: self.row[YD], doc="y_d")
    yd_dot = property(lambda self: self.row[YD_DOT], doc="ẏ_d")
    yd_ddot = property(lambda self: self.row[YD_DDOT], doc="ÿ_d")
    lower = property(lambda self: self.row[LOWER], doc="F_i1")
    lower_dot = property(lambda self: self.row[LOWER_DOT], doc="Ḟ_i1")
    lower_ddot = property(lambda self: self.row[LOWER_DDOT], doc="F̈_i1")
    upper = property(lambda self: self.row[UPPER], doc="F_i2")
    upper_dot = property(lambda self: self.row[UPPER_DOT], doc="Ḟ_i2")
    upper_ddot = property(lambda self: self.row[UPPER_DDOT], doc="F̈_i2")


class ReferenceTable(NamedTuple):
    """:class:`ReferenceSample` rows evaluated at many times."""

    times: np.ndarray
    values: np.ndarray  # (len(times), 9, m) in ReferenceSample.FIELDS order

    def sample(self, index: int) -> ReferenceSample:
        """The sample at ``times[index]`` (a view, no copy)."""
        return ReferenceSample(self.values[index])


class TimeFunctions:
    """Several scalar expressions of t with exact derivatives, computed together with numpy.

    ``evaluate(times)`` returns an array of shape (len(times), orders, count) holding the value
    and its first ``orders - 1`` derivatives of each expression.
    """

    def __init__(self, texts: Sequence[str | float], field: str, orders: int = 3,
                 parameters: Mapping[str, float] | None = None) -> None:
        self.texts = list(texts)
        self.field = field
        self.parameters = dict(parameters or {})
        self.trees = [parse_tree(x, f"{field}[{i}]", self.parameters)
                      for i, x in enumerate(texts)]
        self.orders = orders
        self.count = len(self.trees)
        # flattened order: derivative-major, then expression
        rows = []
        for i, (text, tree) in enumerate(zip(self.texts, self.trees)):
            more = derivatives(text, tree, f"{field}[{i}]") if orders > 1 else []
            rows.append([tree, *more[: orders - 1]])
        self._flat = [rows[i][k] for k in range(orders) for i in range(self.count)]

    def __reduce__(self) -> tuple:
        """Pickled as its texts (the compiled function is rebuilt from them)."""
        return (TimeFunctions, (self.texts, self.field, self.orders, self.parameters))

    def check_finite(self, times: np.ndarray, vals: np.ndarray | None = None) -> None:
        """Refuse, naming ``field[i]``, the time and the value, an expression that is complex,
        non-finite or undefined (or has such a derivative) anywhere on ``times`` (``vals``:
        :meth:`evaluate`'s answer, when the caller has it)."""
        vals = self.evaluate(times) if vals is None else vals
        bad = ~np.isfinite(vals)
        if not bad.any():
            return
        if bad.any():
            k, order, i = np.argwhere(bad)[0]
            what = "its value" if order == 0 else f"its derivative of order {order}"
            raise ConfigError(f"{self.field}[{i}]", f"{self.texts[i]!r}: {what} is "
                              f"{vals[k, order, i]} at t={times[k]:.6g} (undefined, complex "
                              "or infinite there); change the expression")

    def fill(self, times: np.ndarray, out: np.ndarray) -> None:
        """Write values and derivatives at the 1-D ``times`` into ``out`` of shape
        (orders, count, len(times)) (time last: contiguous writes)."""
        memo: dict = {}      # common subexpressions (sin(pi*t) and its kin) computed once
        with np.errstate(all="ignore"):
            for j, tree in enumerate(self._flat):
                out[j // self.count, j % self.count] = evaluate(tree, times, memo,
                                                                self.parameters)

    def evaluate(self, times: np.ndarray) -> np.ndarray:
        """Values and derivatives at ``times``: shape (len(times), orders, count); NaN where
        the expression is undefined or complex."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        buf = np.empty((self.orders, self.count, times.size))
        self.fill(times, buf)
        return np.ascontiguousarray(buf.transpose(2, 0, 1))


@runtime_checkable
class FunctionFamily(Protocol):
    """``count`` functions of t with ``orders`` - 1 derivatives, computed together (what
    :class:`TimeFunctions` and a reference from data both are)."""

    field: str
    count: int
    orders: int

    def fill(self, times: np.ndarray, out: np.ndarray) -> None: ...

    def evaluate(self, times: np.ndarray) -> np.ndarray: ...

    def check_finite(self, times: np.ndarray, vals: np.ndarray | None = None) -> None: ...


#: one of y_d, F_i1, F_i2: expressions of t (texts or numbers), or a family built elsewhere
Source = Sequence[str | float] | FunctionFamily


def _count(source: Source) -> int:
    return source.count if isinstance(source, FunctionFamily) else len(source)


def _family(source: Source, field: str, parameters: Mapping[str, float] | None
            ) -> FunctionFamily:
    """``source`` itself when it is a family, else its expressions as :class:`TimeFunctions`."""
    if isinstance(source, FunctionFamily):
        if source.orders != 3:
            raise ConfigError(field, f"needs the value and two derivatives (orders 3, got "
                              f"{source.orders})")
        return source
    return TimeFunctions(source, field, parameters=parameters)


class Reference:
    """y_d(t), F_i1(t) and F_i2(t) for m task axes, with derivatives to the second order.

    Each is a list of expressions of t or a :class:`FunctionFamily` of derivative order 3
    (value, first and second derivative)."""

    def __init__(self, desired: Source, lower: Source, upper: Source,
                 field: str = "reference", parameters: Mapping[str, float] | None = None
                 ) -> None:
        m = _count(desired)
        for name, seq in (("lower", lower), ("upper", upper)):
            if _count(seq) != m:
                raise ConfigError(f"{field}.{name}", f"has {_count(seq)} entries but "
                                  f"{field}.desired has {m}; give one per task axis")
        self.m = m
        parts = [s if isinstance(s, FunctionFamily) else list(s) for s in (desired, lower, upper)]
        self._args = (*parts, field, dict(parameters or {}))
        self._desired, self._lower, self._upper = (
            _family(source, f"{field}.{name}", parameters)
            for source, name in zip(parts, ("desired", "lower", "upper")))

    def __reduce__(self) -> tuple:
        """Pickled as its expression texts and its families (a reference from data as its
        samples and settings)."""
        return (Reference, self._args)

    @property
    def families(self) -> tuple[FunctionFamily, FunctionFamily, FunctionFamily]:
        """The functions of y_d, F_i1 and F_i2."""
        return self._desired, self._lower, self._upper

    def table(self, times: np.ndarray) -> ReferenceTable:
        """Every quantity at every time in ``times`` in one vectorised evaluation."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        buf = np.empty((ROWS, self.m, times.size))
        self._desired.fill(times, buf[YD: YD_DDOT + 1])
        self._lower.fill(times, buf[LOWER: LOWER_DDOT + 1])
        self._upper.fill(times, buf[UPPER: UPPER_DDOT + 1])
        return ReferenceTable(times, np.ascontiguousarray(buf.transpose(2, 0, 1)))

    def at(self, t: float) -> ReferenceSample:
        """The sample at one time (slow path, for tests and start-up checks)."""
        return self.table(np.array([t])).sample(0)

    def check_assumptions(self, times: np.ndarray, axis_names: Sequence[str],
                          field: str = "reference") -> None:
        """Assumptions 2-3: F_i1, F_i2 > 0 and finite, -F_i1 < y_di < F_i2, on ``times``.

        Raises :class:`InfeasibleStartError` with the first time and axis where one fails.
        """
        self.check_table(self.table(times), axis_names, field)

    def check_table(self, table: ReferenceTable, axis_names: Sequence[str],
                    field: str = "reference") -> None:
        """:meth:`check_assumptions` on rows already tabulated (the loop checks each block it
        tabulates beyond what validation checked)."""
        from udetask.errors import InfeasibleStartError

        times, tab = table.times, table.values
        for functions, rows in ((self._desired, slice(YD, YD_DDOT + 1)),
                                (self._lower, slice(LOWER, LOWER_DDOT + 1)),
                                (self._upper, slice(UPPER, UPPER_DDOT + 1))):
            functions.check_finite(times, tab[:, rows])
        yd, lower, upper = tab[:, YD], tab[:, LOWER], tab[:, UPPER]
        checks = (
            (lower > 0, "lower", "constraint function F_i1 must be positive (Assumption 2)"),
            (upper > 0, "upper", "constraint function F_i2 must be positive (Assumption 2)"),
            (yd > -lower, "desired", "desired output is at or below its lower bound -F_i1 "
             "(Assumption 3)"),
            (yd < upper, "desired", "desired output is at or above its upper bound F_i2 "
             "(Assumption 3)"),
        )
        for ok, name, what in checks:
            if not ok.all():
                k, i = np.argwhere(~ok)[0]
                raise InfeasibleStartError(
                    f"{field}.{name}[{i}]",
                    f"{what} at t={times[k]:.4g} on axis {axis_names[i]}; widen the box or "
                    "move the trajectory")
