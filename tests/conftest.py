"""Shared fixtures: the paper's two-link arm and its closed forms (section 4.1)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
DATA = Path(__file__).resolve().parent / "data"

# Table I, with l_ci = l_i / 2
m1, m2, l1, l2, I1, I2, g0 = 2.0, 0.85, 0.35, 0.31, 0.06125, 0.02042, 9.81
lc1, lc2 = l1 / 2, l2 / 2


def closed_form(q: np.ndarray, dq: np.ndarray):
    """M0, C0, G0 and J of section 4.1, written out independently of Pinocchio."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
    M12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
    M22 = m2 * lc2**2 + I2
    M = np.array([[M11, M12], [M12, M22]])
    h = m2 * l1 * lc2 * s2
    C = np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])
    G = np.array([(m1 * lc1 + m2 * l1) * g0 * np.cos(q[0]) + m2 * lc2 * g0 * np.cos(q[0] + q[1]),
                  m2 * lc2 * g0 * np.cos(q[0] + q[1])])
    s1, s12, c1, c12 = np.sin(q[0]), np.sin(q[0] + q[1]), np.cos(q[0]), np.cos(q[0] + q[1])
    J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    return M, C, G, J


@pytest.fixture(scope="session")
def twolink():
    from udetask.robot import Robot

    return Robot.from_urdf(ROOT / "robots" / "twolink.urdf", "tip", ["x", "z"],
                           load_visuals=False)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def load(name: str = "twolink.yaml", *overrides: str):
    """A config from configs/ with --set style overrides."""
    from udetask.config import load_config

    return load_config(CONFIGS / name, list(overrides))


@pytest.fixture(autouse=True, scope="session")
def _private_derivative_cache(tmp_path_factory):
    """The tests write their own derivative cache, never the user's."""
    os.environ["UDETASK_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    yield
