"""Latency of one control instant, ``ctl.step`` (udetask.controller), from Python.

    python benchmarks/controller_step.py [calls]

For the two-link arm (configs/twolink.yaml) and the Panda (configs/panda.yaml) at 1 kHz:
``calls`` (default 100,000) timed calls of ``ctl.step(t, q, dq)`` on the grid t = k·period
(the tabulated reference rows, a new block every TABLE_BLOCK instants), each timed alone with
``perf_counter_ns``; prints p50, p99 and max in µs and the machine's load average, without
and with ``tau_applied``.  The states fed in are a run's, replayed (:func:`latencies`): only
the controller's cost is measured.  Targets (issue 22): p99 <= 15 µs two-link, <= 40 µs Panda.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from udetask import controller, simulate

ROOT = Path(__file__).resolve().parent.parent
CASES = (("two-link", "twolink.yaml", 15.0), ("Panda", "panda.yaml", 40.0))
#: the period of each config's reference and box, s (y_d, F of sin(pi t) ... sin(pi t / 4))
REPEAT = {"twolink.yaml": 2.0, "panda.yaml": 24.0}


def latencies(config: Path, calls: int, with_applied: bool = False) -> np.ndarray:
    """Per-call times of ``ctl.step`` in µs (``calls`` calls after 1000 warm-up calls).

    The measurements fed in are the states of ``udetask run`` at the same period over one
    period of the reference and its box (``REPEAT``), replayed at t = k·period, so the law
    sees what it sees in a run (a state that stayed put would leave the box)."""
    overrides = ["control.period=0.001", f"simulation.duration={REPEAT[config.name]}",
                 "simulation.log_interval=0.001"]
    run = simulate(config, overrides)
    ctl = controller.load(config, [*overrides[:1],
                                   f"simulation.duration={(calls + 1000) * 0.001 + 1}"])
    states = np.ascontiguousarray(run.series["q"]), np.ascontiguousarray(run.series["dq"])
    rows = states[0].shape[0] - 1            # the last row is the first one again
    out = np.zeros(ctl.n)
    applied = np.zeros(ctl.n)
    ctl.reset(0.0, states[0][0], states[1][0])
    times = np.empty(calls)
    clock = time.perf_counter_ns
    period, limit = ctl.period, ctl.torque_limit
    for k in range(calls + 1000):
        q, v = states[0][k % rows], states[1][k % rows]
        t = k * period
        if with_applied:
            begin = clock()
            ctl.step(t, q, v, tau_applied=applied, out=out)
            end = clock()
            applied = np.clip(out, -limit, limit)
        else:
            begin = clock()
            ctl.step(t, q, v, out=out)
            end = clock()
        if k >= 1000:
            times[k - 1000] = (end - begin) * 1e-3
    return times


def main(calls: int = 100_000) -> dict[str, tuple[float, float, float]]:
    print(f"ctl.step latency over {calls} calls, load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores")
    figures = {}
    for label, name, target in CASES:
        for with_applied in (False, True):
            us = latencies(ROOT / "configs" / name, calls, with_applied)
            p50, p99, worst = np.percentile(us, 50), np.percentile(us, 99), us.max()
            what = f"{label}{' + tau_applied' if with_applied else ''}"
            figures[what] = (float(p50), float(p99), float(worst))
            verdict = "meets" if p99 <= target else "misses"
            print(f"{what:24s} p50 {p50:6.2f} µs  p99 {p99:6.2f} µs  max {worst:8.1f} µs  "
                  f"({verdict} the p99 target of {target:g} µs)")
    return figures


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
