"""The paper's controller in your own loop: a plain-Pinocchio RK4 simulation of the arm that
calls ``ctl.step`` every millisecond, against ``udetask run`` at the same control period.

    python examples/own_loop.py [duration_s]

The loop below is what a user writes without udetask's simulation: the true arm of section
4.1 (ΔM0 = -0.1 M0, ΔC0 = -0.2 C0, ΔG0 = -0.1 G0, τ_d = [sin t, sin t], the torque limit U_m
of eq. 2), integrated by classical RK4 at 1 ms with the controller's torque held over each
step.  It prints Table III's four metrics next to those of ``udetask run configs/twolink.yaml
--set control.period=0.001`` (the same instants, hold and states: they agree to 1e-9).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from udetask import controller, simulate

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "twolink.yaml"
PERIOD = 0.001


class ScaledArm:
    """The paper's true arm (section 4.1) in plain Pinocchio: M = s_M M0, C = s_C C0,
    G = s_G G0, q̈ = M⁻¹ (U(τ) + τ_d(t) - C q̇ - G).  The state is the joint angles (the
    arm's joints are continuous: Pinocchio stores each as (cos, sin), :meth:`configuration`)."""

    def __init__(self, model: pin.Model, scales: tuple[float, float, float],
                 torque_limit: np.ndarray, disturbance) -> None:
        self.model, self.data = model, model.createData()
        self.s_inertia, self.s_coriolis, self.s_gravity = scales
        self.limit = torque_limit
        self.disturbance = disturbance          # t -> τ_d (n,)
        self.neutral = pin.neutral(model)

    def configuration(self, angles: np.ndarray) -> np.ndarray:
        """Pinocchio's configuration vector of the joint angles."""
        return pin.integrate(self.model, self.neutral, angles)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, t: float
                     ) -> np.ndarray:
        q = self.configuration(q)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T          # crba fills the upper triangle
        C = pin.computeCoriolisMatrix(self.model, self.data, q, v)
        G = pin.computeGeneralizedGravity(self.model, self.data, q)
        applied = np.clip(tau, -self.limit, self.limit)                     # U(τ), eq. (2)
        rhs = applied + self.disturbance(t) - self.s_coriolis * (C @ v) - self.s_gravity * G
        return np.linalg.solve(self.s_inertia * M, rhs)


def own_loop(ctl: controller.SampledController, arm: ScaledArm, frame: int, axes, origin,
             q0: np.ndarray, v0: np.ndarray, duration: float, dt: float, log_every: int,
             reference) -> dict[str, np.ndarray]:
    """RK4 at ``dt`` with the torque of ``ctl.step`` held over each control period; the
    task output y and y_d(t) logged every ``log_every`` steps."""
    steps = int(round(duration / dt))
    per_instant = int(round(ctl.period / dt))
    q, v = q0.copy(), v0.copy()
    data = arm.model.createData()
    ctl.reset(0.0, q, v)
    times, ys, yds = [], [], []
    tau = np.zeros(q.size)
    for k in range(steps + 1):
        t = k * dt
        if k % per_instant == 0:
            tau = ctl.step(t, q, v)                 # one control instant: hold τ
        if k % log_every == 0:
            pin.framesForwardKinematics(arm.model, data, arm.configuration(q))
            times.append(t)
            ys.append(data.oMf[frame].translation[axes] - origin)
            yds.append(reference(t))
        if k == steps:
            break
        def f(s, x, w, tau=tau):            # the plant under the held torque
            return w, arm.acceleration(x, w, tau, s)
        k1 = f(t, q, v)
        k2 = f(t + 0.5 * dt, q + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1])
        k3 = f(t + 0.5 * dt, q + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1])
        k4 = f(t + dt, q + dt * k3[0], v + dt * k3[1])
        q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return {"t": np.array(times), "y": np.array(ys), "yd": np.array(yds)}


def table3(log: dict[str, np.ndarray], after: float) -> tuple[np.ndarray, np.ndarray]:
    """Table III's RMS (every logged sample) and MAX (t > ``after``) of e3 = y - y_d; MAX is
    NaN for a run that ends before ``after``, as udetask's metrics say."""
    e = log["y"] - log["yd"]
    late = e[log["t"] > after]
    mx = np.max(np.abs(late), axis=0) if len(late) else np.full(e.shape[1], np.nan)
    return np.sqrt(np.mean(e**2, axis=0)), mx


def paper_case(duration: float) -> tuple[tuple[np.ndarray, np.ndarray], object]:
    """(own loop's RMS, MAX) and udetask's result for the paper's case over ``duration``."""
    overrides = [f"control.period={PERIOD}", f"simulation.duration={duration}"]
    ctl = controller.load(CONFIG, overrides)
    model = pin.buildModelFromUrdf(str(ROOT / "robots" / "twolink.urdf"))
    arm = ScaledArm(model, (0.9, 0.8, 0.9), np.array([15.0, 5.0]),
                    lambda t: np.array([np.sin(t), np.sin(t)]))
    q0, v0 = ctl.initial_measurement()     # the config's start (its IK of initial.position)

    def desired(t: float) -> np.ndarray:
        return np.array([0.2 * np.sin(np.pi * t), 0.2 * np.cos(np.pi * t)])

    log = own_loop(ctl, arm, model.getFrameId("tip"), [0, 2], np.zeros(2), q0, v0, duration,
                   dt=0.001, log_every=10, reference=desired)
    return table3(log, 2.0), simulate(CONFIG, overrides)


def main(duration: float = 20.0) -> float:
    (rms, mx), result = paper_case(duration)
    metrics = result.metrics()
    print(f"{'':22s}{'RMS e31':>12s}{'RMS e32':>12s}{'MAX e31':>12s}{'MAX e32':>12s}")
    print(f"{'own loop + ctl.step':22s}" + "".join(f"{x:12.4e}" for x in (*rms, *mx)))
    print(f"{'udetask run':22s}" + "".join(f"{x:12.4e}" for x in (*metrics.rms_error,
                                                                 *metrics.max_error)))
    same_nan = np.isnan(mx) & np.isnan(np.asarray(metrics.max_error, float))
    gap = max(np.max(np.abs(rms - metrics.rms_error)),
              np.max(np.where(same_nan, 0.0, np.abs(mx - metrics.max_error))))
    print(f"largest difference: {gap:.2e} m (status of udetask's run: {metrics.status})")
    return float(gap)


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 20.0)
