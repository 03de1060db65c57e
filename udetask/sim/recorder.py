"""The loop's recorder: log samples into preallocated columns, then hand over a
:class:`~udetask.results.SimResult`."""

from __future__ import annotations

import numpy as np

from udetask.controllers.base import Controller, ControlOutput
from udetask.errors import ContractError
from udetask.plant.base import Plant
from udetask.references import ReferenceSample
from udetask.results.result import SimResult
from udetask.robot.model import Robot
from udetask.robot.task_space import TaskTerms
from udetask.sim.settings import SimulationSettings


class Recorder:
    """Rows of one run (:mod:`udetask.results.result` lists the columns), the exact peaks
    the step checks update in place, and the run's warnings."""

    def __init__(self, samples: int, robot: Robot, controller: Controller, plant: Plant,
                 settings: SimulationSettings, max_error_after: float) -> None:
        n, m = robot.n, robot.m
        widths = {"q": n, "dq": n, "y": m, "yd": m, "bound_lower": m, "bound_upper": m,
                  "tau_cmd": n, "tau_applied": n, "Dx": m, "sigma_min": 1}
        signals = controller.signal_names()
        clash = sorted(set(signals) & set(widths))
        if clash:
            raise ContractError(f"controller {controller.name!r} declares signals named like "
                                f"core columns: {', '.join(clash)}")
        widths.update(signals)
        self.signals = signals
        self.series = {k: np.full((samples, w), np.nan) for k, w in widths.items()}
        self.time = np.full(samples, np.nan)
        self.rows = 0
        self.robot, self.controller, self.plant = robot, controller, plant
        self.settings, self.max_error_after = settings, max_error_after
        self.peak_commanded = np.zeros(n)
        self.peak_applied = np.zeros(n)
        self.saturated_steps = np.zeros(n, dtype=np.int64)
        self.steps = 0
        self.warnings: list[str] = []
        self._warned: set[str] = set()

    def warn(self, key: str, text: str) -> None:
        """Record warning ``text`` once per ``key``."""
        if key not in self._warned:
            self._warned.add(key)
            self.warnings.append(text)

    def record(self, t: float, terms: TaskTerms, ref: ReferenceSample, out: ControlOutput,
               applied: np.ndarray, accel: np.ndarray, disturbance: np.ndarray) -> None:
        """Store the next row from one stage evaluation."""
        i = self.rows
        s = self.series
        self.time[i] = t
        s["q"][i] = self.robot.joint_angles(terms.q)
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
        for k, val in (out.signals or {}).items():
            if k not in self.signals:
                raise ContractError(f"controller {self.controller.name!r} returned the signal "
                                    f"{k!r}, which its signal_blocks do not declare (declared: "
                                    f"{', '.join(self.signals) or 'none'})")
            s[k][i] = val
        self.rows += 1

    def result(self, status: str, reason: str, t_end: float, wall: float) -> SimResult:
        """The recorded rows as a :class:`SimResult`."""
        rows = self.rows
        series = {k: v[:rows] for k, v in self.series.items()}
        if rows > 1:
            series["q"] = np.unwrap(series["q"], axis=0)
        ctrl, st = self.controller, self.settings
        steps = max(self.steps, 1)
        peaks = {"tau_commanded_max": self.peak_commanded.copy(),
                 "tau_applied_max": self.peak_applied.copy(),
                 "saturated_fraction": self.saturated_steps / steps} if self.steps else {}
        return SimResult(
            time=self.time[:rows], series=series, axis_names=list(self.robot.axis_names),
            joint_names=list(self.robot.model.names[1:]),
            torque_limit=self.plant.torque_limit.copy(), controller=ctrl.name,
            controller_label=ctrl.label or ctrl.name, controller_color=ctrl.color,
            status=status, reason=reason, t_end=t_end, wall_time_s=wall,
            settings={"dt": st.dt, "log_interval": st.log_interval, "duration": st.duration,
                      "max_error_after": self.max_error_after},
            peaks=peaks, warnings=list(self.warnings))
