"""The classical fourth-order Runge-Kutta step, for any state that can be advanced.

    k1 = f(0, x),  k2 = f(½, x ⊕ ½h k1),  k3 = f(½, x ⊕ ½h k2),  k4 = f(1, x ⊕ h k3)
    x⁺ = x ⊕ (h/6) (k1 + 2 k2 + 2 k3 + k4)

``f(c, x)`` is the derivative at the stage time t + c h, given as the number of half steps
(0, 1, 1, 2) so that a caller with a tabulated input indexes its table.  ``⊕`` is ``advance``:
plain ``x + c k`` for vectors, ``pin.integrate`` for configurations on Pinocchio's manifold
(the closed loop's state is the tuple (q, q̇, z)).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from udetask.jit import njit

X = TypeVar("X")
K = TypeVar("K")


@njit(cache=True)
def axpy(x, a, y):
    """x + a y."""
    return x + a * y


@njit(cache=True)
def rk4_weights(k1, k2, k3, k4):
    """k1 + 2 (k2 + k3) + k4."""
    return k1 + 2.0 * (k2 + k3) + k4


def vector_advance(x: np.ndarray, k: np.ndarray, c: float) -> np.ndarray:
    """x ⊕ c k on a vector space."""
    return axpy(x, c, k)


def vector_combine(k1: np.ndarray, k2: np.ndarray, k3: np.ndarray, k4: np.ndarray
                   ) -> np.ndarray:
    """k1 + 2 k2 + 2 k3 + k4 on a vector space."""
    return rk4_weights(k1, k2, k3, k4)


def rk4_step(f: Callable[[int, X], K], x: X, h: float,
             advance: Callable[[X, K, float], X] = vector_advance,  # type: ignore[assignment]
             combine: Callable[[K, K, K, K], K] = vector_combine,  # type: ignore[assignment]
             k1: K | None = None) -> X:
    """One RK4 step of size ``h`` from ``x`` (``k1`` = f(0, x) when the caller has it)."""
    if k1 is None:
        k1 = f(0, x)
    half = 0.5 * h
    k2 = f(1, advance(x, k1, half))
    k3 = f(1, advance(x, k2, half))
    k4 = f(2, advance(x, k3, h))
    return advance(x, combine(k1, k2, k3, k4), h / 6.0)


def tuple_combine(k1: tuple[Any, ...], k2: tuple[Any, ...], k3: tuple[Any, ...],
                  k4: tuple[Any, ...]) -> tuple[Any, ...]:
    """:func:`vector_combine` element by element of tuples of vectors."""
    return tuple(rk4_weights(a, b, c, d) for a, b, c, d in zip(k1, k2, k3, k4))
