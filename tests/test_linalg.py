"""The oracles' small-matrix helpers (tests/oracles/linalg.py, which the task-space oracle
uses) against numpy, near rank deficiency included: the oracle's own check (the engine's
terms are pinned to that oracle in test_oracles.py); and the engine's own SPD inverse
(src/engine/terms.hpp, unrolled for n <= 8) against its any-size loops, bit for bit, and
against the oracle and numpy."""

from __future__ import annotations

import numpy as np
import pytest
from oracles.linalg import smallest_singular_value, spd_inverse


@pytest.mark.parametrize("n", range(1, 8))
def test_spd_inverse_equals_numpy(rng, n):
    B = rng.standard_normal((n, n))
    A = B @ B.T + 0.1 * np.eye(n)
    out = np.empty((n, n))
    assert spd_inverse(A, out)
    np.testing.assert_allclose(out, np.linalg.inv(A), rtol=1e-10, atol=1e-12)


def test_spd_inverse_refuses_an_indefinite_matrix():
    assert not spd_inverse(np.diag([1.0, -1.0, 2.0]), np.empty((3, 3)))
    assert not spd_inverse(np.zeros((2, 2)), np.empty((2, 2)))


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("sigma", [1.0, 1e-2, 1e-4, 1e-6])
def test_smallest_singular_value_equals_numpy(rng, m, sigma):
    n = 7
    U, _ = np.linalg.qr(rng.standard_normal((m, m)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    s = np.linspace(2.0, sigma, m) if m > 1 else np.array([sigma])
    J = U @ np.diag(s) @ V[:m]
    # the closed form works from J Jᵀ, whose smallest eigenvalue carries an error of about
    # eps ‖J‖²: σ = √λ is then accurate to eps ‖J‖² / σ (here ‖J‖ = 2), which stays far
    # below the singular threshold (1e-4) the loop compares it with
    expected = np.linalg.svd(J, compute_uv=False).min()
    got = smallest_singular_value(np.ascontiguousarray(J))
    assert abs(got - expected) <= 2 * np.finfo(float).eps * 4.0 / expected + 1e-14 * expected


def test_smallest_singular_value_of_a_rank_deficient_jacobian_is_zero():
    J = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]])
    assert smallest_singular_value(J) < 1e-7



@pytest.mark.parametrize("n", range(1, 13))
def test_the_engines_inverse_unrolled_and_not_agree_bit_for_bit_and_with_the_oracle(rng, n):
    from udetask.engine import core

    inverse = core().spd_inverse
    for scale in (1.0, 1e-6, 1e6):
        B = rng.standard_normal((n, n))
        A = scale * (B @ B.T + 0.1 * np.eye(n))
        unrolled, loops = inverse(A), inverse(A, unrolled=False)
        assert np.array_equal(unrolled, loops)                  # n <= 8 unrolled, n > 8 not
        oracle = np.empty((n, n))
        assert spd_inverse(A, oracle)
        np.testing.assert_allclose(unrolled, oracle, rtol=1e-10, atol=1e-12 / scale)
        np.testing.assert_allclose(unrolled, np.linalg.inv(A), rtol=1e-8, atol=1e-10 / scale)
    for refused in (np.diag([1.0, -1.0, 2.0][: min(n, 3)] + [1.0] * (n - min(n, 3))),
                    np.zeros((n, n)), np.full((n, n), np.nan)):
        if n == 1 and refused[0, 0] > 0:
            continue
        assert inverse(refused) is None and inverse(refused, unrolled=False) is None
