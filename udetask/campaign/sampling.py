"""A campaign's samples: which config values each run gets, reproducibly.

Grid entries combine as a Cartesian product (in the order the campaign lists them); random
entries (uniform, normal, choice) are drawn ``runs`` times at every grid point.  Sample
``i = g * runs + r`` is grid point ``g``'s ``r``-th draw; its random values and its run seed
come from ``numpy.random.SeedSequence([campaign.seed, i])`` alone, so a sample is the same
whichever worker, chunk or scheduler computes it, and resuming recomputes nothing else.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from udetask.config import CampaignConfig, Variation
from udetask.errors import ConfigError


@dataclass(frozen=True)
class Sample:
    """One sample: its index, its run seed and the value of each varied key."""

    index: int
    seed: int
    values: dict[str, Any]


def grid_points(campaign: CampaignConfig) -> list[dict[str, Any]]:
    """Every combination of the grid entries (one empty combination without grids)."""
    grids = [(k, v.grid) for k, v in campaign.vary.items() if v.kind == "grid"]
    if not grids:
        return [{}]
    keys = [k for k, _ in grids]
    return [dict(zip(keys, combo)) for combo in itertools.product(*[g for _, g in grids])]


def count(campaign: CampaignConfig) -> int:
    """Number of samples: grid points times runs."""
    grids = [len(v.grid) for v in campaign.vary.values() if v.kind == "grid"]
    return math.prod(grids) * campaign.runs


def _size(variation: Variation, joints: int, axes: int) -> int | None:
    size = variation.size
    return joints if size == "joints" else axes if size == "axes" else size


def _draw(variation: Variation, rng: np.random.Generator, size: int | None, key: str) -> Any:
    kind = variation.kind
    if kind == "choice":
        return variation.choice[int(rng.integers(len(variation.choice)))]
    if kind == "uniform":
        low, high = (np.asarray(b, float) for b in variation.uniform)
        shape = np.broadcast_shapes(low.shape, high.shape)
        shape = (size,) if size is not None else shape
        if shape and np.broadcast_shapes(low.shape, high.shape) not in ((), (1,), shape):
            raise ConfigError(f"campaign.vary.{key}", f"bounds of length {low.size} or "
                              f"{high.size} do not match size {size}")
        value = rng.uniform(low, high, shape if shape else None)
    else:
        mean, std = np.asarray(variation.normal.mean, float), np.asarray(variation.normal.std,
                                                                        float)
        shape = np.broadcast_shapes(mean.shape, std.shape)
        shape = (size,) if size is not None else shape
        value = rng.normal(mean, std, shape if shape else None)
    return value.tolist() if isinstance(value, np.ndarray) else float(value)


def samples(campaign: CampaignConfig, joints: int, axes: int,
            indices: range | list[int] | None = None) -> list[Sample]:
    """The samples ``indices`` (default all) of ``campaign`` for an arm of ``joints`` joints
    and ``axes`` task axes (for ``size: joints | axes``)."""
    points = grid_points(campaign)
    total = len(points) * campaign.runs
    out = []
    for i in (range(total) if indices is None else indices):
        point = points[i // campaign.runs]
        sequence = np.random.SeedSequence([campaign.seed, i])
        rng = np.random.default_rng(sequence)
        seed = int(sequence.generate_state(1, dtype=np.uint32)[0])
        values: dict[str, Any] = {}
        for key, variation in campaign.vary.items():
            if variation.kind == "grid":
                values[key] = point[key]
            else:
                values[key] = _draw(variation, rng, _size(variation, joints, axes), key)
        out.append(Sample(i, seed, values))
    return out


def columns_of(values: dict[str, Any]) -> dict[str, Any]:
    """Varied values as flat columns: a vector ``key`` becomes ``key[0]``, ``key[1]``, ..."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, (list, tuple)):
            for j, x in enumerate(value):
                out[f"{key}[{j}]"] = x
        else:
            out[key] = value
    return out
