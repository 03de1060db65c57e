"""A campaign plan's checks, made before anything is written (by ``campaign`` and ``validate``).

* the number of runs is bounded (:data:`MAX_RUNS`), computed from the grid lengths alone;
* every distribution's parameters fit its ``size``
  (:func:`~udetask.campaign.sampling.check_shapes`);
* ``keep.metric`` is one of the row's metrics (:data:`~udetask.campaign.planning.METRICS`);
* every varied key changes some run, judged from the config's structure, not by running:
  ``parameters.X`` must be used by an expression of t (the reference, the disturbance, or an
  expression a campaign draws for them), ``controller.X`` needs ``controller.name`` among the
  controllers the campaign runs, ``compare.params.NAME.X`` needs NAME among them, and nothing
  else of ``compare`` reaches a campaign run.
"""

from __future__ import annotations

import difflib
from typing import Any

from udetask.campaign.planning import AFTER_METRICS, METRICS
from udetask.campaign.sampling import check_shapes, count
from udetask.config import CampaignConfig, mujoco_term_set
from udetask.errors import ConfigError

#: the most runs (samples x controllers) a campaign may have.  Every finished run is one row
#: the parent keeps in memory for the summary and the report: 5.3 kB per row at the peak, as
#: a dict and in the DataFrame (measured on the 2-core VM for the two-link arm's 33 columns;
#: a 7-joint arm has about twice the columns), so 200,000 runs need 1-2 GB.  A larger study
#: is several campaigns (another ``campaign.seed``, or parts of a grid), each in its own folder.
MAX_RUNS = 200_000

#: the config fields that hold expressions of t (the only users of ``parameters``)
EXPRESSION_FIELDS = ("reference.desired", "reference.lower", "reference.upper",
                     "plant.disturbance")


def check_plan(data: dict[str, Any], campaign: CampaignConfig, controllers: tuple[str, ...],
               joints: int, axes: int) -> None:
    """Raise :class:`ConfigError` naming the field when the campaign of config ``data`` (plain
    data, campaign section removed) cannot run as written."""
    check_size(campaign, controllers)
    check_shapes(campaign, joints, axes)
    check_metric(campaign)
    check_effect(data, campaign, controllers)


def check_size(campaign: CampaignConfig, controllers: tuple[str, ...]) -> None:
    """At most :data:`MAX_RUNS` runs (a product of lengths: nothing is enumerated)."""
    total = count(campaign) * len(controllers)
    if total > MAX_RUNS:
        raise ConfigError("campaign", f"has {total:,} runs (grid points x runs x "
                          f"{len(controllers)} controllers); at most {MAX_RUNS:,} fit one "
                          "campaign: use fewer grid values or runs, or split it into several "
                          "campaigns (each with its own --out)")


def check_metric(campaign: CampaignConfig) -> None:
    """``keep.metric`` names a metric of the rows."""
    metric = campaign.keep.metric
    if metric not in METRICS:
        close = difflib.get_close_matches(metric, list(METRICS), n=1, cutoff=0.5)
        hint = f"did you mean {close[0]!r}?" if close else "choose one of " + \
            ", ".join(METRICS)
        raise ConfigError("campaign.keep.metric", f"{metric!r} is not a metric; {hint}")


def runs_end_by_max_error_after(data: dict[str, Any], vary: Any) -> tuple[float, float] | None:
    """(metrics.max_error_after, simulation.duration) of config ``data`` when every run ends
    by that time, so no run has a metric over t > it (:data:`AFTER_METRICS`); None when
    runs last past it, or when ``vary`` (the varied keys) changes either."""
    from udetask.config import MetricsConfig
    from udetask.settings import SimulationSettings

    if {"simulation.duration", "metrics.max_error_after"} & set(vary):
        return None
    after = _at(data, "metrics.max_error_after")
    duration = _at(data, "simulation.duration")
    after = MetricsConfig().max_error_after if after is None else after
    duration = SimulationSettings().duration if duration is None else duration
    if isinstance(after, (int, float)) and isinstance(duration, (int, float)) and \
            after >= duration:
        return float(after), float(duration)
    return None


def metric_without_samples(data: dict[str, Any], campaign: CampaignConfig) -> str:
    """Why no run will have ``keep.metric`` ("" when runs may): a metric over t >
    metrics.max_error_after (MAX, the disturbance RMS) in runs that end by then.  The worst
    runs are then not kept by it (a warning: the campaign's other results stand)."""
    if campaign.keep.metric not in AFTER_METRICS or not campaign.keep.worst:
        return ""
    ends = runs_end_by_max_error_after(data, campaign.vary)
    if ends is None:
        return ""
    after, duration = ends
    return (f"campaign.keep.metric: {campaign.keep.metric} is over t > "
            f"metrics.max_error_after ({after:g} s) and the runs end at {duration:g} s: "
            "no run has it, so no run is kept as the worst by it; give an earlier "
            "metrics.max_error_after, a longer duration, or another keep.metric")


def _at(data: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(data, dict) or part not in data:
            return None
        data = data[part]
    return data


def _texts(value: Any) -> list[str]:
    """Every string inside ``value`` (an expression, a list of them, a choice of lists)."""
    if isinstance(value, str):
        return [value]
    if isinstance(value, (list, tuple)):
        return [t for v in value for t in _texts(v)]
    return []


def used_parameters(data: dict[str, Any], campaign: CampaignConfig) -> set[str]:
    """The parameter names the expressions of t use: those of the config and those a
    campaign sets (a grid or choice of expressions for an expression field)."""
    from udetask.expressions import parameters_of, parse_tree

    names = set(data.get("parameters") or {}) | {
        k.split(".", 1)[1] for k in campaign.vary if k.startswith("parameters.")}
    texts = [t for f in EXPRESSION_FIELDS for t in _texts(_at(data, f))]
    for key, variation in campaign.vary.items():
        if any(key == f or key.startswith(f + ".") or f.startswith(key + ".")
               for f in EXPRESSION_FIELDS):
            texts += _texts(variation.grid or variation.choice or [])
    used: set[str] = set()
    for text in texts:
        try:
            used |= parameters_of(parse_tree(text, "", names))
        except ConfigError:      # not an expression: the run's validation says so
            continue
    return used


def _mujoco_terms(data: dict[str, Any]) -> bool:
    """Whether the config's ``plant.mujoco`` adds anything to the MuJoCo plant."""
    section = _at(data, "plant.mujoco")
    return isinstance(section, dict) and any(mujoco_term_set(v) for v in section.values())


def check_effect(data: dict[str, Any], campaign: CampaignConfig,
                 controllers: tuple[str, ...],
                 more_controllers: str = "add it to campaign.controllers") -> None:
    """Refuse a varied key that reaches no run, naming it (a sweep of identical runs);
    ``more_controllers``: how the caller's runs take another controller (a campaign's
    section; a tune runs the config's controller only)."""
    names = {str(_at(data, "controller.name") or "ude")}
    if "controller.name" in campaign.vary:
        v = campaign.vary["controller.name"]
        names |= {str(x) for x in (v.grid or v.choice or [])}
    used = None
    for key in campaign.vary:
        parts = key.split(".")
        field = f"campaign.vary.{key}"
        if parts[0] == "parameters" and len(parts) == 2:
            used = used_parameters(data, campaign) if used is None else used
            if parts[1] not in used:
                raise ConfigError(field, f"changes no run: no expression of t uses the "
                                  f"parameter {parts[1]!r} ({', '.join(EXPRESSION_FIELDS)}); "
                                  "use it in one or vary another key")
        elif parts[0] == "controller" and len(parts) >= 2 and parts[1] != "name":
            if not names & set(controllers):
                raise ConfigError(field, f"changes no run: the controller section holds the "
                                  f"parameters of {' or '.join(sorted(names))}, and the "
                                  f"campaign runs {', '.join(controllers)}; vary "
                                  f"compare.params.<controller>.{'.'.join(parts[1:])}, or "
                                  f"{more_controllers}")
        elif parts[:2] == ["compare", "params"] and len(parts) >= 3:
            if parts[2] not in controllers:
                raise ConfigError(field, f"changes no run: the runs are of "
                                  f"{', '.join(controllers)}, not {parts[2]!r}; "
                                  f"{more_controllers}, or vary another key")
        elif key == "plant.engine" and (any(k.startswith("plant.mujoco.") for k in campaign.vary)
                                        or _mujoco_terms(data)):
            raise ConfigError(field, "gives Pinocchio's plant the plant.mujoco terms, which only "
                              "the MuJoCo plant reads: each such run would be refused; compare "
                              "the engines without plant.mujoco, or run one campaign per "
                              "engine")
        elif parts[:2] == ["plant", "mujoco"] and "plant.engine" not in campaign.vary and \
                _at(data, "plant.engine") != "mujoco":
            raise ConfigError(field, "changes no run: plant.mujoco applies to the MuJoCo "
                              "plant only; set plant.engine: mujoco, or vary plant.friction "
                              "on Pinocchio's plant")
        elif parts[0] == "compare":
            raise ConfigError(field, "changes no run: a campaign run reads only "
                              "compare.params.<controller> of the compare section")
