"""Nominal dynamics and task-space terms at one state: what plant and controller share.

Task space.  The task output is y = p[axes] - origin, where p is the end-effector frame's world
position and ``axes`` a subset of (x, y, z).  For m task axes and n joints the terms are the
dynamically consistent operational-space ones (Khatib):

    Λ   = (J M⁻¹ Jᵀ)⁻¹                       task inertia        (M_x of eq. 5)
    J̄ᵀ  = Λ J M⁻¹                            maps joint torque to task force (J^{+T} of eq. 5)
    μ   = J̄ᵀ C q̇ - Λ J̇ q̇                      task Coriolis force (C_x x2 of eq. 5)
    g_x = J̄ᵀ G                               task gravity        (G_x of eq. 5)

so that Λ ẍ + μ + g_x = J̄ᵀ (τ + D) for τ = Jᵀ F + Nᵀ τ0, with Nᵀ = I - Jᵀ J̄ᵀ.  When J is
square these are exactly eq. (5)'s J^{-T} M J^{-1}, J^{-T}(C - M J^{-1} J̇) J^{-1} ẋ and J^{-T} G.
The UDE also needs Λ̇ ẋ, computed from Ṁ = C + Cᵀ (Pinocchio's C satisfies Property 2):

    Λ̇ ẋ = -Λ (J̇ u + J M⁻¹ (J̇ᵀ p - (C + Cᵀ) u)),   p = Λ ẋ,  u = M⁻¹ Jᵀ p.

Near a singularity (σ_min(J) below a threshold) Λ⁻¹ is damped: the run records that it was.
"""

from __future__ import annotations

import numpy as np

from udetask.jit import njit
from udetask.linalg import mtv, mv, smallest_singular_value, spd_inverse

#: an empty posture array: "no null-space posture term" for the kernels
NO_POSTURE = np.zeros(0)


class TaskTerms:
    """Nominal dynamics and task-space terms at one state, shared by plant and controller.

    Arrays: n = model.nv joints, m task axes.  The simulation reuses one instance for every
    stage (:meth:`Robot.evaluate` with ``out``), so copy what must outlive the stage.

    Attributes: q (nq), v = q̇ (n); M = M0, M_inv, C = C0 (Ṁ - 2C skew), Cv = C0 q̇, g = G0;
    J (m, n) of eq. (4), J_dot, J_dot_v = J̇ q̇; x = y = x1, x_dot = x2 = J q̇;
    task_inertia Λ = M_x, task_inertia_inv = Λ⁻¹, force_map J̄ᵀ = Λ J M⁻¹ (J^{+T} when
    square), task_coriolis μ = C_x x2, task_gravity G_x, lamdot_xdot = Λ̇ ẋ; sigma_min (of J)
    and damped (the damped inverse was used); frame_jacobian (6 x n: linear rows, then the
    angular rows, world-aligned) and rotation of the end-effector frame.
    """

    __slots__ = ("C", "Cv", "J", "J_dot", "J_dot_v", "M", "M_inv", "damped", "force_map",
                 "frame_jacobian", "g", "lamdot_xdot", "q", "rotation", "sigma_min",
                 "task_coriolis", "task_gravity", "task_inertia", "task_inertia_inv", "v", "vec",
                 "x", "x_dot")

    def __init__(self, n: int, m: int) -> None:
        self.q = np.zeros(0)
        self.v = np.zeros(n)
        self.M = np.zeros((n, n))
        self.M_inv = np.zeros((n, n))
        self.C = np.zeros((n, n))
        self.Cv = np.zeros(n)
        self.g = np.zeros(n)
        self.J = np.zeros((m, n))
        self.J_dot = np.zeros((m, n))
        self.x = np.zeros(m)
        self.task_inertia = np.zeros((m, m))
        self.task_inertia_inv = np.zeros((m, m))
        self.force_map = np.zeros((m, n))
        self.vec = np.zeros((5, m))
        self.J_dot_v, self.x_dot, self.task_coriolis, self.task_gravity, self.lamdot_xdot = (
            self.vec[0], self.vec[1], self.vec[2], self.vec[3], self.vec[4])
        self.sigma_min = 0.0
        self.damped = False
        self.frame_jacobian = np.zeros((6, n))   # the end-effector frame's, world-aligned
        self.rotation = np.eye(3)                # its orientation in the world

    @property
    def task_momentum(self) -> np.ndarray:
        """p = Λ ẋ (the UDE's filtered quantity)."""
        return self.task_inertia @ self.x_dot

    def joint_torque(self, task_force: np.ndarray, posture_torque: np.ndarray | None = None
                     ) -> np.ndarray:
        """τ = Jᵀ F + Nᵀ τ0 with Nᵀ = I - Jᵀ J̄ᵀ (Nᵀ τ0 leaves the task acceleration alone)."""
        posture = NO_POSTURE if posture_torque is None else np.asarray(posture_torque, float)
        return joint_torque(self.J, self.force_map, np.asarray(task_force, float), posture)


@njit(cache=True)
def task_terms(M_upper, C_in, g_in, J6, dJ6, position, origin, rows, v, damping_threshold,
               damping, M, M_inv, C, g, J, J_dot, Lam, Lam_inv, force_map, Cv, x, vec):
    """Fill the operational-space terms of :mod:`udetask.robot` in place.

    Inputs: Pinocchio's M (upper triangle), C, G, the frame's 6 x n Jacobian and its time
    variation (LOCAL_WORLD_ALIGNED), its world position, the task origin and rows, and q̇.
    ``vec`` rows receive J̇q̇, ẋ,
    μ = J̄ᵀCq̇ - ΛJ̇q̇, g_x = J̄ᵀG and Λ̇ẋ.  Returns (σ_min(J), damped, ok); ok is False when M
    or J M⁻¹ Jᵀ is not positive definite (a singular J).
    """
    n = M.shape[0]
    m = J.shape[0]
    for i in range(n):
        g[i] = g_in[i]
        for j in range(n):
            C[i, j] = C_in[i, j]
        for j in range(i, n):
            M[i, j] = M_upper[i, j]
            M[j, i] = M_upper[i, j]
    for r in range(m):
        x[r] = position[rows[r]] - origin[r]
        for j in range(n):
            J[r, j] = J6[rows[r], j]
            J_dot[r, j] = dJ6[rows[r], j]
    if not spd_inverse(M, M_inv):
        return 0.0, False, False
    JMinv = np.zeros((m, n))
    for r in range(m):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += J[r, k] * M_inv[k, j]
            JMinv[r, j] = s
    for r in range(m):
        for c in range(r, m):
            s = 0.0
            for k in range(n):
                s += JMinv[r, k] * J[c, k]
            Lam_inv[r, c] = s
            Lam_inv[c, r] = s
    sigma = smallest_singular_value(J)
    damped = sigma < damping_threshold
    if damped:  # variable damping: zero at the threshold, full at σ = 0
        tr = 0.0
        for i in range(m):
            tr += Lam_inv[i, i]
        rho2 = (1.0 - (sigma / damping_threshold) ** 2) * damping * tr
        for i in range(m):
            Lam_inv[i, i] += rho2
    if not spd_inverse(Lam_inv, Lam):
        return sigma, damped, False
    for r in range(m):
        for j in range(n):
            s = 0.0
            for k in range(m):
                s += Lam[r, k] * JMinv[k, j]
            force_map[r, j] = s
    Cv[:] = mv(C, v)
    J_dot_v = mv(J_dot, v)
    x_dot = mv(J, v)
    vec[0] = J_dot_v
    vec[1] = x_dot
    vec[2] = mv(force_map, Cv) - mv(Lam, J_dot_v)
    vec[3] = mv(force_map, g)
    # Λ̇ẋ = -Λ (J̇ u + J M⁻¹ (J̇ᵀ p - (C + Cᵀ) u)), p = Λẋ, u = M⁻¹ Jᵀ p
    p = mv(Lam, x_dot)
    u = mv(M_inv, mtv(J, p))
    inner = mv(J_dot, u) + mv(JMinv, mtv(J_dot, p) - mv(C, u) - mtv(C, u))
    vec[4] = -mv(Lam, inner)
    return sigma, damped, True


@njit(cache=True)
def joint_torque(J, force_map, force, posture):
    """τ = Jᵀ F + Nᵀ τ0, Nᵀ = I - Jᵀ J̄ᵀ (``posture`` of length 0 means no posture term)."""
    tau = mtv(J, force)
    if posture.shape[0] > 0:
        tau += posture - mtv(J, mv(force_map, posture))
    return tau
