"""The checks made once per step (the old step_checks and joint_limit_excess, numpy).

Codes of :func:`step_checks`: 0 fine, 1 non-finite state or torque, 2 a joint faster than
``max_velocity``, 3 a commanded torque beyond ``max_torque``, 4 the output outside its box.
"""

from __future__ import annotations

import numpy as np

FINE, NON_FINITE, TOO_FAST, TOO_MUCH_TORQUE, OUTSIDE_BOX = range(5)


def step_checks(q, v, tau, applied, x, lower, upper, max_velocity, max_torque, limit,
                peak_commanded, peak_applied, saturated_steps, margin, t, z=()):
    """(code, joint or axis); updates the peaks of |τ| and |U(τ)|, the count of saturated
    steps and ``margin`` = [smallest box margin, its time, its axis] in place.  Non-finite:
    q, q̇, τ, U(τ) (a user plant's) or the controller's state ``z``."""
    for arr in (q, v, tau, applied, np.asarray(z, float)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            return NON_FINITE, int(bad[0])
    np.maximum(peak_commanded, np.abs(tau), out=peak_commanded)
    np.maximum(peak_applied, np.abs(applied), out=peak_applied)
    for i in range(x.shape[0]):
        d = min(x[i] + lower[i], upper[i] - x[i])
        if d < margin[0]:
            margin[0], margin[1], margin[2] = d, t, i
    fast = np.flatnonzero(np.abs(v) > max_velocity)
    if fast.size:
        return TOO_FAST, int(fast[0])
    big = np.flatnonzero(np.abs(tau) > max_torque)
    if big.size:
        return TOO_MUCH_TORQUE, int(big[0])
    saturated_steps += np.abs(tau) >= limit
    out = np.flatnonzero((x < -lower) | (x > upper))
    if out.size:
        return OUTSIDE_BOX, int(out[0])
    return FINE, 0


def joint_limit_excess(angles, v, lower, upper, velocity_limit, worst, t):
    """(position joint, velocity joint) furthest beyond its limit at this step, -1 when none;
    ``worst`` = [largest position excess, its joint, angle, time, the same for the velocity]
    updated in place."""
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
        worst[0], worst[1], worst[2], worst[3] = pos_worst, pos_joint, angles[pos_joint], t
    if vel_worst > worst[4]:
        worst[4], worst[5], worst[6], worst[7] = vel_worst, vel_joint, v[vel_joint], t
    return pos_joint, vel_joint
