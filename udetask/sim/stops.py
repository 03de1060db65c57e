"""The words of a run's stops, and the codes and layouts the engine's step checks use.

The checks themselves are the engine's (``src/engine/closed_loop.hpp``; their numpy oracle is
``tests/oracles/checks.py``).  Divergence codes: 0 fine, 1 non-finite state or torque, 2 a joint
faster than ``max_velocity``, 3 a commanded torque beyond ``max_torque``, 4 the output outside
its box.
"""

from __future__ import annotations

FINE, NON_FINITE, TOO_FAST, TOO_MUCH_TORQUE, OUTSIDE_BOX = range(5)


#: the layout of a run's joint-limit record ``worst`` (the engine's Stats.limit_worst)
(WORST_POSITION_EXCESS, WORST_POSITION_JOINT, WORST_POSITION_VALUE, WORST_POSITION_TIME,
 WORST_VELOCITY_EXCESS, WORST_VELOCITY_JOINT, WORST_VELOCITY_VALUE, WORST_VELOCITY_TIME
 ) = range(8)


# ---------------------------------------------------------------- the words of a stop
# One text per reason.

def divergence_reason(code: int, i: int, value: float, t: float, max_velocity: float,
                      max_torque: float) -> str:
    """The reason of a divergence code (``value``: the joint's speed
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
