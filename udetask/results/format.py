"""The one formatter of numbers in tables and summaries: a missing value (None, NaN) is "-"."""

from __future__ import annotations

import math
from collections.abc import Iterable


def number(value: float | None, spec: str = "{:.6f}") -> str:
    """One number, or "-" when it is missing or not finite."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return spec.format(value)


def numbers(values: Iterable[float | None] | float | None, spec: str = "{:.6f}",
            sep: str = ", ") -> str:
    """Several numbers joined by ``sep``; an empty or missing list is "-"."""
    if values is None or isinstance(values, (int, float)):
        return number(values, spec)
    out = sep.join(number(v, spec) for v in values)
    return out or "-"
