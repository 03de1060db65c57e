"""The loop's recorder: log rows in chunks, then hand over a :class:`~udetask.results.SimResult`.

Memory stays flat with a run's duration: rows are gathered in a buffer of
:data:`CHUNK_ROWS` rows; a run whose whole log would exceed :data:`SPOOL_BYTES` streams the
full chunks to an anonymous temporary file (deleted by the system when the result is
released; ``UDETASK_SPOOL_DIR`` chooses its folder) and its result's series are read-only
memory maps of that file.  Shorter runs keep their rows in memory.  Joint angles are unwrapped
row by row, exactly as :func:`numpy.unwrap` would unwrap the whole column.
"""

from __future__ import annotations

import math
import os
import tempfile
from typing import IO

import numpy as np

from udetask.controllers.base import Controller, ControlOutput
from udetask.errors import ContractError
from udetask.plant.base import Plant
from udetask.references import ReferenceSample
from udetask.results.result import SimResult
from udetask.robot.model import Robot
from udetask.robot.task_space import TaskTerms
from udetask.settings import ControlSettings, SimulationSettings
from udetask.sim.stops import (
    JOINT_LIMIT_HINT,
    WORST_POSITION_EXCESS,
    WORST_VELOCITY_EXCESS,
    joint_limit_summary,
)

CHUNK_ROWS = 4096
SPOOL_BYTES = 64 << 20


class Recorder:
    """Rows of one run (:mod:`udetask.results.result` lists the columns), the exact peaks
    the step checks update in place, and the run's warnings."""

    def __init__(self, samples: int, robot: Robot, controller: Controller, plant: Plant,
                 settings: SimulationSettings, max_error_after: float,
                 chunk_rows: int | None = None, spool_bytes: int | None = None,
                 control: ControlSettings | None = None) -> None:
        n, m = robot.n, robot.m
        self.control = (control or ControlSettings()).describe(settings.dt)
        widths = {"q": n, "dq": n, "y": m, "yd": m, "bound_lower": m, "bound_upper": m,
                  "tau_cmd": n, "tau_applied": n, "Dx": m, "sigma_min": 1}
        signals = controller.signal_names()
        clash = sorted(set(signals) & set(widths))
        if clash:
            raise ContractError(f"controller {controller.name!r} declares signals named like "
                                f"core columns: {', '.join(clash)}")
        widths.update(signals)
        self.signals = signals
        self.widths = widths
        self.slices: dict[str, slice] = {}
        offset = 1                                   # column 0 is t
        for name, w in widths.items():
            self.slices[name] = slice(offset, offset + w)
            offset += w
        self.width = offset
        self.chunk_rows = max(1, int(CHUNK_ROWS if chunk_rows is None else chunk_rows))
        spool_bytes = SPOOL_BYTES if spool_bytes is None else spool_bytes
        self.buffer = np.full((self.chunk_rows, self.width), np.nan)
        self.filled = 0                              # rows in the buffer
        self.rows = 0                                # rows recorded in all
        self._chunks: list[np.ndarray] = []
        self._spool: IO[bytes] | None = None
        if samples * self.width * 8 > spool_bytes:
            self._spool = tempfile.TemporaryFile(prefix="udetask-log-",  # noqa: SIM115 (lives with the result)
                                                 dir=os.environ.get("UDETASK_SPOOL_DIR"))
        self.robot, self.controller, self.plant = robot, controller, plant
        self.settings, self.max_error_after = settings, max_error_after
        self.peak_commanded = np.zeros(n)
        self.peak_applied = np.zeros(n)
        self.saturated_steps = np.zeros(n, dtype=np.int64)
        self.steps = 0
        self.max_local_error = 0.0            # largest local-error estimate of a step, rad
        self.max_local_error_time = 0.0
        self.limit_worst = np.zeros(8)       # stops.WORST_*: the worst excess of each kind
        self.margin = np.array([np.inf, 0.0, 0.0])   # smallest box margin, its time and axis
        self.limit_steps = np.zeros(2, dtype=np.int64)   # steps beyond position, velocity
        self.warnings: list[str] = []
        self._warned: set[str] = set()
        self._last_angles: np.ndarray | None = None
        self._wrap = np.zeros(n)

    @property
    def spooled(self) -> bool:
        """True when the rows stream to a temporary file."""
        return self._spool is not None

    def warn(self, key: str, text: str) -> None:
        """Record warning ``text`` once per ``key``."""
        if key not in self._warned:
            self._warned.add(key)
            self.warnings.append(text)

    def _unwrap(self, raw: np.ndarray) -> np.ndarray:
        """Continuous joint angles of the next rows ``raw`` (rows x n): exactly what
        :func:`numpy.unwrap` gives for the whole column, carried across calls."""
        previous = self._last_angles
        stack = raw if previous is None else np.vstack([previous, raw])
        d = np.diff(stack, axis=0)
        dd = np.mod(d + math.pi, 2 * math.pi) - math.pi
        dd[(dd == -math.pi) & (d > 0)] = math.pi
        correct = dd - d
        correct[np.abs(d) < math.pi] = 0.0
        # the running sum of corrections, added in the same order as row by row
        acc = np.add.accumulate(np.vstack([self._wrap[None, :], correct]), axis=0)
        wraps = acc if previous is None else acc[1:]
        self._wrap = acc[-1].copy()
        self._last_angles = raw[-1].copy()
        unwrapped = raw + wraps
        if self.rows == 0:
            unwrapped[0] = raw[0]
        return unwrapped

    def record(self, t: float, terms: TaskTerms, ref: ReferenceSample, out: ControlOutput,
               applied: np.ndarray, accel: np.ndarray, disturbance: np.ndarray) -> None:
        """Store the next row from one stage evaluation."""
        row = self.buffer[self.filled]
        sl = self.slices
        row[0] = t
        row[sl["q"]] = self._unwrap(self.robot.joint_angles(terms.q)[None, :])[0]
        row[sl["dq"]] = terms.v
        row[sl["y"]] = terms.x
        row[sl["yd"]] = ref.yd
        row[sl["bound_lower"]] = -ref.lower
        row[sl["bound_upper"]] = ref.upper
        row[sl["tau_cmd"]] = out.torque
        row[sl["tau_applied"]] = applied
        # D of eq. (3) from U(τ), the input the UDE works from (with actuator dynamics the
        # lag τ_a - U(τ) is part of the lumped disturbance, as the friction is)
        limit = self.plant.torque_limit
        command = np.minimum(np.maximum(out.torque, -limit), limit)
        lumped = terms.M @ accel + terms.Cv + terms.g - command
        row[sl["Dx"]] = terms.force_map @ lumped                          # D_x of eq. (5)
        row[sl["sigma_min"]] = terms.sigma_min
        for k, val in (out.signals or {}).items():
            if k not in self.signals:
                raise ContractError(f"controller {self.controller.name!r} returned the signal "
                                    f"{k!r}, which its signal_blocks do not declare (declared: "
                                    f"{', '.join(self.signals) or 'none'})")
            row[sl[k]] = val
        self.filled += 1
        self.rows += 1
        if self.filled == self.chunk_rows:
            self._flush()

    def record_rows(self, rows: np.ndarray) -> None:
        """Store rows made by the compiled loop (raw joint angles, unwrapped here exactly as
        :meth:`record` unwraps them one row at a time)."""
        if rows.shape[0] == 0:
            return
        qs = self.slices["q"]
        rows[:, qs] = self._unwrap(rows[:, qs])
        done = 0
        while done < rows.shape[0]:
            take = min(self.chunk_rows - self.filled, rows.shape[0] - done)
            self.buffer[self.filled: self.filled + take] = rows[done: done + take]
            self.filled += take
            self.rows += take
            done += take
            if self.filled == self.chunk_rows:
                self._flush()

    def _flush(self) -> None:
        block = self.buffer[: self.filled]
        if self._spool is not None:
            self._spool.write(np.ascontiguousarray(block).tobytes())
        else:
            self._chunks.append(block.copy())
        self.buffer.fill(np.nan)
        self.filled = 0

    def _table(self) -> np.ndarray:
        if self.filled:
            self._flush()
        if self._spool is not None:
            self._spool.flush()
            if self.rows == 0:
                return np.zeros((0, self.width))
            return np.memmap(self._spool, dtype=np.float64, mode="r",
                             shape=(self.rows, self.width))
        if not self._chunks:
            return np.zeros((0, self.width))
        return self._chunks[0] if len(self._chunks) == 1 else np.concatenate(self._chunks)

    def close_joint_limits(self, status: str, reason: str) -> tuple[str, str]:
        """The end of a run that went on beyond a URDF limit (``on_joint_limit: warn``): one
        warning per kind of limit naming the worst excess (joint, value, limit, time) and the
        time spent beyond, and the status ``joint_limit_exceeded`` for a run that would
        otherwise end ``ok``.  ``ignore`` changes nothing; ``stop`` has stopped already."""
        if self.settings.on_joint_limit != "warn":
            return status, reason
        robot, w, dt = self.robot, self.limit_worst, self.settings.dt
        said = []
        for kind, steps, base in (("position", self.limit_steps[0], WORST_POSITION_EXCESS),
                                  ("velocity", self.limit_steps[1], WORST_VELOCITY_EXCESS)):
            if steps == 0:
                continue
            j = int(w[base + 1])
            text = joint_limit_summary(
                robot.model.names[j + 1], kind == "position", float(w[base + 2]),
                robot.position_lower[j], robot.position_upper[j], robot.velocity_limit[j],
                float(w[base + 3]), float(steps) * dt, robot.joint_unit(j))
            self.warn(f"limit-{kind}", text + JOINT_LIMIT_HINT)
            said.append(text)
        if said and status == "ok":
            return "joint_limit_exceeded", "; ".join(said)
        return status, reason

    def result(self, status: str, reason: str, t_end: float, wall: float) -> SimResult:
        """The recorded rows as a :class:`SimResult`."""
        table = self._table()
        series = {k: table[:, sl] for k, sl in self.slices.items()}
        ctrl, st = self.controller, self.settings
        steps = max(self.steps, 1)
        peaks = {"tau_commanded_max": self.peak_commanded.copy(),
                 "tau_applied_max": self.peak_applied.copy(),
                 "saturated_fraction": self.saturated_steps / steps} if self.steps else {}
        if np.isfinite(self.margin[0]):
            peaks["min_constraint_margin"] = np.array([self.margin[0]])
            peaks["min_constraint_margin_time"] = np.array([self.margin[1]])
        return SimResult(
            time=table[:, 0], series=series, axis_names=list(self.robot.axis_names),
            joint_names=list(self.robot.model.names[1:]),
            torque_limit=self.plant.torque_limit.copy(), controller=ctrl.name,
            controller_label=ctrl.label or ctrl.name, controller_color=ctrl.color,
            status=status, reason=reason, t_end=t_end, wall_time_s=wall,
            settings={"dt": st.dt, "log_interval": st.log_interval, "duration": st.duration,
                      "max_error_after": self.max_error_after},
            peaks=peaks, warnings=list(self.warnings), control=dict(self.control),
            joint_limits={"lower": self.robot.position_lower.copy(),
                          "upper": self.robot.position_upper.copy(),
                          "velocity": self.robot.velocity_limit.copy()},
            joint_units=[self.robot.joint_unit(j) for j in range(self.robot.n)],
            limit_steps={"position_steps": int(self.limit_steps[0]),
                         "velocity_steps": int(self.limit_steps[1]),
                         "position_worst_excess": float(self.limit_worst[0]),
                         "position_worst_joint": int(self.limit_worst[1]),
                         "position_worst_value": float(self.limit_worst[2]),
                         "position_worst_time": float(self.limit_worst[3]),
                         "velocity_worst_excess": float(self.limit_worst[4]),
                         "velocity_worst_joint": int(self.limit_worst[5]),
                         "velocity_worst_value": float(self.limit_worst[6]),
                         "velocity_worst_time": float(self.limit_worst[7]),
                         "steps": int(self.steps)},
            accuracy={"max_local_error": float(self.max_local_error),
                      "at_time": float(self.max_local_error_time),
                      "tolerance": float(st.accuracy_tolerance),
                      "every_steps": int(st.accuracy_check_every)})
