"""The compiled hot path changes no answer: metrics equal those recorded by the pure-numpy
implementation before the numba kernels (tests/data/golden_metrics.json), to 1e-6 relative."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from conftest import CONFIGS, DATA

from udetask.config import load_config
from udetask.scenario import build_scenario

GOLDEN = json.loads((DATA / "golden_metrics.json").read_text())
CASES = [k for k in GOLDEN if not k.startswith("_")]


@pytest.mark.parametrize("case", CASES)
def test_metrics_match_the_pure_numpy_implementation(case):
    spec = GOLDEN[case]
    cfg = load_config(CONFIGS / spec["config"], spec["overrides"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = build_scenario(cfg, spec["controller"]).run()
    # the numpy implementation logged only the 0.01 s grid; a run now also logs the state it
    # stopped at: compare like with like
    on_grid = np.isclose(res.time / cfg.simulation.log_interval,
                         np.round(res.time / cfg.simulation.log_interval), atol=1e-9)
    res.time = res.time[on_grid]
    res.series = {k: v[on_grid] for k, v in res.series.items()}
    metrics = res.metrics()
    for key, expected in spec["metrics"].items():
        got = metrics[key]
        if isinstance(expected, str):
            assert got == expected, key
        else:
            np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-12, err_msg=key)
