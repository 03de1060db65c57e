"""A run's metrics: Table III's RMS and MAX per axis and the checks the paper's claims rest on.

RMS is over every logged sample from t = 0 (the 0.01 s grid: 2001 samples for 20 s; see the
README on the paper's N = 5001); MAX is over t > ``max_error_after``.  Peak torques and the
saturated share are exact: they are taken at every integration step, not at log samples.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

Vector = tuple[float, ...]

#: every status a run can end with (``metrics.json``'s ``status``); only ``ok`` is a success
STATUSES = ("ok", "constraint_violated", "joint_limit_exceeded", "joint_limit", "diverged",
            "singular", "inaccurate", "infeasible", "interrupted", "plugin_error")
#: the statuses of runs that went on to their whole duration (their metrics cover it)
RAN_TO_THE_END = ("ok", "constraint_violated", "joint_limit_exceeded")


@dataclass(frozen=True)
class RunMetrics:
    """The metrics of one run (``metrics.json``)."""

    status: str
    reason: str
    controller: str
    t_end: float
    samples: int
    rms_error: Vector
    max_error: Vector
    max_error_after: float
    constraint_violations: int
    min_constraint_margin: float          # over every integration step (the log's if absent)
    tau_commanded_max: Vector
    tau_applied_max: Vector
    torque_limit: Vector
    saturated_fraction: Vector
    wall_time_s: float
    axes: tuple[str, ...]
    joints: tuple[str, ...]
    dt: float
    log_interval: float
    duration: float
    warnings: tuple[str, ...] = ()
    disturbance_estimate_rms_error: Vector | None = None
    disturbance_rms: Vector | None = None
    joint_limit_violations: dict[str, Any] = field(default_factory=dict)
    accuracy: dict[str, Any] = field(default_factory=dict)
    engine: str = "compiled"      # the loop that computed the run (udetask has one: compiled)
    law: str = "compiled"         # where the control law ran: "compiled" or "python" (a plugin)
    control: dict[str, Any] = field(default_factory=dict)   # continuous or sampled-data
    min_constraint_margin_time: float = math.nan   # when the smallest margin was taken
    extra: dict[str, Any] = field(default_factory=dict)

    def joint_limit_samples(self, kind: str = "position") -> int:
        """Log samples beyond the URDF's ``position`` or ``velocity`` limits."""
        return int(self.joint_limit_violations.get(kind, {}).get("samples", 0) or 0)

    @property
    def ok(self) -> bool:
        """True when the run ended ``ok``."""
        return self.status == "ok"

    @property
    def ran_its_duration(self) -> bool:
        """True when the run reached the end of its duration with a status that lets it
        (``ok``, or counted violations of the box or a joint limit): a run stopped earlier,
        by the UDE's barrier at the box say, has its RMS over a prefix only."""
        return self.status in RAN_TO_THE_END and self.t_end >= self.duration - 0.5 * self.dt

    def to_json(self) -> dict[str, Any]:
        """Plain JSON data: tuples become lists, NaN and inf become null; ``extra`` (versions,
        the config file) is merged in."""
        data = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        data.update(self.extra)
        return _plain(data)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunMetrics:
        """Read :meth:`to_json`'s output back (null stands for NaN); unknown keys go to
        ``extra``."""
        names = {f.name for f in fields(cls)} - {"extra"}
        vectors = {"rms_error", "max_error", "tau_commanded_max", "tau_applied_max",
                   "torque_limit", "saturated_fraction", "disturbance_estimate_rms_error",
                   "disturbance_rms"}
        kwargs: dict[str, Any] = {}
        for k in names & set(data):
            v = data[k]
            if k in vectors and v is not None:
                v = tuple(math.nan if x is None else float(x) for x in v)
            elif k in ("axes", "joints", "warnings"):
                v = tuple(v)
            elif v is None and k in ("t_end", "min_constraint_margin",
                                     "min_constraint_margin_time", "wall_time_s",
                                     "max_error_after", "dt", "log_interval", "duration"):
                v = math.nan
            kwargs[k] = v
        missing = names - set(kwargs) - {"warnings", "disturbance_estimate_rms_error",
                                         "disturbance_rms", "joint_limit_violations",
                                         "accuracy", "engine", "law", "control",
                                         "min_constraint_margin_time"}
        if missing:
            raise KeyError(", ".join(sorted(missing)))
        return cls(**kwargs, extra={k: v for k, v in data.items() if k not in names})

    def replace(self, **changes: Any) -> RunMetrics:
        """A copy with some fields changed."""
        return type(self)(**{**asdict(self), **changes})


def _plain(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return _plain(obj.item())
    return obj


def plain_json(obj: Any) -> Any:
    """Any nesting of dicts, lists, numpy values as strict JSON data (NaN/inf -> null)."""
    return _plain(obj)
