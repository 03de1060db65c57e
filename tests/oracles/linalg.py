"""Small-matrix linear algebra, as the engine's predecessors did it (no LAPACK call)."""

from __future__ import annotations

import numpy as np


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
    return float(np.sqrt(max(lam, 0.0)))


def spd_inverse(A: np.ndarray, out: np.ndarray) -> bool:
    """out = A⁻¹ for a small symmetric positive definite A, by Cholesky.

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
