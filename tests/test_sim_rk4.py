"""The RK4 step alone, on linear ODEs with known solutions."""

from __future__ import annotations

import numpy as np

from udetask.sim.rk4 import rk4_step, tuple_combine

A = np.array([[0.0, 1.0], [-25.0, -1.0]])   # a damped oscillator, ω = 5 rad/s


def _linear(c, x):
    return A @ x


def test_one_step_is_the_fourth_order_taylor_polynomial():
    # for x' = A x, classical RK4 is exactly x + hAx + (hA)²x/2 + (hA)³x/6 + (hA)⁴x/24
    x = np.array([0.3, -1.2])
    h = 0.05
    hA = h * A
    taylor = np.eye(2)
    term = np.eye(2)
    for k in range(1, 5):
        term = term @ hA / k
        taylor = taylor + term
    np.testing.assert_allclose(rk4_step(_linear, x, h), taylor @ x, rtol=1e-14, atol=1e-15)


def _exact(x0, t):
    w, V = np.linalg.eig(A)
    return np.real(V @ np.diag(np.exp(w * t)) @ np.linalg.solve(V, x0))


def test_global_error_falls_with_the_fourth_power_of_the_step():
    x0 = np.array([1.0, 0.0])
    errors = []
    for steps in (100, 200, 400):
        h = 2.0 / steps
        x = x0.copy()
        for _ in range(steps):
            x = rk4_step(_linear, x, h)
        errors.append(np.linalg.norm(x - _exact(x0, 2.0)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 3.9) & (orders < 4.15)), (errors, orders)


def test_stage_times_are_given_in_half_steps():
    seen = []

    def f(c, x):
        seen.append(c)
        return np.zeros_like(x)

    rk4_step(f, np.zeros(1), 0.1)
    assert seen == [0, 1, 1, 2]


def test_a_tuple_state_with_its_own_advance_matches_the_vector_form():
    # the closed loop's state is a tuple (q, v, z); splitting a vector ODE that way must not
    # change a bit of the answer
    x = np.array([0.3, -1.2])

    def f_split(c, s):
        d = A @ np.concatenate(s)
        return d[:1], d[1:]

    def advance(s, k, c):
        return tuple(si + c * ki for si, ki in zip(s, k))

    split = rk4_step(f_split, (x[:1], x[1:]), 0.05, advance, tuple_combine)
    np.testing.assert_array_equal(np.concatenate(split), rk4_step(_linear, x, 0.05))
