"""The checks made once per step, and the exact peaks taken at every step.

Codes of :func:`step_checks`: 0 fine, 1 non-finite state or torque, 2 a joint faster than
``max_velocity``, 3 a commanded torque beyond ``max_torque``, 4 the output outside its box
(the second value is the joint or axis).
"""

from __future__ import annotations

import numpy as np

from udetask.jit import njit

FINE, NON_FINITE, TOO_FAST, TOO_MUCH_TORQUE, OUTSIDE_BOX = range(5)


@njit(cache=True)
def step_checks(q, v, tau, applied, x, lower, upper, max_velocity, max_torque, limit,
                peak_commanded, peak_applied, saturated_steps, margin, t):
    """Per-step checks in one pass (module docstring), and the running figures taken at every
    step, updated in place: the peaks of |τ| and |U(τ)| (before a divergence stop too, so the
    stop row's torque is in them), the count of steps with |τ_i| >= U_m,i (for steps that
    are not a divergence stop) and ``margin`` = [smallest margin to the box over the steps,
    its time, its axis] (the margin of axis i: min(y_i + F_i1, F_i2 - y_i))."""
    for i in range(q.shape[0]):
        if not np.isfinite(q[i]):
            return NON_FINITE, i
    for i in range(v.shape[0]):
        if not np.isfinite(v[i]):
            return NON_FINITE, i
    for i in range(tau.shape[0]):
        if not np.isfinite(tau[i]):
            return NON_FINITE, i
    for i in range(tau.shape[0]):
        a = abs(tau[i])
        if a > peak_commanded[i]:
            peak_commanded[i] = a
        b = abs(applied[i])
        if b > peak_applied[i]:
            peak_applied[i] = b
    for i in range(x.shape[0]):
        d = min(x[i] + lower[i], upper[i] - x[i])
        if d < margin[0]:
            margin[0], margin[1], margin[2] = d, t, i
    for i in range(v.shape[0]):
        if abs(v[i]) > max_velocity:
            return TOO_FAST, i
    for i in range(tau.shape[0]):
        if abs(tau[i]) > max_torque:
            return TOO_MUCH_TORQUE, i
    for i in range(tau.shape[0]):
        if abs(tau[i]) >= limit[i]:
            saturated_steps[i] += 1
    for i in range(x.shape[0]):
        if x[i] < -lower[i] or x[i] > upper[i]:
            return OUTSIDE_BOX, i
    return FINE, 0


#: the layout of the joint-limit record ``worst`` of :func:`joint_limit_excess`
(WORST_POSITION_EXCESS, WORST_POSITION_JOINT, WORST_POSITION_VALUE, WORST_POSITION_TIME,
 WORST_VELOCITY_EXCESS, WORST_VELOCITY_JOINT, WORST_VELOCITY_VALUE, WORST_VELOCITY_TIME
 ) = range(8)


@njit(cache=True)
def joint_limit_excess(angles, v, lower, upper, velocity_limit, worst, t):
    """How far the joints are beyond their URDF limits at one step (time ``t``).

    Returns (position joint, velocity joint): the index of the joint furthest beyond its
    position (velocity) limit, -1 when none is.  ``worst`` (8 numbers, the WORST_* layout) =
    [largest position excess, its joint, its angle, its time, the same for the velocity]
    over the run, updated in place.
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
        worst[0], worst[1], worst[2], worst[3] = pos_worst, pos_joint, angles[pos_joint], t
    if vel_worst > worst[4]:
        worst[4], worst[5], worst[6], worst[7] = vel_worst, vel_joint, v[vel_joint], t
    return pos_joint, vel_joint


# ---------------------------------------------------------------- the words of a stop
# One text per reason, shared by the Python loop and the compiled one, so both say the same.

def divergence_reason(code: int, i: int, value: float, t: float, max_velocity: float,
                      max_torque: float) -> str:
    """The reason of a divergence code of :func:`step_checks` (``value``: the joint's speed
    or commanded torque)."""
    if code == NON_FINITE:
        return f"non-finite state or torque at t={t:.4g}"
    if code == TOO_FAST:
        return (f"joint {i + 1} speed {abs(value):.3g} rad/s exceeds "
                f"simulation.max_velocity={max_velocity:g} at t={t:.4g}")
    return (f"commanded torque {abs(value):.3g} N m on joint {i + 1} exceeds "
            f"simulation.max_torque={max_torque:g} at t={t:.4g}")


def joint_limit_message(joint: str, position: bool, value: float, lower: float, upper: float,
                        velocity_limit: float, t: float, unit: str = "rad") -> str:
    """A joint beyond its URDF position (``value`` its angle) or velocity limit; ``unit``:
    "rad" (revolute) or "m" (prismatic)."""
    what = "position" if position else "velocity"
    detail = (f"q = {value:.4g} {unit}, limits [{lower:.4g}, {upper:.4g}]" if position
              else f"|q̇| = {abs(value):.4g} {unit}/s, limit {velocity_limit:.4g}")
    return f"joint {joint!r} left its URDF {what} limit at t={t:.4g} ({detail})"


def joint_limit_summary(joint: str, position: bool, value: float, lower: float, upper: float,
                        velocity_limit: float, t: float, time_beyond: float,
                        unit: str = "rad") -> str:
    """The worst excess of a run beyond a URDF position or velocity limit, and how long the
    run spent beyond that kind of limit (any joint)."""
    what = "position" if position else "velocity"
    if position:
        limit = upper if value > upper else lower
        detail = f"q = {value:.4g} {unit} against the limit {limit:.4g} {unit}"
    else:
        detail = (f"|q̇| = {abs(value):.4g} {unit}/s against {velocity_limit:.4g} {unit}/s "
                  f"({abs(value) / velocity_limit:.3g}x)")
    return (f"joint {joint!r} beyond its URDF {what} limit, worst at t={t:.4g} ({detail}); "
            f"{time_beyond:.4g} s beyond a {what} limit in all")


JOINT_LIMIT_HINT = "; see joint_limit_violations in metrics.json"


def singular_reason(sigma: float, threshold: float, t: float) -> str:
    """J lost rank."""
    return (f"Jacobian singular (smallest singular value {sigma:.2e} < {threshold:g}) at "
            f"t={t:.4g}")


def outside_box_message(axis: int, name: str, y: float, low: float, high: float,
                        t: float) -> str:
    """The output left its constraint box (``low`` = -F_i1, ``high`` = F_i2)."""
    return f"output y_{axis + 1} ({name}) = {y:.5g} left [{low:.5g}, {high:.5g}] at t={t:.4g}"


def damped_warning(t: float, sigma: float, threshold: float) -> str:
    """The damped task-space inverse was needed."""
    return (f"near a singularity at t={t:.4g} (sigma_min(J) = {sigma:.2e} < "
            f"robot.damping_threshold = {threshold:g}): the damped task-space inverse was used")


def inaccurate_reason(t: float, error: float, joint: str, tolerance: float) -> str:
    """The accuracy monitor's estimate exceeded the tolerance."""
    return (f"the RK4 step from t={t:.4g} has a local error of {error:.3g} rad (joint "
            f"{joint!r}), beyond simulation.accuracy_tolerance={tolerance:g}; use a smaller "
            "simulation.dt")


def singular_matrix_reason(t: float, detail: str) -> str:
    """M or the task-space inertia is not positive definite."""
    return f"singular matrix at t={t:.4g} ({detail})"


def interrupted_reason(t: float) -> str:
    """Ctrl-C or SIGTERM."""
    return f"interrupted by the user at t={t:.4g}"
