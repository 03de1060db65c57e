"""The nonlinear state-dependent function (NSDF) of eqs. (7)-(17) and its derivatives.

    ζ_i = K y_i / ((F_i1 + y_i)(F_i2 - y_i))                                  eq. (7)

Written as f(y, a, b) with a = F_i1(t), b = F_i2(t), u = a + y and w = b - y, every partial
derivative the controller needs has a closed form:

    f_y  = K (ab + y²) / (u² w²)                       = μ1, eq. (12)
    f_t  = -K y (ȧ w + ḃ u) / (u² w²)                  = μ2 (see below), eq. (13)
    f_yy = 2K (y u w + (ab + y²)(u - w)) / (u³ w³)
    f_yt = f_ya ȧ + f_yb ḃ,  f_ya = K (b u - 2(ab + y²)) / (u³ w²),
                             f_yb = K (a w - 2(ab + y²)) / (u² w³)
    f_tt = f_aa ȧ² + 2 f_ab ȧ ḃ + f_bb ḃ² + f_a ä + f_b b̈,
           f_aa = 2K y / (u³ w), f_bb = 2K y / (u w³), f_ab = K y / (u² w²),
           f_a = -K y / (u² w), f_b = -K y / (u w²)

**Sign of μ2 (paper defect).**  Eq. (13) prints μ2 = +K y (ȧ b + a ḃ + (ḃ - ȧ) y) / (u² w²),
the opposite sign of ∂ζ/∂t above, so that eq. (10) ζ̇ = μ1 ẏ + μ2 fails whenever the
constraint moves.  :func:`nsdf` returns the true partials; the controller's ``mu2_sign``
option selects ``consistent`` (default) or the printed ``paper`` sign.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from udetask.jit import njit


class NSDFTerms(NamedTuple):
    """ζ and its partial derivatives in y and t, each an array of length m."""

    zeta: np.ndarray
    zeta_y: np.ndarray   # μ1 of eq. (12)
    zeta_t: np.ndarray   # ∂ζ/∂t: -μ2 as printed in eq. (13), see module docstring
    zeta_yy: np.ndarray
    zeta_yt: np.ndarray
    zeta_tt: np.ndarray


def nsdf(K: float, y: np.ndarray, a: np.ndarray, a_dot: np.ndarray, a_ddot: np.ndarray,
         b: np.ndarray, b_dot: np.ndarray, b_ddot: np.ndarray) -> NSDFTerms:
    """ζ = K y / ((a + y)(b - y)) and its partials, for -a < y < b elementwise."""
    return NSDFTerms(*nsdf_arrays(K, y, a, a_dot, a_ddot, b, b_dot, b_ddot))


@njit(cache=True)
def nsdf_arrays(K, y, a, a_dot, a_ddot, b, b_dot, b_ddot):
    """Compiled :func:`nsdf` on arrays: the six arrays in :class:`NSDFTerms` order."""
    m = y.shape[0]
    out = np.empty((6, m))
    for i in range(m):
        out[:, i] = nsdf_scalar(K, y[i], a[i], a_dot[i], a_ddot[i], b[i], b_dot[i], b_ddot[i])
    return out[0], out[1], out[2], out[3], out[4], out[5]


@njit(cache=True)
def nsdf_scalar(K, y, a, a_dot, a_ddot, b, b_dot, b_ddot):
    """ζ, ζ_y (μ1), ζ_t, ζ_yy, ζ_yt, ζ_tt for one axis (module docstring's closed forms)."""
    u = a + y
    w = b - y
    uw = u * w
    uw2 = uw * uw
    P = a * b + y * y
    Ky = K * y
    zeta = Ky / uw
    zeta_y = K * P / uw2
    f_a = -Ky / (u * uw)
    f_b = -Ky / (w * uw)
    zeta_t = f_a * a_dot + f_b * b_dot
    zeta_yy = 2.0 * K * (y * uw + P * (u - w)) / (uw2 * uw)
    f_ya = K * (b * u - 2.0 * P) / (uw2 * u)
    f_yb = K * (a * w - 2.0 * P) / (uw2 * w)
    zeta_yt = f_ya * a_dot + f_yb * b_dot
    f_aa = 2.0 * Ky / (u * u * uw)
    f_bb = 2.0 * Ky / (w * w * uw)
    f_ab = Ky / uw2
    zeta_tt = (f_aa * a_dot * a_dot + 2.0 * f_ab * a_dot * b_dot + f_bb * b_dot * b_dot
               + f_a * a_ddot + f_b * b_ddot)
    return zeta, zeta_y, zeta_t, zeta_yy, zeta_yt, zeta_tt
