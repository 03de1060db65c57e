"""Config values that stand for vectors: one number for every element, or one per element."""

from __future__ import annotations

from typing import Any

import numpy as np

from udetask.errors import ConfigError


def as_vector(value: Any, n: int, field: str, what: str, *, exact: bool = False
              ) -> np.ndarray:
    """``value`` as n floats: one number stands for all n; otherwise exactly n are needed.
    ``exact``: a list needs its n values (a start state, where a forgotten coordinate copied
    from the first would start the run elsewhere without a word).

    Raises :class:`ConfigError` naming ``field`` (``what`` says what one element is).
    """
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if exact and isinstance(value, (list, tuple)) and len(value) != n:
        raise ConfigError(field, f"needs {n} value{'s' if n != 1 else ''} ({what}), got "
                          f"{len(value)}")
    if arr.size == 1:
        return np.full(n, float(arr.reshape(-1)[0]))
    if arr.shape != (n,):
        wanted = "1 value" if n == 1 else f"1 or {n} values"
        raise ConfigError(field, f"needs {wanted} ({what}), got {arr.size}")
    return arr
