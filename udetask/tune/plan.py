"""A tune section, resolved and checked before anything runs.

:func:`plan` reads the config, validates its ``tune:`` section (:class:`~udetask.config
.TuneConfig`: ranges, directions) and checks what needs the arm and the metrics: the plants
are a campaign (:func:`udetask.campaign.plan`, so its checks apply: shapes, keys that reach a
run; an error names ``tune.plants...``); every tuned key can be set and reaches a run; no key
is both tuned and varied; every objective and constraint names a metric; the sampler is
available and the pruner fits it.  The plants are drawn once here from ``tune.seed``
(:func:`udetask.campaign.samples`): every trial runs on the same list.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib.util
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from udetask.campaign import CampaignPlan, Sample
from udetask.campaign import plan as campaign_plan
from udetask.campaign.checks import check_effect, runs_end_by_max_error_after
from udetask.campaign.planning import AFTER_METRICS, InputFile, recorded_inputs
from udetask.campaign.sampling import samples
from udetask.config import (
    CampaignConfig,
    TuneConfig,
    read_yaml,
    set_dotted,
    set_value,
)
from udetask.errors import ConfigError, UnknownKeyError, UnknownParameterError
from udetask.loading import config_from_dict
from udetask.tune.objective import OK_RATE, Objectives, constraints_of, objectives_of

#: the samplers that take Optuna's constraints (the others get a penalty)
CONSTRAINED_SAMPLERS = ("tpe", "nsga2")


@dataclass(frozen=True)
class TunePlan:
    """A resolved tune: the plants (a campaign plan whose config data has neither ``tune``
    nor ``campaign``), the tuned ranges, the objectives and how trials are pruned."""

    config_file: str
    overrides: tuple[str, ...]
    tune: TuneConfig
    plants_plan: CampaignPlan
    plants: tuple[Sample, ...]
    objectives: Objectives
    pruner: str
    own: dict[str, Any]          # the config's own value of each tuned key

    @property
    def controller(self) -> str:
        return self.plants_plan.controllers[0]

    @property
    def data(self) -> dict[str, Any]:
        return self.plants_plan.data

    @property
    def multi_objective(self) -> bool:
        """NSGA-II: a Pareto front instead of the priority order."""
        return self.tune.sampler == "nsga2"

    def with_params(self, params: dict[str, Any]) -> dict[str, Any]:
        """The config data with ``params`` set (as ``--set`` would)."""
        data = copy.deepcopy(self.data)
        for key, value in params.items():
            set_value(data, key, value, f"tune.params.{key}")
        return data

    def own_in_range(self) -> dict[str, float] | None:
        """The config's own values of the tuned keys when each is one number inside its
        range (then they are the study's first trial), else None."""
        out = {}
        for key, r in self.tune.params.items():
            v = self.own.get(key)
            if isinstance(v, (list, tuple)) and v and all(x == v[0] for x in v):
                v = v[0]
            if not isinstance(v, (int, float)) or isinstance(v, bool) \
                    or not r.low <= v <= r.high or (r.integer and not float(v).is_integer()):
                return None
            out[key] = int(v) if r.integer else float(v)
        return out

    def fingerprint(self) -> str:
        """What makes two tunes the same study: the config data, the controller, the tuned
        ranges, the plants, the objectives and constraints, and the bytes of the files the
        runs read (the URDF, data references: :attr:`inputs`); not the number of trials, the
        sampler or the pruning (a study may go on with more trials or another sampler)."""
        t = self.tune.model_dump(mode="json", include={"seed", "params", "plants",
                                                       "objective", "constraints"})
        for r in t["params"].values():       # (as before integer ranges: the same studies)
            if not r["integer"]:
                del r["integer"]
        text = json.dumps({"data": self.data, "controller": self.controller, "tune": t,
                           "inputs": recorded_inputs(self.inputs)}, sort_keys=True,
                          default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    @property
    def inputs(self) -> tuple[InputFile, ...]:
        """The files the plants' runs read, with their sha256 (the plants' plan's)."""
        return self.plants_plan.inputs

    def study_name(self) -> str:
        return f"udetask-{Path(self.config_file).stem}-{self.fingerprint()[:12]}"

    def describe(self) -> dict[str, Any]:
        """``tune.yaml``'s content."""
        return {"config": self.config_file, "overrides": list(self.overrides),
                "study": self.study_name(), "fingerprint": self.fingerprint(),
                "controller": self.controller, "plants": len(self.plants),
                "pruner": self.pruner, "inputs": recorded_inputs(self.inputs),
                "tune": self.tune.model_dump(mode="json")}


def _renamed(exc: ConfigError, old: str, new: str) -> ConfigError:
    """``exc`` with its field's prefix ``old`` replaced by ``new`` (same type)."""
    field = exc.field
    if field == old or field.startswith(old + "."):
        field = new + field[len(old):]
    return type(exc)(field, exc.detail)


def _at(data: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(data, dict) or part not in data:
            return None
        data = data[part]
    return data


def plan(config_file: str | Path, overrides: Iterable[str] = ()) -> TunePlan:
    """Read, validate and resolve the tune of ``config_file`` (``overrides`` as ``--set``)."""
    overrides = tuple(overrides)
    path = Path(config_file)
    data = read_yaml(path)
    for item in overrides:
        set_dotted(data, item)
    base = path.resolve().parent
    cfg = config_from_dict(data, base)
    tune = cfg.tune
    if tune is None:
        raise ConfigError("tune", f"{path} has no tune section; add one (see "
                          "configs/twolink-tune.yaml)")
    controller = cfg.controller.name
    plants_section = {"runs": tune.plants.runs, "seed": tune.seed, "controllers": [controller],
                      "vary": {k: v.model_dump(exclude_none=True)
                               for k, v in tune.plants.vary.items()}}
    try:
        pp = campaign_plan(path, [*overrides, "campaign=" + json.dumps(plants_section)])
    except ConfigError as exc:
        raise _renamed(_renamed(exc, "campaign.vary", "tune.plants.vary"),
                       "campaign", "tune.plants") from None
    plain = {k: v for k, v in pp.data.items() if k != "tune"}
    pp = dataclasses.replace(pp, data=plain)
    _check_params(plain, tune, pp, base)
    objectives = Objectives(tuple(objectives_of(tune.objective)),
                            tuple(constraints_of(tune.constraints)))
    _check_after(plain, tune, objectives)
    pruner = _pruner(tune, objectives)
    if tune.sampler == "cmaes" and importlib.util.find_spec("cmaes") is None:
        raise ConfigError("tune.sampler", "cmaes needs the cmaes package: pip install cmaes "
                          "(or use tpe, random or nsga2)")
    full = cfg.dump_for(controller)
    own = {key: _at(full, key) for key in tune.params}
    drawn = tuple(samples(pp.campaign, pp.joints, pp.axes))
    return TunePlan(str(path), overrides, tune, pp, drawn, objectives, pruner, own)


def _check_after(data: dict[str, Any], tune: TuneConfig, objectives: Objectives) -> None:
    """Refuse an objective or constraint over t > metrics.max_error_after when no sample of
    any run lies there (NaN on every trial: the best would be picked by a tie)."""
    ends = runs_end_by_max_error_after(data, tune.plants.vary)
    if ends is None:
        return
    after, duration = ends
    for part, items in (("objective", objectives.items), ("constraints", objectives.constraints)):
        for item in items:
            if item.statistic.metric in AFTER_METRICS:
                raise ConfigError("metrics.max_error_after", f"{after:g} s is not before the "
                                  f"end of the runs (simulation.duration {duration:g} s), so "
                                  f"{item.statistic.metric} of tune.{part} is over no sample "
                                  "and every trial would tie; give an earlier time or a longer "
                                  "duration")


def _check_params(data: dict[str, Any], tune: TuneConfig, pp: CampaignPlan, base: Path
                  ) -> None:
    """Every tuned key can be set, reaches a run and is not also varied by the plants."""
    for key, r in tune.params.items():
        field = f"tune.params.{key}"
        if key in tune.plants.vary:
            raise ConfigError(field, "is also varied by tune.plants.vary; tune it or vary it")
        try:
            check_effect(data, CampaignConfig(vary={key: {"grid": [r.low]}}), pp.controllers,
                         f"tune controller.* (a tune runs the config's controller, "
                         f"{pp.controllers[0]})")
        except ConfigError as exc:
            raise ConfigError(field, exc.detail) from None
        refused_at_key = []
        middle = (r.low + r.high) / 2
        for value in ((math.floor(middle) if r.integer else middle), r.low, r.high):
            value = int(value) if r.integer else value
            trial = copy.deepcopy(data)
            set_value(trial, key, value, field)
            try:
                config_from_dict(trial, base)
            except ConfigError as exc:
                # a value out of the controller's range is a failed trial, not a bad
                # section; a key that does not exist (in the schema, or among the
                # controller's parameters) is refused here
                if isinstance(exc, (UnknownKeyError, UnknownParameterError)) and (
                        exc.field == key or key.startswith(f"{exc.field}.")):
                    raise UnknownKeyError(field, f"cannot be set ({exc.field}: "
                                          f"{exc.detail})") from None
                if exc.field == field:
                    raise
                if exc.field == key:
                    refused_at_key.append(exc.detail)
                    continue
            break                        # some value of the range reaches a run
        if len(refused_at_key) == 3:     # (not a number field: every trial would fail)
            raise ConfigError(field, f"{key} takes none of the range's values (its low, "
                              f"middle and high: {refused_at_key[0]}); tune a parameter that "
                              "is a number")
        if not r.integer and r.low.is_integer() and r.high.is_integer():
            # whole bounds pass; is the parameter a whole number (every sampled trial fails)?
            trial = copy.deepcopy(data)
            set_value(trial, key, r.low + 0.5, field)
            try:
                config_from_dict(trial, base)
            except ConfigError as exc:
                if exc.field == key and "integer" in exc.detail:
                    raise ConfigError(field, f"{key} takes whole numbers only ({exc.detail}); "
                                      f"add integer: true to {field}") from None


def _pruner(tune: TuneConfig, objectives: Objectives) -> str:
    """The pruner: ``bound`` needs ``maximize: ok_rate`` first and one priority order;
    neither pruner works with a Pareto front (nsga2)."""
    first = objectives.items[0]
    ok_first = first.statistic.metric == OK_RATE and first.maximize
    if tune.sampler == "nsga2":
        if tune.pruner not in (None, "none"):
            raise ConfigError("tune.pruner", f"{tune.pruner} cannot prune a multi-objective "
                              "study (nsga2: a trial worse in one objective may be on the "
                              "Pareto front); use pruner: none or another sampler")
        return "none"
    if tune.pruner == "bound" and not ok_first:
        raise ConfigError("tune.pruner", "bound stops a trial whose ok rate can no longer "
                          "reach the best: it needs 'maximize: ok_rate' as the first "
                          "objective; use median or none")
    if tune.pruner is None:
        return "bound" if ok_first else "none"
    return tune.pruner
