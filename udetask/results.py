"""A run's sampled time series, its status and its metrics, travelling together.

Rows are the log samples (every ``log_interval`` from t = 0); a run that stops early between
two samples (singular, constraint violated) ends with one more row: the state it stopped at.

Columns (each a block of named columns ``name_1 .. name_k`` in ``timeseries.csv``):
t; q, dq (joint angles unwrapped, velocities); y, yd (task output and desired output, relative
to the task origin); bound_lower = -F_i1, bound_upper = F_i2; tau_cmd, tau_applied (commanded τ
and U(τ)); Dx, the true lumped disturbance D_x = J^{+T}(M0 q̈ + C0 q̇ + G0 - U(τ)) of eqs. (3)
and (5) computed from the true plant's acceleration; sigma_min of J; then the controller's own
signals (the UDE's D_hat, η1, η2, α1, ...).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from udetask.controllers.base import Controller, ControlOutput
    from udetask.references import ReferenceSample
    from udetask.robot import Robot, TaskTerms
    from udetask.sim import SimulationOptions

@dataclass
class SimResult:
    """Time series of one run (``series[name]`` is (samples, width)), status and metadata."""

    time: np.ndarray
    series: dict[str, np.ndarray]
    torque_limit: np.ndarray
    axis_names: list[str]
    joint_names: list[str]
    controller: str
    status: str = "ok"
    reason: str = ""
    t_end: float = 0.0
    wall_time_s: float = 0.0
    max_error_after: float = 2.0
    meta: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------- filling
    @classmethod
    def allocate(cls, samples: int, robot: Robot, ctrl: Controller, torque_limit: np.ndarray,
                 options: SimulationOptions) -> SimResult:
        """Preallocate every column for ``samples`` rows."""
        n, m = robot.n, robot.m
        widths = {"q": n, "dq": n, "y": m, "yd": m, "bound_lower": m, "bound_upper": m,
                  "tau_cmd": n, "tau_applied": n, "Dx": m, "sigma_min": 1}
        widths.update(ctrl.signal_names())
        series = {k: np.full((samples, w), np.nan) for k, w in widths.items()}
        joint_names = [nm for nm in robot.model.names[1:]]
        return cls(np.full(samples, np.nan), series, np.asarray(torque_limit, float),
                   list(robot.axis_names), joint_names, ctrl.name,
                   meta={"dt": options.dt, "log_interval": options.log_interval,
                         "duration": options.duration})

    def record(self, i: int, t: float, robot: Robot, terms: TaskTerms, ref: ReferenceSample,
               out: ControlOutput, applied: np.ndarray, accel: np.ndarray,
               disturbance: np.ndarray) -> None:
        """Store row ``i`` from one stage evaluation."""
        s = self.series
        self.time[i] = t
        s["q"][i] = robot.joint_angles(terms.q)
        s["dq"][i] = terms.v
        s["y"][i] = terms.x
        s["yd"][i] = ref.yd
        s["bound_lower"][i] = -ref.lower
        s["bound_upper"][i] = ref.upper
        s["tau_cmd"][i] = out.torque
        s["tau_applied"][i] = applied
        lumped = terms.M @ accel + terms.Cv + terms.g - applied          # D of eq. (3)
        s["Dx"][i] = terms.force_map @ lumped                             # D_x of eq. (5)
        s["sigma_min"][i] = terms.sigma_min
        if out.signals:
            for k, val in out.signals.items():
                if k in s:
                    s[k][i] = val

    def finish(self, samples: int, status: str, reason: str, t_end: float, wall: float) -> None:
        """Trim to the rows actually filled and set the status."""
        self.time = self.time[:samples]
        self.series = {k: v[:samples] for k, v in self.series.items()}
        if samples > 1:
            self.series["q"] = np.unwrap(self.series["q"], axis=0)
        self.status, self.reason, self.t_end, self.wall_time_s = status, reason, t_end, wall

    # ------------------------------------------------------------- metrics
    @property
    def error(self) -> np.ndarray:
        """Tracking error e3 = y - y_d (section 4.1), (samples, m)."""
        return self.series["y"] - self.series["yd"]

    def metrics(self) -> dict[str, Any]:
        """Table III's RMS and MAX per axis and the checks the paper's claims rest on.

        RMS is over every sample from t = 0 (the 0.01 s grid: 2001 samples for 20 s, see the
        README on the paper's N = 5001); MAX is over t > ``max_error_after``.
        """
        e = self.error
        s = self.series
        late = self.time > self.max_error_after
        margin = np.minimum(s["y"] - s["bound_lower"], s["bound_upper"] - s["y"])
        cmd, app = np.abs(s["tau_cmd"]), np.abs(s["tau_applied"])

        def col(a: np.ndarray) -> list[float]:
            return [float(x) for x in a]

        empty = e.shape[0] == 0
        out: dict[str, Any] = {
            "status": self.status,
            "reason": self.reason,
            "controller": self.controller,
            "t_end": self.t_end,
            "samples": int(e.shape[0]),
            "rms_error": col(np.sqrt(np.mean(e**2, axis=0))) if not empty else [],
            "max_error": col(np.max(np.abs(e[late]), axis=0)) if late.any() else
            [float("nan")] * e.shape[1],
            "max_error_after": self.max_error_after,
            "constraint_violations": int(np.sum(np.any(margin < 0, axis=1))),
            "min_constraint_margin": float(np.min(margin)) if not empty else float("nan"),
            "tau_commanded_max": col(np.max(cmd, axis=0)) if not empty else [],
            "tau_applied_max": col(np.max(app, axis=0)) if not empty else [],
            "torque_limit": col(self.torque_limit),
            "saturated_fraction": col(np.mean(cmd >= self.torque_limit, axis=0))
            if not empty else [],
            "wall_time_s": self.wall_time_s,
            "axes": self.axis_names,
            "joints": self.joint_names,
        }
        if "D_hat" in s and not empty:
            d_err = s["D_hat"] - s["Dx"]
            out["disturbance_estimate_rms_error"] = col(np.sqrt(np.mean(d_err[late] ** 2, axis=0))
                                                        ) if late.any() else []
            out["disturbance_rms"] = col(np.sqrt(np.mean(s["Dx"][late] ** 2, axis=0))
                                         ) if late.any() else []
        out.update(self.meta)
        return out

    # ------------------------------------------------------------- files
    def columns(self) -> tuple[list[str], np.ndarray]:
        """Header and table of ``timeseries.csv``."""
        names = ["t"]
        blocks = [self.time[:, None]]
        for k, v in self.series.items():
            names += [f"{k}_{i + 1}" for i in range(v.shape[1])]
            blocks.append(v)
        return names, np.hstack(blocks)

    @classmethod
    def load(cls, folder: str | Path) -> SimResult:
        """Read a results folder written by :func:`write_run`."""
        folder = Path(folder)
        metrics = json.loads((folder / "metrics.json").read_text())
        with open(folder / "timeseries.csv") as fh:
            header = fh.readline().strip().split(",")
        table = np.loadtxt(folder / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
        series: dict[str, list[int]] = {}
        for j, name in enumerate(header[1:], start=1):
            base = name.rsplit("_", 1)[0]
            series.setdefault(base, []).append(j)
        meta_keys = ("dt", "log_interval", "duration")
        res = cls(table[:, 0], {k: table[:, idx] for k, idx in series.items()},
                  np.asarray(metrics.get("torque_limit", []), float), metrics.get("axes", []),
                  metrics.get("joints", []), metrics.get("controller", ""),
                  metrics["status"], metrics["reason"], metrics["t_end"],
                  metrics["wall_time_s"], metrics.get("max_error_after", 2.0),
                  {k: metrics[k] for k in meta_keys if k in metrics})
        return res


def _clean(obj: Any) -> Any:
    """NaN and inf become null so metrics.json is strict JSON."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


@contextlib.contextmanager
def atomic_folder(folder: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary sibling of ``folder`` to fill; on success it replaces ``folder``.

    A reader sees either no ``folder`` or a complete one; on an error (or Ctrl-C) the
    temporary folder is removed.  An existing ``folder`` is replaced only with ``force``.
    """
    from udetask.errors import ConfigError

    folder = Path(folder)
    if folder.exists() and not force:
        raise ConfigError("--out", f"{str(folder)!r} already exists; pass --force to replace "
                          "it or choose another --out")
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.partial-", dir=folder.parent))
    try:
        yield tmp
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_run(folder: str | Path, result: SimResult, config: dict[str, Any], *,
              force: bool = False, extra: dict[str, Any] | None = None) -> Path:
    """Write ``metrics.json``, ``timeseries.csv`` and ``config.yaml`` into ``folder`` atomically.

    Everything goes into a temporary sibling folder first, which is renamed into place once
    complete: ``folder`` either holds a whole consistent set or does not exist.  An existing
    ``folder`` is replaced only with ``force``.
    """
    import yaml

    with atomic_folder(folder, force) as tmp:
        names, table = result.columns()
        np.savetxt(tmp / "timeseries.csv", table, delimiter=",", header=",".join(names),
                   comments="", fmt="%.10g")
        (tmp / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        metrics = result.metrics()
        if extra:
            metrics.update(extra)
        (tmp / "metrics.json").write_text(json.dumps(_clean(metrics), indent=2,
                                                     default=_json_default, allow_nan=False))
    return Path(folder)
