"""The checks made once per step, and the exact peaks taken at every step.

Codes of :func:`step_checks`: 0 fine, 1 non-finite state or torque, 2 a joint faster than
``max_velocity``, 3 a commanded torque beyond ``max_torque``, 4 the output outside its box
(the second value is the joint or axis).
"""

from __future__ import annotations

import numpy as np
from numba import njit

FINE, NON_FINITE, TOO_FAST, TOO_MUCH_TORQUE, OUTSIDE_BOX = range(5)


@njit(cache=True)
def step_checks(q, v, tau, applied, x, lower, upper, max_velocity, max_torque, limit,
                peak_commanded, peak_applied, saturated_steps):
    """Per-step checks in one pass (module docstring), and the running peaks of |τ|, |U(τ)|
    and the count of steps with |τ_i| >= U_m,i, updated in place (for finite steps)."""
    for i in range(q.shape[0]):
        if not np.isfinite(q[i]):
            return NON_FINITE, i
    for i in range(v.shape[0]):
        if not np.isfinite(v[i]):
            return NON_FINITE, i
        if abs(v[i]) > max_velocity:
            return TOO_FAST, i
    for i in range(tau.shape[0]):
        if not np.isfinite(tau[i]):
            return NON_FINITE, i
        if abs(tau[i]) > max_torque:
            return TOO_MUCH_TORQUE, i
    for i in range(tau.shape[0]):
        a = abs(tau[i])
        if a > peak_commanded[i]:
            peak_commanded[i] = a
        b = abs(applied[i])
        if b > peak_applied[i]:
            peak_applied[i] = b
        if a >= limit[i]:
            saturated_steps[i] += 1
    for i in range(x.shape[0]):
        if x[i] < -lower[i] or x[i] > upper[i]:
            return OUTSIDE_BOX, i
    return FINE, 0


@njit(cache=True)
def joint_limit_excess(angles, v, lower, upper, velocity_limit, worst):
    """How far the joints are beyond their URDF limits at one step.

    Returns (position joint, velocity joint): the index of the joint furthest beyond its
    position (velocity) limit, -1 when none is.  ``worst`` = [largest position excess, its
    joint, largest velocity excess, its joint] over the run, updated in place.
    """
    pos_joint, vel_joint = -1, -1
    pos_worst, vel_worst = 0.0, 0.0
    for i in range(v.shape[0]):
        excess = max(lower[i] - angles[i], angles[i] - upper[i])
        if excess > pos_worst:
            pos_worst, pos_joint = excess, i
        speed = abs(v[i]) - velocity_limit[i]
        if speed > vel_worst:
            vel_worst, vel_joint = speed, i
    if pos_worst > worst[0]:
        worst[0], worst[1] = pos_worst, pos_joint
    if vel_worst > worst[2]:
        worst[2], worst[3] = vel_worst, vel_joint
    return pos_joint, vel_joint
