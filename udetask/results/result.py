"""A run's sampled time series, its status and its settings, as plain data.

Rows are the log samples (every ``log_interval`` from t = 0); a run that stops early between
two samples ends with one more row: the state it stopped at.

Columns (each a block of named columns ``name_1 .. name_k`` in ``timeseries.csv``):
t; q, dq (joint angles unwrapped, velocities); y, yd (task output and desired output, relative
to the task origin); bound_lower = -F_i1, bound_upper = F_i2; tau_cmd, tau_applied (commanded τ
and U(τ)); Dx, the true lumped disturbance D_x = J^{+T}(M0 q̈ + C0 q̇ + G0 - U(τ)) of eqs. (3)
and (5) computed from the true plant's acceleration; sigma_min of J; then the controller's own
signals (the UDE's D_hat, η1, η2, α1, ...).

Nothing here knows the simulation loop or the controllers: the loop fills a
:class:`SimResult`, and anything (metrics, figures, the browser view, files) reads it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from udetask.results.metrics import RunMetrics

#: the columns every run has, in order, before the controller's signals
CORE_COLUMNS = ("q", "dq", "y", "yd", "bound_lower", "bound_upper", "tau_cmd", "tau_applied",
                "Dx", "sigma_min")


@dataclass
class SimResult:
    """Time series of one run (``series[name]`` is (samples, width)), status and settings.

    ``peaks`` holds what is taken at every integration step rather than at log samples:
    ``tau_commanded_max``, ``tau_applied_max`` (per joint) and ``saturated_fraction`` (share of
    steps with |τ_i| >= U_m,i).  ``settings`` holds dt, log_interval, duration and
    max_error_after.  ``warnings`` are one-line strings (a damped inverse, ...).
    """

    time: np.ndarray
    series: dict[str, np.ndarray]
    axis_names: list[str]
    joint_names: list[str]
    torque_limit: np.ndarray
    controller: str
    controller_label: str = ""
    controller_color: str = ""
    status: str = "ok"
    reason: str = ""
    t_end: float = 0.0
    wall_time_s: float = 0.0
    settings: dict[str, float] = field(default_factory=dict)
    peaks: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def max_error_after(self) -> float:
        """Where the MAX columns of Table III start, s."""
        return float(self.settings.get("max_error_after", 2.0))

    @property
    def label(self) -> str:
        """The controller's display name."""
        return self.controller_label or self.controller

    @property
    def error(self) -> np.ndarray:
        """Tracking error e3 = y - y_d (section 4.1), (samples, m)."""
        return self.series["y"] - self.series["yd"]

    # ------------------------------------------------------------------ metrics
    def metrics(self) -> RunMetrics:
        """Table III's RMS and MAX per axis and the constraint, saturation and UDE checks."""
        e = self.error
        s = self.series
        m = e.shape[1]
        late = self.time > self.max_error_after
        margin = np.minimum(s["y"] - s["bound_lower"], s["bound_upper"] - s["y"])
        empty = e.shape[0] == 0
        nan_m = (float("nan"),) * m

        def vec(a: np.ndarray) -> tuple[float, ...]:
            return tuple(float(x) for x in a)

        def peak(name: str, column: str, reduce: Any) -> tuple[float, ...]:
            if name in self.peaks:
                return vec(self.peaks[name])
            if empty:
                return (float("nan"),) * s[column].shape[1]
            return vec(reduce(s[column]))

        d_err = d_rms = None
        if "D_hat" in s:
            if late.any():
                d_err = vec(np.sqrt(np.mean((s["D_hat"][late] - s["Dx"][late]) ** 2, axis=0)))
                d_rms = vec(np.sqrt(np.mean(s["Dx"][late] ** 2, axis=0)))
            else:
                d_err = d_rms = nan_m
        limit = self.torque_limit
        return RunMetrics(
            status=self.status,
            reason=self.reason,
            controller=self.controller,
            t_end=float(self.t_end),
            samples=int(e.shape[0]),
            rms_error=nan_m if empty else vec(np.sqrt(np.mean(e**2, axis=0))),
            max_error=vec(np.max(np.abs(e[late]), axis=0)) if late.any() else nan_m,
            max_error_after=self.max_error_after,
            constraint_violations=int(np.sum(np.any(margin < 0, axis=1))),
            min_constraint_margin=float("nan") if empty else float(np.min(margin)),
            tau_commanded_max=peak("tau_commanded_max", "tau_cmd",
                                   lambda a: np.max(np.abs(a), axis=0)),
            tau_applied_max=peak("tau_applied_max", "tau_applied",
                                 lambda a: np.max(np.abs(a), axis=0)),
            torque_limit=vec(limit),
            saturated_fraction=peak("saturated_fraction", "tau_cmd",
                                    lambda a: np.mean(np.abs(a) >= limit, axis=0)),
            wall_time_s=float(self.wall_time_s),
            axes=tuple(self.axis_names),
            joints=tuple(self.joint_names),
            dt=float(self.settings.get("dt", float("nan"))),
            log_interval=float(self.settings.get("log_interval", float("nan"))),
            duration=float(self.settings.get("duration", float("nan"))),
            warnings=tuple(self.warnings),
            disturbance_estimate_rms_error=d_err,
            disturbance_rms=d_rms,
        )

    # ------------------------------------------------------------------ tables
    def columns(self) -> tuple[list[str], np.ndarray]:
        """Header and table of ``timeseries.csv``."""
        names = ["t"]
        blocks = [self.time[:, None]]
        for k, v in self.series.items():
            names += [f"{k}_{i + 1}" for i in range(v.shape[1])]
            blocks.append(v)
        return names, np.hstack(blocks) if blocks else np.zeros((0, 1))

    def plot(self, folder: str | Path | None = None) -> dict[str, Any]:
        """This run's figures (outputs in their box, errors, torques, and the disturbance
        estimate when the controller has one), as matplotlib figures; with ``folder``, also
        written there as PNG.  Returns {title: figure}."""
        from udetask.results.plots import run_figures

        return run_figures({self.controller: self}, folder)
