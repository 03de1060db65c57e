"""Actuator saturation, eq. (2): U(τ) = min(max(τ, -U_m), U_m) per joint."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def saturate(tau, limit):
    """U(τ) of eq. (2)."""
    return np.minimum(np.maximum(tau, -limit), limit)
