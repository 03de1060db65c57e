"""The engine's NSDF (eqs. 7-17), ``udetask._engine.nsdf``: every partial against finite
differences, and the μ2 sign defect."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from udetask.engine import core

K = 0.01


class NSDFTerms(NamedTuple):
    """ζ and its partials in y and t, each an array of length m."""

    zeta: np.ndarray
    zeta_y: np.ndarray   # μ1 of eq. (12)
    zeta_t: np.ndarray   # ∂ζ/∂t: -μ2 as printed in eq. (13)
    zeta_yy: np.ndarray
    zeta_yt: np.ndarray
    zeta_tt: np.ndarray


def nsdf(K, y, a, a_dot, a_ddot, b, b_dot, b_ddot) -> NSDFTerms:
    """The engine's scalar NSDF, axis by axis over arrays."""
    scalar = core().nsdf
    rows = [scalar(K, *map(float, args))
            for args in zip(y, a, a_dot, a_ddot, b, b_dot, b_ddot)]
    return NSDFTerms(*(np.array(col) for col in zip(*rows)))


def _funcs():
    a = lambda t: 0.21 - 0.03 * np.sin(np.pi * t)                       # noqa: E731
    b = lambda t: 0.21 + 0.03 * np.cos(np.pi * t)                       # noqa: E731
    return a, b


def _zeta(y, t):
    a, b = _funcs()
    return K * y / ((a(t) + y) * (b(t) - y))


def _terms(y, t, h=1e-5):
    a, b = _funcs()
    d = lambda f, t: (f(t + h) - f(t - h)) / (2 * h)                    # noqa: E731
    dd = lambda f, t: (f(t + h) - 2 * f(t) + f(t - h)) / h**2            # noqa: E731
    arr = lambda v: np.array([v])                                        # noqa: E731
    return nsdf(K, arr(y), arr(a(t)), arr(d(a, t)), arr(dd(a, t)), arr(b(t)), arr(d(b, t)),
                arr(dd(b, t)))


def test_partials_match_finite_differences():
    h = 1e-5
    for y, t in [(0.1, 0.3), (-0.15, 1.7), (0.2, 2.2), (0.0, 0.9)]:
        n = _terms(y, t)
        assert np.isclose(n.zeta[0], _zeta(y, t))
        fy = (_zeta(y + h, t) - _zeta(y - h, t)) / (2 * h)
        ft = (_zeta(y, t + h) - _zeta(y, t - h)) / (2 * h)
        fyy = (_zeta(y + h, t) - 2 * _zeta(y, t) + _zeta(y - h, t)) / h**2
        ftt = (_zeta(y, t + h) - 2 * _zeta(y, t) + _zeta(y, t - h)) / h**2
        fyt = (_zeta(y + h, t + h) - _zeta(y + h, t - h) - _zeta(y - h, t + h)
               + _zeta(y - h, t - h)) / (4 * h * h)
        np.testing.assert_allclose(n.zeta_y, fy, rtol=1e-6)        # μ1, eq. (12)
        np.testing.assert_allclose(n.zeta_t, ft, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(n.zeta_yy, fyy, rtol=1e-4, atol=1e-8)
        np.testing.assert_allclose(n.zeta_yt, fyt, rtol=1e-4, atol=1e-8)
        np.testing.assert_allclose(n.zeta_tt, ftt, rtol=1e-3, atol=1e-8)


def test_eq10_holds_with_the_consistent_sign_only():
    """ζ̇ = μ1 ẏ + μ2 (eq. 10) along y(t) = 0.1 sin t: true for μ2 = ∂ζ/∂t, false as printed."""
    a, b = _funcs()
    h = 1e-6
    for t in (0.2, 0.8, 1.4):
        y, ydot = 0.1 * np.sin(t), 0.1 * np.cos(t)
        total = (_zeta(0.1 * np.sin(t + h), t + h) - _zeta(0.1 * np.sin(t - h), t - h)) / (2 * h)
        n = _terms(y, t)
        mu1, mu2 = n.zeta_y[0], n.zeta_t[0]
        assert np.isclose(mu1 * ydot + mu2, total, rtol=1e-6)
        # eq. (13) as printed: +K y (ȧ b + a ḃ + (ḃ - ȧ) y) / (u² w²)
        ad = (a(t + h) - a(t - h)) / (2 * h)
        bd = (b(t + h) - b(t - h)) / (2 * h)
        printed = K * (ad * b(t) + a(t) * bd + (bd - ad) * y) * y / ((a(t) + y) ** 2 *
                                                                   (b(t) - y) ** 2)
        assert np.isclose(printed, -mu2, rtol=1e-6)
        assert not np.isclose(mu1 * ydot + printed, total, rtol=1e-3)
