"""The measurement channel of sampled-data control (the config's ``control`` section).

The controller runs every ``period`` plant steps on the state measured ``delay`` steps before
(the initial state until that much time has passed), with Gaussian noise on the joint angles
(added in the tangent space: ``pin.integrate``) and on q̇, then rounded to the encoder
resolution.  The noise is drawn from ``SeedSequence([seed, NOISE_STREAM])``, so it is the same
for the same config and seed, and independent of the plant's own draws.  The loop holds the
controller's torque between instants (zero-order hold) and advances its states by forward
Euler at the control rate (the engine's sampled-data mode, src/engine/closed_loop.hpp).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pinocchio as pin

from udetask.robot.model import Robot
from udetask.settings import ControlSettings

#: the random stream of the measurement noise (the plant's own draws use others)
NOISE_STREAM = 0x6E6F6973


class Measurement:
    """What the sampled controller sees of the arm (module docstring)."""

    def __init__(self, settings: ControlSettings, dt: float, robot: Robot, seed: int) -> None:
        self.period, self.delay = settings.steps(dt)
        self.robot = robot
        self.noise_q, self.noise_dq = settings.noise.q, settings.noise.dq
        self.resolution = settings.quantization
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), NOISE_STREAM]))
        self._history: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.delay + 1)

    def push(self, q: np.ndarray, v: np.ndarray) -> None:
        """Record the true state of the current plant step."""
        self._history.append((q.copy(), v.copy()))

    def is_instant(self, k: int) -> bool:
        """True when the controller runs at plant step ``k``."""
        return k % self.period == 0

    def delayed(self) -> tuple[np.ndarray, np.ndarray]:
        """The true state ``delay`` steps before the latest push (the first one before)."""
        return self._history[0]

    def noise_rows(self, count: int) -> np.ndarray:
        """The noise of the next ``count`` control instants, one row of 2n numbers each (on
        q, then on q̇; zeros where there is none), drawn in the order :meth:`measure` draws
        them, for the compiled loop."""
        n = self.robot.n
        rows = np.zeros((max(count, 1), 2 * n))
        for i in range(count):
            if self.noise_q > 0:
                rows[i, :n] = self.rng.normal(0.0, self.noise_q, n)
            if self.noise_dq > 0:
                rows[i, n:] = self.rng.normal(0.0, self.noise_dq, n)
        return rows

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """The measurement at this instant: delayed, noisy, quantised."""
        q, v = self.delayed()
        n = self.robot.n
        if self.noise_q > 0:
            q = pin.integrate(self.robot.model, q, self.rng.normal(0.0, self.noise_q, n))
        if self.noise_dq > 0:
            v = v + self.rng.normal(0.0, self.noise_dq, n)
        if self.resolution is not None:
            angles = self.robot.joint_angles(q)
            q = self.robot.configuration(np.round(angles / self.resolution) * self.resolution)
        return q, v
