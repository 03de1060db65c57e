"""The classical fourth-order Runge-Kutta step (the old udetask.sim.rk4, numpy)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def axpy(x: np.ndarray, a: float, y: np.ndarray) -> np.ndarray:
    """x + a y."""
    return x + a * y


def rk4_weights(k1, k2, k3, k4):
    """k1 + 2 (k2 + k3) + k4."""
    return k1 + 2.0 * (k2 + k3) + k4


def vector_advance(x: np.ndarray, k: np.ndarray, c: float) -> np.ndarray:
    """x ⊕ c k on a vector space."""
    return axpy(x, c, k)


def rk4_step(f: Callable[[int, Any], Any], x: Any, h: float,
             advance: Callable[[Any, Any, float], Any] = vector_advance,
             combine: Callable[[Any, Any, Any, Any], Any] = rk4_weights,
             k1: Any = None) -> Any:
    """One RK4 step of size ``h`` from ``x``; ``f(c, x)`` the derivative at t + c h/2."""
    if k1 is None:
        k1 = f(0, x)
    half = 0.5 * h
    k2 = f(1, advance(x, k1, half))
    k3 = f(1, advance(x, k2, half))
    k4 = f(2, advance(x, k3, h))
    return advance(x, combine(k1, k2, k3, k4), h / 6.0)


def tuple_combine(k1: tuple, k2: tuple, k3: tuple, k4: tuple) -> tuple:
    """:func:`rk4_weights` element by element of tuples of vectors."""
    return tuple(rk4_weights(a, b, c, d) for a, b, c, d in zip(k1, k2, k3, k4))
