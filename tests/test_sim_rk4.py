"""RK4: the oracle's step alone (tests/oracles/rk4.py, the numpy step tests/oracles/loop.py
integrates with) on linear ODEs with known solutions, and the engine's closed loop converging
at fourth order in dt."""

from __future__ import annotations

import numpy as np
from conftest import load
from oracles.rk4 import rk4_step, tuple_combine

from udetask.spec import resolve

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


# ------------------------------------------------------------------ the engine's order
#: the paper's case, smooth everywhere: a torque limit the law never reaches (U(τ) = τ: no
#: kink of the clip, which would cost RK4 its order), logged every 20 ms (a multiple of every
#: step size below)
SMOOTH = ("simulation.duration=0.2", "simulation.log_interval=0.02",
          "plant.torque_limit=[1000, 1000]")


def _engine_run(dt: float):
    res = resolve(load("twolink.yaml", *SMOOTH, f"simulation.dt={dt!r}")).run()
    assert res.engine == "compiled" and res.status == "ok", res.reason
    return res


def _state(res) -> np.ndarray:
    """The logged arm and controller state (q, q̇, the UDE's D̂), one row per log sample."""
    return np.hstack([res.series[k] for k in ("q", "dq", "D_hat")])


def test_the_engines_closed_loop_converges_at_fourth_order():
    # global error against a run 16x finer than the finest: each halving of dt must divide
    # it by about 2⁴ = 16 (the classical RK4 of the engine's loop), not 2 or 4 (a stage taken
    # at the wrong time, or a term frozen over the step, drops the order).  Measured: 13.9,
    # 15.0, 15.5 (the UDE's filter mode, 1/T ≈ 71/s, keeps dt = 1 ms a little short of the
    # asymptote; from 4 ms to 2 ms: 62)
    steps = (1e-3, 5e-4, 2.5e-4, 1.25e-4)
    fine = _state(_engine_run(steps[-1] / 16))
    errors = []
    for dt in steps:
        got = _state(_engine_run(dt))
        assert got.shape == fine.shape
        errors.append(np.abs(got - fine).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 12) & (ratios < 20)), (errors, ratios)
