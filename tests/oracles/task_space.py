"""The task-space terms at one state (the numpy of the old ``Robot.evaluate`` and its
``task_terms`` kernel).

For m task axes and n joints (Khatib's operational-space terms):

    Λ = (J M⁻¹ Jᵀ)⁻¹,  J̄ᵀ = Λ J M⁻¹,  μ = J̄ᵀ C q̇ - Λ J̇ q̇,  g_x = J̄ᵀ G,
    Λ̇ ẋ = -Λ (J̇ u + J M⁻¹ (J̇ᵀ p - (C + Cᵀ) u)),   p = Λ ẋ,  u = M⁻¹ Jᵀ p,

with Λ⁻¹ damped when σ_min(J) is below ``robot.damping_threshold``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from udetask.robot.task_space import TaskTerms

from .linalg import smallest_singular_value, spd_inverse

_DATA: dict[int, tuple[Any, Any]] = {}


def data_of(model: Any) -> Any:
    """A Pinocchio data of ``model`` kept for the oracles (never the product's)."""
    kept = _DATA.get(id(model))
    if kept is None or kept[0] is not model:
        kept = (model, model.createData())
        _DATA[id(model)] = kept
    return kept[1]


def _put(terms: TaskTerms, name: str, value: Any) -> None:
    """Write ``value`` into ``terms.name`` in place when it is an array of that shape (as the
    old kernel filled its buffers), else bind it."""
    current = getattr(terms, name, None)
    value = np.asarray(value, dtype=float)
    if (isinstance(current, np.ndarray) and current.shape == value.shape
            and current.flags.writeable):
        current[...] = value
    else:
        setattr(terms, name, value.copy())


def terms_arrays(M_upper: np.ndarray, C_in: np.ndarray, g_in: np.ndarray, J6: np.ndarray,
                 dJ6: np.ndarray, position: np.ndarray, origin: np.ndarray, rows: np.ndarray,
                 v: np.ndarray, damping_threshold: float, damping: float
                 ) -> tuple[dict[str, Any], bool]:
    """The old ``task_terms`` kernel: (the terms by TaskTerms attribute name, ok); ok is False
    when M or J M⁻¹ Jᵀ is not positive definite."""
    n = M_upper.shape[0]
    m = rows.shape[0]
    M = np.triu(M_upper) + np.triu(M_upper, 1).T
    C = np.array(C_in, dtype=float)
    g = np.array(g_in, dtype=float)
    x = np.asarray(position)[rows] - origin
    J = np.array(J6[rows], dtype=float)
    J_dot = np.array(dJ6[rows], dtype=float)
    out: dict[str, Any] = {"M": M, "C": C, "g": g, "x": x, "J": J, "J_dot": J_dot,
                           "sigma_min": 0.0, "damped": False}
    M_inv = np.zeros((n, n))
    if not spd_inverse(M, M_inv):
        return out, False
    out["M_inv"] = M_inv
    JMinv = J @ M_inv
    full = JMinv @ J.T
    Lam_inv = np.triu(full) + np.triu(full, 1).T     # the upper triangle, mirrored
    sigma = smallest_singular_value(J)
    damped = bool(sigma < damping_threshold)
    if damped:  # variable damping: zero at the threshold, full at σ = 0
        rho2 = (1.0 - (sigma / damping_threshold) ** 2) * damping * float(np.trace(Lam_inv))
        Lam_inv[np.diag_indices(m)] += rho2
    out.update(sigma_min=sigma, damped=damped, task_inertia_inv=Lam_inv)
    Lam = np.zeros((m, m))
    if not spd_inverse(Lam_inv, Lam):
        return out, False
    force_map = Lam @ JMinv
    Cv = C @ v
    J_dot_v = J_dot @ v
    x_dot = J @ v
    p = Lam @ x_dot
    u = M_inv @ (J.T @ p)
    inner = J_dot @ u + JMinv @ (J_dot.T @ p - C @ u - C.T @ u)
    out.update(task_inertia=Lam, force_map=force_map, Cv=Cv, J_dot_v=J_dot_v, x_dot=x_dot,
               task_coriolis=force_map @ Cv - Lam @ J_dot_v, task_gravity=force_map @ g,
               lamdot_xdot=-(Lam @ inner))
    return out, True


def evaluate(robot: Any, q: np.ndarray, v: np.ndarray, out: TaskTerms | None = None
             ) -> TaskTerms:
    """All nominal and task-space terms at (q, q̇) of ``robot`` (its model, frame_id, axes,
    origin, damping_threshold, damping), written into ``out`` (or a new TaskTerms).

    Raises numpy's LinAlgError when M or the task-space inertia is not positive definite."""
    model = robot.model
    data = data_of(model)
    n, m = model.nv, len(robot.axes)
    terms = out if out is not None else TaskTerms(n, m)
    pin.computeAllTerms(model, data, q, v)           # data.M (upper), data.g, joint J, J̇
    pin.computeCoriolisMatrix(model, data, q, v)     # data.C
    pin.updateFramePlacements(model, data)
    J6 = np.asarray(pin.getFrameJacobian(model, data, robot.frame_id,
                                         pin.LOCAL_WORLD_ALIGNED)).reshape(6, n)
    dJ6 = np.asarray(pin.getFrameJacobianTimeVariation(model, data, robot.frame_id,
                                                       pin.LOCAL_WORLD_ALIGNED)).reshape(6, n)
    placement = data.oMf[robot.frame_id]
    values, ok = terms_arrays(np.asarray(data.M).reshape(n, n), np.asarray(data.C).reshape(n, n),
                              np.asarray(data.g).reshape(n), J6, dJ6,
                              np.asarray(placement.translation), np.asarray(robot.origin, float),
                              np.asarray(robot.axes, dtype=np.int64), np.asarray(v, float),
                              float(robot.damping_threshold), float(robot.damping))
    terms.sigma_min, terms.damped = values.pop("sigma_min"), values.pop("damped")
    if not ok:
        raise np.linalg.LinAlgError("the task-space inertia J M⁻¹ Jᵀ is not positive "
                                    "definite (singular Jacobian)")
    for name, value in values.items():
        _put(terms, name, value)
    terms.frame_jacobian = J6.copy()
    terms.rotation = np.array(placement.rotation, dtype=float)
    terms.q = q
    terms.v = v
    return terms


#: every TaskTerms attribute evaluate() fills (what the tests compare)
FIELDS = ("q", "v", "M", "M_inv", "C", "Cv", "g", "J", "J_dot", "J_dot_v", "x", "x_dot",
          "task_inertia", "task_inertia_inv", "force_map", "task_coriolis", "task_gravity",
          "lamdot_xdot", "sigma_min", "damped", "frame_jacobian", "rotation")
