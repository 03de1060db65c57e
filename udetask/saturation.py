"""Actuator saturation, eq. (2): U(τ) = min(max(τ, -U_m), U_m) per joint.

Shared by the plant (which applies it) and the controllers whose auxiliary systems react to the
deficit U(τ) - τ (eqs. 21, 36 and the adaptive NN's θ system).
"""

from __future__ import annotations

import numpy as np

from udetask.jit import njit


@njit(cache=True)
def saturate(tau, limit):
    """U(τ) of eq. (2)."""
    return np.minimum(np.maximum(tau, -limit), limit)
