"""What a trial is judged by: statistics over the plants, their order, and the constraints.

A **statistic** is ``ok_rate`` (the share of the plants whose run ended ``ok``) or
``METRIC[.STAT]``: METRIC one of the campaign row's metrics
(:data:`~udetask.campaign.planning.METRICS`), reduced per run to one number (a per-axis or
per-joint metric by its largest component: ``max_error`` is max_i MAX|e_i| of a run), then over
the plants that ended ok by STAT: ``mean``, ``median``, ``min``, ``max`` or ``qP`` (the P-th
percentile, ``q95``; numpy's linear interpolation).  Without STAT an objective takes the worst
plant (``max`` when minimised, ``min`` when maximised) and a bound its own side (``max`` for an
upper bound, ``min`` for a lower one).  A run that did not end ok has no value (its metrics
cover a truncated run or none): ``ok_rate`` counts it, so keep ``ok_rate`` first.  With no plant
ok a statistic is undefined (NaN) and ranks worst.

**Priority.**  Objectives are listed in order of priority.  The exact order is the tuple key
:meth:`Objectives.key` (each objective oriented to be minimised, compared left to right): the
best trial is chosen by it.  A single-objective sampler is given the scalar

    s = sum_i R^-(i-1) u_i,   R = max(N + 1, 1000),

with u_i in [0, 1] objective i oriented to be minimised: ``1 - r`` or ``r`` for a rate r (ok
rate), and ``1/2 + arctan((x - x_ref)/|x_ref|)/pi`` (sign flipped when maximised) for a metric,
x_ref its value with the config's own gains (u = 1/2 there, 1 for NaN).  The tail
sum_{i>1} R^-(i-1) u_i is below 1/(R - 1) <= 1/N, the smallest step of an ok rate over N plants,
so a higher ok rate first always wins, exactly; a continuous objective before the last wins
when its u differs by more than about 1/R (1e-3 at least).

**Constraints** ``{STATISTIC: bound}`` give g = statistic - max (or min - statistic), feasible
when g <= 0 (NaN: infeasible, +inf).  TPE and NSGA-II receive g (Optuna's constraints, which
prefer feasible trials and then the smaller violation); random and CMA-ES get the penalty
``s = R/(R-1) + v/(1 + v)``, v the sum of the positive g: above every feasible s, smaller for
a smaller violation.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from udetask.campaign.planning import METRICS
from udetask.config import TuneBound, TuneObjective
from udetask.errors import ConfigError

OK_RATE = "ok_rate"
_STAT = re.compile(r"^(mean|median|min|max|q(\d+(?:\.\d+)?))$")


@dataclass(frozen=True)
class Statistic:
    """One number of a trial: ``ok_rate`` or a statistic over the plants of a metric."""

    text: str
    metric: str
    stat: str = ""          # mean, median, min, max or q; "" for ok_rate
    percentile: float = 0.0

    @property
    def is_rate(self) -> bool:
        """A share in [0, 1] (ok_rate)."""
        return self.metric == OK_RATE

    def of(self, rows: Sequence[dict[str, Any]]) -> float:
        """The statistic over ``rows`` (one row per plant); NaN when undefined."""
        if not rows:
            return math.nan
        ok = [r for r in rows if r.get("status") == "ok"]
        if self.is_rate:
            return len(ok) / len(rows)
        values = np.array([run_value(r, self.metric) for r in ok], float)
        values = values[np.isfinite(values)]
        if values.size == 0:
            return math.nan
        if self.stat == "q":
            return float(np.percentile(values, self.percentile))
        return float(getattr(np, self.stat)(values))


def run_value(row: dict[str, Any], metric: str) -> float:
    """One run's ``metric``: the column itself, or the largest of its per-axis / per-joint
    columns (``max_error_x``, ``max_error_z`` -> their max); NaN when the row has none."""
    if metric in row:
        value = row[metric]
        return float(value) if isinstance(value, (int, float)) and value is not None \
            else math.nan
    parts = [v for k, v in row.items() if k.startswith(metric + "_")
             and isinstance(v, (int, float)) and v is not None]
    return float(max(parts)) if parts else math.nan


def statistic(text: str, field: str, default: str) -> Statistic:
    """Parse ``ok_rate`` or ``METRIC[.STAT]`` (``default`` STAT when omitted); a
    :class:`ConfigError` naming ``field`` for an unknown metric or statistic."""
    text = str(text).strip()
    if text == OK_RATE:
        return Statistic(text, OK_RATE)
    metric, _, stat = text.partition(".")
    if metric not in METRICS:
        names = [OK_RATE, *METRICS]
        close = difflib.get_close_matches(metric, names, n=1, cutoff=0.5)
        hint = f"did you mean {close[0]!r}?" if close else "choose ok_rate or one of " + \
            ", ".join(METRICS)
        raise ConfigError(field, f"{metric!r} is not a metric; {hint}")
    stat = stat or default
    m = _STAT.match(stat)
    if m is None:
        raise ConfigError(field, f"{stat!r} is not a statistic over the plants; use mean, "
                          "median, min, max or qP (a percentile, e.g. max_error.q95)")
    percentile = float(m.group(2)) if m.group(2) else 0.0
    if m.group(2) and not 0 <= percentile <= 100:
        raise ConfigError(field, f"q{m.group(2)}: a percentile is between q0 and q100")
    return Statistic(text, metric, "q" if m.group(2) else stat, percentile)


@dataclass(frozen=True)
class Objective:
    """A statistic and its direction."""

    statistic: Statistic
    maximize: bool

    @property
    def text(self) -> str:
        return self.statistic.text

    @property
    def direction(self) -> str:
        return "maximize" if self.maximize else "minimize"

    def oriented(self, value: float) -> float:
        """The value to minimise: -value when maximised; NaN -> +inf (worst)."""
        if math.isnan(value):
            return math.inf
        return -value if self.maximize else value

    def squashed(self, value: float, reference: float) -> float:
        """u in [0, 1] (smaller is better), see the module's docstring."""
        if math.isnan(value):
            return 1.0
        if self.statistic.is_rate:
            return 1.0 - value if self.maximize else value
        if math.isinf(value):
            return 1.0 if (value > 0) != self.maximize else 0.0
        scale = abs(reference) if math.isfinite(reference) and reference != 0 else 1.0
        ref = reference if math.isfinite(reference) else 0.0
        u = 0.5 + math.atan((value - ref) / scale) / math.pi
        return 1.0 - u if self.maximize else u


@dataclass(frozen=True)
class Constraint:
    """A statistic with a lower and/or upper bound."""

    statistic: Statistic
    low: float | None
    high: float | None

    @property
    def text(self) -> str:
        return self.statistic.text

    def violation(self, value: float) -> float:
        """g: positive when violated (by how much), <= 0 when met; +inf for NaN."""
        if math.isnan(value):
            return math.inf
        gs = []
        if self.high is not None:
            gs.append(value - self.high)
        if self.low is not None:
            gs.append(self.low - value)
        return max(gs)


def objectives_of(items: Sequence[TuneObjective]) -> list[Objective]:
    """The tune section's objectives, parsed (errors name ``tune.objective[i]``)."""
    out = []
    for i, item in enumerate(items):
        maximize = item.direction == "maximize"
        field = f"tune.objective[{i}].{item.direction}"
        out.append(Objective(statistic(item.metric, field, "min" if maximize else "max"),
                             maximize))
        if out[-1].text in [o.text for o in out[:-1]]:
            raise ConfigError(field, f"{out[-1].text!r} is listed twice; give each objective "
                              "once")
    return out


def constraints_of(items: dict[str, TuneBound]) -> list[Constraint]:
    """The tune section's constraints, parsed (errors name ``tune.constraints.KEY``)."""
    out = []
    for key, bound in items.items():
        default = "max" if bound.max is not None else "min"
        out.append(Constraint(statistic(key, f"tune.constraints.{key}", default), bound.min,
                              bound.max))
    return out


@dataclass(frozen=True)
class Judgement:
    """A trial's objectives and constraints, evaluated on its plants."""

    values: dict[str, float]          # every objective's statistic, by its text
    violations: dict[str, float]      # every constraint's g, by its text
    plants: int
    ok: int

    @property
    def feasible(self) -> bool:
        return all(g <= 0 for g in self.violations.values())

    def to_json(self) -> dict[str, Any]:
        return {"values": self.values, "violations": self.violations, "plants": self.plants,
                "ok": self.ok}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Judgement:
        return cls({k: float(v) for k, v in data["values"].items()},
                   {k: float(v) for k, v in data["violations"].items()},
                   int(data["plants"]), int(data["ok"]))


@dataclass(frozen=True)
class Objectives:
    """The objectives in priority order and the constraints."""

    items: tuple[Objective, ...]
    constraints: tuple[Constraint, ...]

    def judge(self, rows: Sequence[dict[str, Any]]) -> Judgement:
        """Every objective and constraint over the plants ``rows``."""
        values = {o.text: o.statistic.of(rows) for o in self.items}
        violations = {c.text: c.violation(c.statistic.of(rows)) for c in self.constraints}
        ok = sum(r.get("status") == "ok" for r in rows)
        return Judgement(values, violations, len(rows), ok)

    def key(self, j: Judgement) -> tuple[float, ...]:
        """The exact priority order (smaller is better): feasibility first (0, or the
        violation), then each objective oriented to be minimised."""
        violation = sum(max(g, 0.0) for g in j.violations.values())
        return (violation, *(o.oriented(j.values[o.text]) for o in self.items))

    @staticmethod
    def radix(plants: int) -> float:
        """R = max(N + 1, 1000) of the scalarisation."""
        return float(max(plants + 1, 1000))

    def scalar(self, j: Judgement, reference: dict[str, float], plants: int,
               penalty: bool) -> float:
        """The scalarisation s (to minimise) of the module's docstring; with ``penalty`` an
        infeasible trial gets R/(R-1) + v/(1+v) (for samplers without constraints)."""
        R = self.radix(plants)
        s = sum(R ** -i * o.squashed(j.values[o.text], reference.get(o.text, math.nan))
                for i, o in enumerate(self.items))
        if penalty and not j.feasible:
            v = sum(max(g, 0.0) for g in j.violations.values())
            s = R / (R - 1) + (1.0 if math.isinf(v) else v / (1 + v))
        return s

    def raw(self, j: Judgement) -> list[float]:
        """The objective values for a multi-objective study (NaN as the worst: +-inf)."""
        out = []
        for o in self.items:
            v = j.values[o.text]
            out.append((-math.inf if o.maximize else math.inf) if math.isnan(v) else v)
        return out


def ok_rate_bound(ok: int, done: int, plants: int) -> float:
    """The highest ok rate a trial can still reach with ``ok`` of ``done`` plants ok and
    ``plants - done`` to go: (ok + plants - done) / plants."""
    return (ok + plants - done) / plants
