"""A campaign's samples: which config values each run gets, reproducibly.

Grid entries combine as a Cartesian product (in the order the campaign lists them); random
entries (uniform, normal, choice) are drawn ``runs`` times at every grid point.  Sample
``i = g * runs + r`` is grid point ``g``'s ``r``-th draw; its random values and its run seed
come from ``numpy.random.SeedSequence([campaign.seed, i])`` alone, so a sample is the same
whichever worker, chunk or scheduler computes it, and resuming recomputes nothing else.

Nothing here materialises the product: grid point ``g`` is decoded from ``g`` as a number in
the mixed radix of the grid lengths (the last grid entry varies fastest), so a sample costs
the same in a campaign of ten runs and of a million.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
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


def _grids(campaign: CampaignConfig) -> list[tuple[str, list[Any]]]:
    return [(k, list(v.grid)) for k, v in campaign.vary.items() if v.kind == "grid"]


def grid_count(campaign: CampaignConfig) -> int:
    """Number of grid points: the product of the grid lengths (1 without grids)."""
    return math.prod(len(g) for _, g in _grids(campaign))


def grid_point(campaign: CampaignConfig, g: int) -> dict[str, Any]:
    """Grid point ``g`` (0 <= g < :func:`grid_count`) without forming the product:
    ``g = sum_k d_k prod_{j>k} n_j`` with digit ``d_k`` the index into grid ``k`` of length
    ``n_k`` (itertools.product's order)."""
    point: dict[str, Any] = {}
    for key, values in reversed(_grids(campaign)):
        g, digit = divmod(g, len(values))
        point[key] = values[digit]
    return dict(reversed(point.items()))


def grid_points(campaign: CampaignConfig) -> list[dict[str, Any]]:
    """Every combination of the grid entries (one empty combination without grids); for
    small grids only, :func:`grid_point` decodes one point of any grid."""
    return [grid_point(campaign, g) for g in range(grid_count(campaign))]


def count(campaign: CampaignConfig) -> int:
    """Number of samples: grid points times runs."""
    return grid_count(campaign) * campaign.runs


def _size(variation: Variation, joints: int, axes: int) -> int | None:
    size = variation.size
    return joints if size == "joints" else axes if size == "axes" else size


def _shape_of(key: str, arrays: dict[str, Any], size: int | None) -> tuple[int, ...]:
    """The shape a draw of ``arrays`` (bounds, or mean and std) has: each array one number or
    one per element, all of one length, and that length ``size`` when ``size`` is given."""
    lengths = {name: int(np.asarray(a, float).size) for name, a in arrays.items()
               if np.ndim(a) > 0 and np.asarray(a).size != 1}
    wanted = size if size is not None else (max(lengths.values()) if lengths else None)
    for name, length in lengths.items():
        if length != wanted:
            because = f"size {size}" if size is not None else "the other parameter"
            raise ConfigError(f"campaign.vary.{key}.{name}", f"has {length} elements but "
                              f"{because} needs {wanted}; give one number or {wanted}")
    return () if wanted is None else (wanted,)


def check_shapes(campaign: CampaignConfig, joints: int, axes: int) -> None:
    """Every distribution's parameters against its ``size`` (``joints`` and ``axes`` of the
    arm): raises :class:`ConfigError` naming the parameter before anything is drawn."""
    for key, variation in campaign.vary.items():
        size = _size(variation, joints, axes)
        if variation.kind == "uniform":
            low, high = variation.uniform
            _shape_of(key, {"uniform[0]": low, "uniform[1]": high}, size)
        elif variation.kind == "normal":
            _shape_of(key, {"normal.mean": variation.normal.mean,
                            "normal.std": variation.normal.std}, size)


def _draw(variation: Variation, rng: np.random.Generator, size: int | None, key: str) -> Any:
    kind = variation.kind
    if kind == "choice":
        return variation.choice[int(rng.integers(len(variation.choice)))]
    if kind == "uniform":
        low, high = (np.asarray(b, float) for b in variation.uniform)
        shape = _shape_of(key, {"uniform[0]": low, "uniform[1]": high}, size)
        value = rng.uniform(low, high, shape or None)
    else:
        mean = np.asarray(variation.normal.mean, float)
        std = np.asarray(variation.normal.std, float)
        shape = _shape_of(key, {"normal.mean": mean, "normal.std": std}, size)
        value = rng.normal(mean, std, shape or None)
    return value.tolist() if isinstance(value, np.ndarray) else float(value)


def sample_at(campaign: CampaignConfig, joints: int, axes: int, i: int) -> Sample:
    """Sample ``i`` of ``campaign`` for an arm of ``joints`` joints and ``axes`` task axes."""
    point = grid_point(campaign, i // campaign.runs)
    sequence = np.random.SeedSequence([campaign.seed, i])
    rng = np.random.default_rng(sequence)
    seed = int(sequence.generate_state(1, dtype=np.uint32)[0])
    values: dict[str, Any] = {}
    for key, variation in campaign.vary.items():
        if variation.kind == "grid":
            values[key] = point[key]
        else:
            values[key] = _draw(variation, rng, _size(variation, joints, axes), key)
    return Sample(i, seed, values)


def iter_samples(campaign: CampaignConfig, joints: int, axes: int,
                 indices: Iterable[int] | None = None) -> Iterator[Sample]:
    """The samples ``indices`` (default all), one at a time."""
    for i in (range(count(campaign)) if indices is None else indices):
        yield sample_at(campaign, joints, axes, i)


def samples(campaign: CampaignConfig, joints: int, axes: int,
            indices: Iterable[int] | None = None) -> list[Sample]:
    """The samples ``indices`` (default all) of ``campaign`` as a list (for ``size: joints
    | axes`` the arm has ``joints`` joints and ``axes`` task axes)."""
    return list(iter_samples(campaign, joints, axes, indices))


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
