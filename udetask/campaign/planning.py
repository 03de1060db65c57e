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
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from udetask.campaign.sampling import Sample, columns_of, count
from udetask.config import CampaignConfig, set_value

if TYPE_CHECKING:
    from udetask.config import Config
    from udetask.results.metrics import RunMetrics


class InputFile(NamedTuple):
    """A file the runs read whose bytes change their results: ``label`` names it where it
    is the same on any machine (as the config gives it, relative to the config's folder, or
    inside the bundled arms' package), ``path`` is where it is here."""

    label: str
    path: str
    sha256: str


def recorded_inputs(inputs: tuple[InputFile, ...]) -> dict[str, str]:
    """{label: sha256}: what a folder records of the input files (and a fingerprint hashes:
    a folder moved with its config and files is the same campaign)."""
    return {f.label: f.sha256 for f in inputs}


@dataclass(frozen=True)
class CampaignPlan:
    """A resolved campaign: the config's data (campaign section removed), the campaign, the
    controllers each sample runs with, the arm's sizes (for ``size: joints | axes``) and the
    sha256 of every file the runs read whose bytes change their results (:func:`input_files`)."""

    config_file: str
    overrides: tuple[str, ...]
    data: dict[str, Any]
    base_dir: str
    campaign: CampaignConfig
    controllers: tuple[str, ...]
    joints: int
    axes: int
    steps: int
    inputs: tuple[InputFile, ...] = ()

    @property
    def samples(self) -> int:
        """Number of samples (grid points x runs)."""
        return count(self.campaign)

    @property
    def total(self) -> int:
        """Number of runs: samples x controllers."""
        return self.samples * len(self.controllers)

    def fingerprint(self, campaign: dict[str, Any] | None = None) -> str:
        """What makes two campaigns the same: the config data, the campaign, the controllers
        and the bytes of the files the runs read (the URDF, data references).  ``campaign``:
        that section's plain data instead of this plan's (the plan with another run count,
        whose rows a longer or shorter campaign may take)."""
        section = self.campaign.model_dump(mode="json") if campaign is None else campaign
        text = json.dumps({"data": self.data, "campaign": section,
                           "controllers": self.controllers,
                           "inputs": recorded_inputs(self.inputs)},
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def describe(self) -> dict[str, Any]:
        """``campaign.yaml``'s content."""
        return {"config": self.config_file, "overrides": list(self.overrides),
                "fingerprint": self.fingerprint(), "samples": self.samples,
                "controllers": list(self.controllers), "runs_total": self.total,
                "inputs": recorded_inputs(self.inputs),
                "campaign": self.campaign.model_dump(mode="json")}


#: the sha256 recorded for an input file that cannot be read (a choice naming a missing file)
UNREADABLE = "unreadable"
#: the config sections whose values name files the runs read
_FILE_SECTIONS = ("robot", "reference")


def _files_of(cfg: Config) -> Iterator[Path]:
    """The files a run of ``cfg`` reads whose bytes change its results: the URDF (the bundled
    arm's for ``robot.name``, as :func:`udetask.spec.load_robot` finds it) and the file of
    every data reference."""
    rc = cfg.robot
    if rc.name is not None:
        from udetask.robot.catalogue import KNOWN_ROBOTS, example_robot_data_dir

        known = KNOWN_ROBOTS.get(rc.name)
        if known is not None:
            yield example_robot_data_dir() / known.urdf
    elif rc.urdf:
        yield cfg.resolve(rc.urdf)
    for part in cfg.reference.data_parts().values():
        if part.file:
            yield cfg.resolve(part.file)


def _label(path: Path, base_dir: Path) -> str:
    """Where ``path`` is, said the same way on any machine: inside the bundled arms' package
    (``example-robot-data:ur_description/urdf/ur5.urdf``), else relative to the config's
    folder."""
    from udetask.errors import ConfigError

    full = path.resolve()
    try:
        from udetask.robot.catalogue import example_robot_data_dir

        bundled = example_robot_data_dir().resolve()
        if full.is_relative_to(bundled):
            return f"example-robot-data:{full.relative_to(bundled).as_posix()}"
    except ConfigError:                   # not installed: no file can be in it
        pass
    return Path(os.path.relpath(full, base_dir.resolve())).as_posix()


def input_files(data: dict[str, Any], base_dir: str | Path, campaign: CampaignConfig
                ) -> tuple[InputFile, ...]:
    """Every file the campaign's runs read whose bytes change results (:func:`_files_of`),
    with its sha256: the config's, and those a grid or choice of a ``robot.*`` or
    ``reference.*`` key names.  A resume after one of them changed would mix results of the
    old and the new file."""
    from udetask.data_reference import file_sha256
    from udetask.errors import ConfigError
    from udetask.loading import config_from_dict

    variants = [data]
    for key, spec in campaign.vary.items():
        if key.split(".")[0] in _FILE_SECTIONS and spec.kind in ("grid", "choice"):
            for value in spec.grid if spec.kind == "grid" else spec.choice:
                trial = copy.deepcopy(data)
                try:
                    set_value(trial, key, value, f"campaign.vary.{key}")
                except ConfigError:
                    continue
                variants.append(trial)
    out: dict[str, InputFile] = {}
    for variant in variants:
        try:
            cfg = config_from_dict(variant, Path(base_dir))
            paths = list(_files_of(cfg))
        except ConfigError:               # an invalid draw: its runs are invalid rows
            continue
        for path in paths:
            label = _label(path, Path(base_dir))
            if label not in out:
                try:
                    sha = file_sha256(path)
                except OSError:
                    sha = UNREADABLE
                out[label] = InputFile(label, str(path.resolve()), sha)
    return tuple(out[k] for k in sorted(out))


def changed_input(recorded: Any, inputs: tuple[InputFile, ...]) -> str:
    """Where the first file of ``inputs`` is whose sha256 is not the one ``recorded`` (a
    folder's :func:`recorded_inputs`) says ("" when none: a file named only on one side
    comes with a config that differs, which says more)."""
    if not isinstance(recorded, dict):
        return ""
    for f in inputs:
        if f.label in recorded and recorded[f.label] != f.sha256:
            return f.path
    return ""


#: the metrics of a row (:func:`row_of`) and their units; a vector
#: metric has one column per task axis (``rms_error_x``) or joint (``tau_applied_max_j1``)
METRICS = {"rms_error": "m", "max_error": "m", "min_constraint_margin": "m",
           "constraint_violations": "samples", "disturbance_estimate_rms_error": "N",
           "disturbance_rms": "N", "tau_commanded_max": "N m", "tau_applied_max": "N m",
           "saturated_fraction": "fraction", "joint_limit_position_samples": "samples",
           "joint_limit_velocity_samples": "samples", "max_local_error": "rad",
           "t_end": "s", "samples": "samples", "wall_time_s": "s", "warnings": "count"}


#: the metrics taken over t > metrics.max_error_after only (RunMetrics): none in a run that
#: ends by then
AFTER_METRICS = ("max_error", "disturbance_estimate_rms_error", "disturbance_rms")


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


def row_of(metrics: RunMetrics) -> dict[str, Any]:
    """Every scalar of a run's metrics as flat columns (vectors per axis or joint)."""
    m = metrics.to_json()
    row: dict[str, Any] = {"status": m["status"], "reason": m["reason"],
                           "engine": m.get("engine", "python"), "t_end": m["t_end"],
                           "samples": m["samples"],
                           "constraint_violations": m["constraint_violations"],
                           "min_constraint_margin": m["min_constraint_margin"],
                           "wall_time_s": m["wall_time_s"], "warnings": len(m["warnings"])}
    per = {"rms_error": m["axes"], "max_error": m["axes"],
           "disturbance_estimate_rms_error": m["axes"], "disturbance_rms": m["axes"],
           "tau_commanded_max": m["joints"], "tau_applied_max": m["joints"],
           "saturated_fraction": m["joints"]}
    for key, names in per.items():
        values = m.get(key)
        if values is None:
            continue
        for name, value in zip(names, values):
            row[f"{key}_{name}"] = value
    limits = m.get("joint_limit_violations") or {}
    for kind in ("position", "velocity"):
        row[f"joint_limit_{kind}_samples"] = (limits.get(kind) or {}).get("samples", 0)
    row["max_local_error"] = (m.get("accuracy") or {}).get("max_local_error")
    for key, value in (m.get("control") or {}).items():     # continuous, or the sampling
        row[f"control_{key}"] = value
    return row
