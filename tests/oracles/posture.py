"""The null-space posture task in numpy (the old PostureTask.error / acceleration / torque):

    a0 = K_p (q_ref - q) - K_d q̇ + a_limits,   τ0 = M a0 + C q̇ + G,

with the initial orientation held first through J_ω N when ``orientation`` is set.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin


def edges(posture: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """The limit band's inner edges (low, high), or None without limit avoidance."""
    lower, upper = posture.lower, posture.upper
    if posture.limit_gain > 0 and lower is not None and upper is not None \
            and np.isfinite(lower).any():
        span = np.where(np.isfinite(upper - lower), upper - lower, 0.0)
        return lower + posture.limit_band * span, upper - posture.limit_band * span
    return None


def error(posture: Any, angles: np.ndarray) -> np.ndarray:
    """q_ref - q, wrapped to (-π, π] on continuous joints."""
    difference = posture.reference - angles
    continuous = posture.continuous
    if continuous is None or not np.asarray(continuous).any():
        return difference
    wrapped = difference - 2 * np.pi * np.ceil((difference - np.pi) / (2 * np.pi))
    return np.where(continuous, wrapped, difference)


def acceleration(posture: Any, terms: Any) -> np.ndarray:
    """a0 at the state of ``terms``."""
    angles = posture.angles(terms.q)
    a = posture.stiffness * error(posture, angles) - posture.damping * terms.v
    band = edges(posture)
    if band is not None:     # push back from the band next to each position limit
        low, high = band
        a = a + posture.limit_gain * (np.maximum(low - angles, 0.0)
                                      - np.maximum(angles - high, 0.0))
    if posture.orientation is not None:
        hold = posture.orientation
        # the joints accelerate by N a0 (N = I - J̄ J): the orientation task goes through J_ω N
        N = np.eye(terms.v.size) - terms.force_map.T @ terms.J
        JwN = terms.frame_jacobian[3:6] @ N
        err = pin.log3(np.asarray(hold.target) @ terms.rotation.T)      # world frame
        omega = terms.frame_jacobian[3:6] @ terms.v
        gram = JwN @ JwN.T + 1e-6 * np.eye(3)
        pinv = JwN.T @ np.linalg.inv(gram)
        a = pinv @ (hold.stiffness * err - hold.damping * omega) + a - pinv @ (JwN @ a)
    return a


def torque(posture: Any, terms: Any) -> np.ndarray:
    """τ0 = M a0 + C q̇ + G (the nominal model's)."""
    return terms.M @ acceleration(posture, terms) + terms.Cv + terms.g


def posture_torque(controller: Any, terms: Any) -> np.ndarray | None:
    """τ0 of a controller's posture task, None when it has none (or n = m)."""
    posture = controller.setup.posture
    if posture is None or controller.n == controller.m:
        return None
    return torque(posture, terms)
