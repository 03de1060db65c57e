"""A resolved campaign and the columns of its rows.

:class:`CampaignPlan` is what :func:`udetask.campaign.plan` resolves once in the parent: the
config's data, the campaign, the controllers and the arm's sizes.  A row of a campaign is
:func:`identity` (which run it is), then the run's status and the metrics of :data:`METRICS`.
The running (:mod:`.execute`), the folder (:mod:`.store`), the checks (:mod:`.checks`) and the
report (:mod:`.report`) all read these; this module imports none of them, so every import
in the package runs one way.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass
from typing import Any

from udetask.campaign.sampling import Sample, columns_of, count
from udetask.config import CampaignConfig, set_value


@dataclass(frozen=True)
class CampaignPlan:
    """A resolved campaign: the config's data (campaign section removed), the campaign, the
    controllers each sample runs with, and the arm's sizes (for ``size: joints | axes``)."""

    config_file: str
    overrides: tuple[str, ...]
    data: dict[str, Any]
    base_dir: str
    campaign: CampaignConfig
    controllers: tuple[str, ...]
    joints: int
    axes: int
    steps: int

    @property
    def samples(self) -> int:
        """Number of samples (grid points x runs)."""
        return count(self.campaign)

    @property
    def total(self) -> int:
        """Number of runs: samples x controllers."""
        return self.samples * len(self.controllers)

    def fingerprint(self) -> str:
        """What makes two campaigns the same: the config data, the campaign, the controllers."""
        text = json.dumps({"data": self.data, "campaign": self.campaign.model_dump(mode="json"),
                           "controllers": self.controllers}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def describe(self) -> dict[str, Any]:
        """``campaign.yaml``'s content."""
        return {"config": self.config_file, "overrides": list(self.overrides),
                "fingerprint": self.fingerprint(), "samples": self.samples,
                "controllers": list(self.controllers), "runs_total": self.total,
                "campaign": self.campaign.model_dump(mode="json")}


#: the metrics of a row (:func:`~udetask.campaign.execute.row_of`) and their units; a vector
#: metric has one column per task axis (``rms_error_x``) or joint (``tau_applied_max_j1``)
METRICS = {"rms_error": "m", "max_error": "m", "min_constraint_margin": "m",
           "constraint_violations": "samples", "disturbance_estimate_rms_error": "N",
           "disturbance_rms": "N", "tau_commanded_max": "N m", "tau_applied_max": "N m",
           "saturated_fraction": "fraction", "joint_limit_position_samples": "samples",
           "joint_limit_velocity_samples": "samples", "max_local_error": "rad",
           "t_end": "s", "samples": "samples", "wall_time_s": "s", "warnings": "count"}


def configured(data: dict[str, Any], sample: Sample) -> dict[str, Any]:
    """The config data of one sample: its values set, and its seed unless ``seed`` varies."""
    out = copy.deepcopy(data)
    if "seed" not in sample.values:
        out["seed"] = sample.seed
    for key, value in sample.values.items():
        set_value(out, key, value, f"campaign.vary.{key}")
    return out


def identity(sample: Sample, controller: str) -> dict[str, Any]:
    """The columns that say which run a row is: run index, controller, seed, varied values
    (what a resumed row must match)."""
    return {"run": sample.index, "controller": controller, "seed": sample.seed,
            **columns_of(sample.values)}
