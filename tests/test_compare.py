"""`udetask compare`: identical plants for every controller, and the files it promises."""

from __future__ import annotations

import json

import numpy as np
import yaml
from conftest import CONFIGS

from udetask.compare import run_comparison
from udetask.results import SimResult


def test_comparison_runs_every_controller_on_an_identical_plant(tmp_path):
    out = tmp_path / "cmp"
    summary = run_comparison(CONFIGS / "twolink.yaml", ["simulation.duration=2.5"], None, out,
                             jobs=2)
    names = summary["controllers"]
    assert names == ["ude", "adaptive_nn", "idcsmc"]
    configs = {n: yaml.safe_load((out / n / "config.yaml").read_text()) for n in names}
    for n in names:
        assert configs[n]["controller"]["name"] == n
        for section in ("robot", "task", "reference", "initial", "plant", "simulation"):
            assert configs[n][section] == configs[names[0]][section], (n, section)
    runs = {n: SimResult.load(out / n) for n in names}
    base = runs[names[0]]
    for n in names[1:]:
        r = runs[n]
        k = min(len(r.time), len(base.time))
        np.testing.assert_array_equal(r.time[:k], base.time[:k])
        for col in ("yd", "bound_lower", "bound_upper"):
            np.testing.assert_array_equal(r.series[col][:k], base.series[col][:k])
        np.testing.assert_array_equal(r.series["q"][0], base.series["q"][0])
        np.testing.assert_array_equal(r.series["dq"][0], base.series["dq"][0])
    cmp = json.loads((out / "comparison.json").read_text())
    assert set(cmp["improvement_percent"]) == {"adaptive_nn", "idcsmc"}
    for fig in ("fig1_outputs.png", "fig2_errors.png", "fig3_inputs.png",
                "fig4_disturbance.png"):
        assert (out / fig).stat().st_size > 10_000, fig
    report = (out / "report.md").read_text()
    assert "fig4_disturbance.png" in report and "Table III" in report
    assert not list(tmp_path.glob(".cmp.partial-*"))
