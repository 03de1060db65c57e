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

#: rows per block of the metrics pass
METRICS_BLOCK = 1 << 16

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
    ``joint_limits`` holds the URDF's ``lower``, ``upper`` (position) and ``velocity`` limits
    per joint (±inf where none); ``limit_steps`` what the loop counted at every step.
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
    joint_limits: dict[str, np.ndarray] = field(default_factory=dict)
    limit_steps: dict[str, float] = field(default_factory=dict)
    joint_units: list[str] = field(default_factory=list)   # "rad" or "m" per joint
    accuracy: dict[str, float] = field(default_factory=dict)
    engine: str = "compiled"        # the loop that computed it (udetask has one: compiled)
    law: str = "compiled"           # where the control law ran: "compiled" or "python"
    control: dict[str, object] = field(default_factory=dict)   # continuous, or sampled with
    # its period, delay, noise and quantisation (udetask.settings.ControlSettings)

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
        """Table III's RMS and MAX per axis and the constraint, saturation and UDE checks.

        Computed in one pass over blocks of :data:`METRICS_BLOCK` rows, so a long run's
        metrics need no copy of its whole series.
        """
        s = self.series
        m = s["y"].shape[1]
        n = s["tau_cmd"].shape[1]
        rows = int(self.time.shape[0])
        after = self.max_error_after
        limit = self.torque_limit
        sq = np.zeros(m)
        mx = np.full(m, -np.inf)
        late_rows = 0
        violations = 0
        min_margin = np.inf
        cmd_peak = np.zeros(n)
        app_peak = np.zeros(n)
        saturated = np.zeros(n)
        ude = "D_hat" in s
        d_sq = np.zeros(m)
        dx_sq = np.zeros(m)
        for start in range(0, rows, METRICS_BLOCK):
            blk = slice(start, min(start + METRICS_BLOCK, rows))
            y = s["y"][blk]
            e = y - s["yd"][blk]
            sq += np.sum(e**2, axis=0)
            late = self.time[blk] > after
            late_rows += int(np.count_nonzero(late))
            if late.any():
                mx = np.maximum(mx, np.max(np.abs(e[late]), axis=0))
                if ude:
                    d_sq += np.sum((s["D_hat"][blk][late] - s["Dx"][blk][late]) ** 2, axis=0)
                    dx_sq += np.sum(s["Dx"][blk][late] ** 2, axis=0)
            margin = np.minimum(y - s["bound_lower"][blk], s["bound_upper"][blk] - y)
            violations += int(np.sum(np.any(margin < 0, axis=1)))
            min_margin = min(min_margin, float(np.min(margin)))
            cmd = np.abs(s["tau_cmd"][blk])
            cmd_peak = np.maximum(cmd_peak, np.max(cmd, axis=0))
            app_peak = np.maximum(app_peak, np.max(np.abs(s["tau_applied"][blk]), axis=0))
            saturated += np.sum(cmd >= limit, axis=0)
        nan_m = (float("nan"),) * m

        def vec(a: np.ndarray) -> tuple[float, ...]:
            return tuple(float(x) for x in a)

        def peak(name: str, from_samples: np.ndarray) -> tuple[float, ...]:
            if name in self.peaks:
                return vec(self.peaks[name])
            return vec(from_samples) if rows else (float("nan"),) * n

        limits = self._joint_limit_violations()
        d_err = d_rms = None
        if ude:
            d_err = vec(np.sqrt(d_sq / late_rows)) if late_rows else nan_m
            d_rms = vec(np.sqrt(dx_sq / late_rows)) if late_rows else nan_m
        return RunMetrics(
            status=self.status,
            reason=self.reason,
            controller=self.controller,
            t_end=float(self.t_end),
            samples=rows,
            rms_error=vec(np.sqrt(sq / rows)) if rows else nan_m,
            max_error=vec(mx) if late_rows else nan_m,
            max_error_after=after,
            constraint_violations=violations,
            min_constraint_margin=(float(self.peaks["min_constraint_margin"][0])
                                   if "min_constraint_margin" in self.peaks
                                   else min_margin if rows else float("nan")),
            min_constraint_margin_time=(float(self.peaks["min_constraint_margin_time"][0])
                                        if "min_constraint_margin_time" in self.peaks
                                        else float("nan")),
            tau_commanded_max=peak("tau_commanded_max", cmd_peak),
            tau_applied_max=peak("tau_applied_max", app_peak),
            torque_limit=vec(limit),
            saturated_fraction=peak("saturated_fraction", saturated / max(rows, 1)),
            wall_time_s=float(self.wall_time_s),
            axes=tuple(self.axis_names),
            joints=tuple(self.joint_names),
            dt=float(self.settings.get("dt", float("nan"))),
            log_interval=float(self.settings.get("log_interval", float("nan"))),
            duration=float(self.settings.get("duration", float("nan"))),
            warnings=tuple(self.warnings),
            disturbance_estimate_rms_error=d_err,
            disturbance_rms=d_rms,
            joint_limit_violations=limits,
            accuracy=dict(self.accuracy),
            engine=self.engine,
            law=self.law,
            control=dict(self.control) or {"mode": "continuous"},
        )

    def _joint_limit_violations(self) -> dict[str, dict[str, object]]:
        """Log samples beyond the URDF's position and velocity limits, with the worst joint
        and excess over every integration step (when the loop counted them)."""
        out: dict[str, dict[str, object]] = {}
        lim = self.joint_limits
        if not lim:
            return out
        rows = int(self.time.shape[0])
        checks = {"position": ("q", lambda a: np.maximum(lim["lower"] - a, a - lim["upper"])),
                  "velocity": ("dq", lambda a: np.abs(a) - lim["velocity"])}
        for kind, (column, excess_of) in checks.items():
            samples, worst, joint = 0, 0.0, -1
            for start in range(0, rows, METRICS_BLOCK):
                excess = excess_of(self.series[column][start: start + METRICS_BLOCK])
                bad = np.any(excess > 0, axis=1)
                samples += int(np.count_nonzero(bad))
                if bad.any():
                    k = np.unravel_index(np.argmax(excess), excess.shape)
                    if excess[k] > worst:
                        worst, joint = float(excess[k]), int(k[1])
            steps = self.limit_steps.get(f"{kind}_steps")
            value = at = None
            if steps is not None and self.limit_steps.get(f"{kind}_worst_excess", 0) >= worst \
                    and self.limit_steps.get(f"{kind}_worst_excess", 0) > 0:
                worst = float(self.limit_steps[f"{kind}_worst_excess"])
                joint = int(self.limit_steps[f"{kind}_worst_joint"])
                value = self.limit_steps.get(f"{kind}_worst_value")
                at = self.limit_steps.get(f"{kind}_worst_time")
            dt = self.settings.get("dt")
            entry: dict[str, object] = {
                "samples": samples, "steps": None if steps is None else int(steps),
                "worst_joint": self.joint_names[joint] if joint >= 0 else None,
                "worst_excess": worst}
            if value is not None:
                entry.update(worst_value=float(value), worst_time=float(at))
            if steps is not None and dt is not None:
                entry["time_beyond_s"] = float(steps) * float(dt)
            if self.joint_units and joint >= 0:
                unit = self.joint_units[joint]
                entry["unit"] = unit if kind == "position" else f"{unit}/s"
            out[kind] = entry
        return out

    def row_blocks(self, rows: int = 1 << 16):
        """(header, block) pairs of ``timeseries.csv``'s table, ``rows`` rows at a time (the
        header comes with the first block only), without a copy of the whole series."""
        names = ["t"]
        for k, v in self.series.items():
            names += [f"{k}_{i + 1}" for i in range(v.shape[1])]
        total = int(self.time.shape[0])
        if total == 0:
            yield names, np.zeros((0, len(names)))
            return
        for start in range(0, total, rows):
            blk = slice(start, min(start + rows, total))
            yield (names if start == 0 else None), np.hstack(
                [self.time[blk, None], *[v[blk] for v in self.series.values()]])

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
