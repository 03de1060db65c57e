"""The figures the engine takes at every step: the torque peaks include the step a run
diverges at, and the smallest margin to the box is taken over every step, not only the log
grid."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load

from udetask.spec import resolve


def test_a_diverged_run_reports_the_torque_it_stopped_at():
    # the UDE commands about 66 N m at the start of the paper case: beyond max_torque
    res = resolve(load("twolink.yaml", "simulation.duration=0.5",
                       "simulation.max_torque=40")).run()
    assert res.engine == "compiled"
    assert res.status == "diverged" and "exceeds simulation.max_torque" in res.reason
    logged = np.abs(res.series["tau_cmd"]).max(axis=0)
    peak = np.asarray(res.metrics().tau_commanded_max)
    assert np.all(peak >= logged)          # the stop row's torque is in the peak
    assert peak.max() > 40


def test_the_smallest_margin_is_taken_at_every_step():
    args = ("twolink.yaml", "simulation.duration=1")
    coarse = resolve(load(*args, "simulation.log_interval=0.05")).run().metrics()
    every = resolve(load(*args, "simulation.log_interval=0.001")).run()
    fine = every.metrics()
    y, lo, up = every.series["y"], every.series["bound_lower"], every.series["bound_upper"]
    margin = np.minimum(y - lo, up - y)
    # on the coarse grid the smallest margin is the one over every step, not the log's
    assert coarse.min_constraint_margin == pytest.approx(float(margin.min()), abs=1e-12)
    assert fine.min_constraint_margin == pytest.approx(float(margin.min()), abs=1e-12)
    k = np.unravel_index(np.argmin(margin), margin.shape)[0]
    assert coarse.min_constraint_margin_time == pytest.approx(every.time[k], abs=1e-12)
