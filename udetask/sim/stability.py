"""Is the step size stable for this closed loop?  Checked before a run.

The closed loop x' = f(t, x), x = (q, q̇, z) and the actuators' torque τ_a when the plant has
actuator dynamics, is linearised at the start by central finite
differences (q perturbed on its manifold through ``pin.integrate``); the eigenvalues λ of that
Jacobian are its modes.  Classical RK4 is stable for a mode when |R(h λ)| <= 1 with
R(w) = 1 + w + w²/2 + w³/6 + w⁴/24; on the negative real axis that means h |λ| <= 2.785.
For every decaying mode the largest stable step along its ray is found by bisection; the run's
``simulation.dt`` must not exceed the smallest of them.  (Growing modes are the plant's or the
controller's own instability, not the integrator's: they are left to the run's monitors.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from udetask.controllers.base import Controller
from udetask.plant.base import Plant
from udetask.references import Reference
from udetask.robot.model import Robot


@dataclass(frozen=True)
class FastestMode:
    """The closed-loop mode that limits the step, and the largest stable step."""

    eigenvalue: complex
    max_stable_dt: float
    dominant_state: str            # which state the mode mostly moves


def rk4_amplification(w: complex | np.ndarray) -> complex | np.ndarray:
    """|R(w)| of classical RK4."""
    return np.abs(1 + w + w**2 / 2 + w**3 / 6 + w**4 / 24)


def max_stable_step(lam: complex) -> float:
    """The largest h with |R(h λ)| <= 1 along the ray of a decaying mode λ (Re λ < 0)."""
    return float(max_stable_steps(np.array([lam], complex))[0])


def max_stable_steps(lam: np.ndarray) -> np.ndarray:
    """:func:`max_stable_step` of every decaying mode in ``lam`` at once: the same bisection
    (from [0, 3/|λ|], 60 halvings), each mode its own interval."""
    lam = np.asarray(lam, complex)
    lo, hi = np.zeros(lam.shape), 3.0 / np.abs(lam)
    whole = rk4_amplification(hi * lam) <= 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        stable = rk4_amplification(mid * lam) <= 1.0
        lo = np.where(stable, mid, lo)
        hi = np.where(stable, hi, mid)
    return np.where(whole, hi, lo)


#: the closed loop's (z0, τ_a0, (q, q̇, z, τ_a, reference row, τ_d) -> (q̈, ż, τ̇_a)) from
#: the engine (τ_a empty without actuator dynamics)
Derivative = tuple[np.ndarray, np.ndarray, Callable[..., tuple[np.ndarray, ...]]]


def closed_loop_jacobian(robot: Robot, plant: Plant, controller: Controller,
                         reference: Reference, q0: np.ndarray, v0: np.ndarray,
                         derivative: Derivative, t: float = 0.0
                         ) -> tuple[np.ndarray, list[str]]:
    """∂f/∂x at (q0, v0, z0[, τ_a0]) by central differences, x = (joint angles, q̇, z) and,
    with actuator dynamics (``plant.actuator``), the actuators' torque τ_a, which the
    integrator carries too (so the ODE checked is the one integrated); also the names of the
    state coordinates.  ``derivative``: the compiled closed loop's
    (:func:`udetask.sim.compiled.derivative_function`), so the ODE linearised is the run's."""
    n = robot.n
    row = reference.table(np.array([t])).values[0]
    tau_d = plant.disturbance_table(np.array([t]))[0]
    z0, p0, compiled = derivative

    def rates(q: np.ndarray, v: np.ndarray, z: np.ndarray, p: np.ndarray
              ) -> tuple[np.ndarray, ...]:
        return compiled(q, v, z, p, row, tau_d)
    nz = z0.size
    size = 2 * n + nz + p0.size

    def f(x: np.ndarray) -> np.ndarray:
        q = pin.integrate(robot.model, q0, x[:n])
        v = x[n: 2 * n]
        a, zdot, rate = rates(q, v, x[2 * n: 2 * n + nz], x[2 * n + nz:])
        # d(angles)/dt = q̇ for the fixed-base joints (commutative groups)
        return np.concatenate([v, a, zdot, rate])

    x0 = np.concatenate([np.zeros(n), v0, z0, p0])
    scale = np.maximum(1.0, np.abs(x0))
    J = np.empty((size, size))
    for k in range(size):
        h = 1e-6 * scale[k]
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        J[:, k] = (f(xp) - f(xm)) / (2 * h)
    joints = list(robot.model.names[1:])
    names = [f"angle of {j}" for j in joints] + [f"velocity of {j}" for j in joints]
    layout = controller.state_layout
    for block in layout.names:
        names += [f"controller state {block}[{i}]" for i in range(layout.widths[block])]
    names += [f"actuator torque of {j}" for j in joints][: p0.size]
    return J, names


def fastest_mode(robot: Robot, plant: Plant, controller: Controller, reference: Reference,
                 q0: np.ndarray, v0: np.ndarray, derivative: Derivative
                 ) -> FastestMode | None:
    """The decaying mode with the smallest stable RK4 step at the start (None if none)."""
    J, names = closed_loop_jacobian(robot, plant, controller, reference, q0, v0,
                                    derivative=derivative)
    if not np.all(np.isfinite(J)):
        return None
    values, vectors = np.linalg.eig(J)
    decaying = np.flatnonzero(values.real < -1e-9 * np.maximum(1.0, np.abs(values)))
    if decaying.size == 0:
        return None
    steps = max_stable_steps(values[decaying])
    k = int(np.argmin(steps))                      # the first of the smallest, in eig's order
    mode = decaying[k]
    return FastestMode(complex(values[mode]), float(steps[k]),
                       names[int(np.argmax(np.abs(vectors[:, mode])))])
