"""Compiled small-matrix kernels of the hot path (one RK4 stage), with numba.

Pinocchio's calls cost about a microsecond each; a plain numpy transcription of the task-space
terms and of a controller costs a hundred times more, almost all of it per-operation overhead
on 2-7 element arrays.  The kernels below are the same maths written once, in array style,
and compiled by numba (``cache=True``: compiled once per machine, then loaded).  Setting
``NUMBA_DISABLE_JIT=1`` runs the identical source as plain Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def smallest_singular_value(J: np.ndarray) -> float:
    """σ_min(J) for an m x n matrix with m <= 3, from the eigenvalues of J Jᵀ in closed form."""
    A = J @ J.T
    m = A.shape[0]
    if m == 1:
        lam = A[0, 0]
    elif m == 2:
        half_tr = 0.5 * (A[0, 0] + A[1, 1])
        d = 0.5 * (A[0, 0] - A[1, 1])
        lam = half_tr - np.sqrt(d * d + A[0, 1] * A[0, 1])
    else:  # symmetric 3x3: trigonometric solution of the characteristic polynomial
        p1 = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
        q = (A[0, 0] + A[1, 1] + A[2, 2]) / 3.0
        if p1 < 1e-300:
            lam = min(A[0, 0], min(A[1, 1], A[2, 2]))
        else:
            p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2.0 * p1
            p = np.sqrt(p2 / 6.0)
            B = (A - q * np.eye(3)) / p
            r = 0.5 * np.linalg.det(B)
            r = min(1.0, max(-1.0, r))
            phi = np.arccos(r) / 3.0
            lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return np.sqrt(max(lam, 0.0))


@njit(cache=True)
def spd_inverse(A, out):
    """out = A⁻¹ for a small symmetric positive definite A, by Cholesky (no LAPACK call).

    Returns False (and leaves ``out`` undefined) when A is not numerically positive definite.
    """
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    # inverse of L (lower), then A⁻¹ = L⁻ᵀ L⁻¹
    Li = np.zeros((n, n))
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(j, n):
                s += Li[k, i] * Li[k, j]
            out[i, j] = s
            out[j, i] = s
    return True


@njit(cache=True)
def mv(A, x):
    """A x with explicit loops (small sizes: faster than a BLAS call)."""
    r, c = A.shape
    out = np.zeros(r)
    for i in range(r):
        s = 0.0
        for j in range(c):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit(cache=True)
def mtv(A, x):
    """Aᵀ x with explicit loops."""
    r, c = A.shape
    out = np.zeros(c)
    for i in range(r):
        xi = x[i]
        for j in range(c):
            out[j] += A[i, j] * xi
    return out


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
def step_status(q, v, tau, x, lower, upper, max_velocity, max_torque):
    """Per-step checks in one pass: 0 fine, 1 non-finite, 2 speed, 3 torque, 4 outside box
    (then the second value is the first axis outside)."""
    for i in range(q.shape[0]):
        if not np.isfinite(q[i]):
            return 1, i
    for i in range(v.shape[0]):
        if not np.isfinite(v[i]):
            return 1, i
        if abs(v[i]) > max_velocity:
            return 2, i
    for i in range(tau.shape[0]):
        if not np.isfinite(tau[i]):
            return 1, i
        if abs(tau[i]) > max_torque:
            return 3, i
    for i in range(x.shape[0]):
        if x[i] < -lower[i] or x[i] > upper[i]:
            return 4, i
    return 0, 0


@njit(cache=True)
def joint_torque(J, force_map, force, posture):
    """τ = Jᵀ F + Nᵀ τ0, Nᵀ = I - Jᵀ J̄ᵀ (``posture`` of length 0 means no posture term)."""
    tau = mtv(J, force)
    if posture.shape[0] > 0:
        tau += posture - mtv(J, mv(force_map, posture))
    return tau


@njit(cache=True)
def saturate(tau, limit):
    """U(τ) of eq. (2)."""
    return np.minimum(np.maximum(tau, -limit), limit)


@njit(cache=True)
def scaled_plant(M_inv, Cv, g, tau, limit, tau_d, s_inertia, s_coriolis, s_gravity):
    """(q̈, U(τ)) with q̈ = (s_M M0)⁻¹ (U(τ) + τ_d - s_C C0 q̇ - s_G G0) (section 4.1)."""
    applied = saturate(tau, limit)
    return mv(M_inv, applied + tau_d - s_coriolis * Cv - s_gravity * g) / s_inertia, applied


@njit(cache=True)
def axpy(x, a, y):
    """x + a y (one RK4 stage state)."""
    return x + a * y


@njit(cache=True)
def rk4_sum(x, k1, k2, k3, k4, h6):
    """x + h/6 (k1 + 2 k2 + 2 k3 + k4)."""
    return x + h6 * (k1 + 2.0 * (k2 + k3) + k4)


@njit(cache=True)
def rk4_increment(k1, k2, k3, k4, h6):
    """h/6 (k1 + 2 k2 + 2 k3 + k4) (the tangent step of the configuration)."""
    return h6 * (k1 + 2.0 * (k2 + k3) + k4)
