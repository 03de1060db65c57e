"""`udetask compare`: identical plants for every controller, and the files it promises."""

from __future__ import annotations

import json

import numpy as np
import yaml
from conftest import CONFIGS

from udetask.compare import run_comparison
from udetask.config import load_config
from udetask.results import load_run


def test_comparison_runs_every_controller_on_an_identical_plant(tmp_path):
    out = tmp_path / "cmp"
    cfg = load_config(CONFIGS / "twolink.yaml", ["simulation.duration=2.5"])
    cmp_ = run_comparison(cfg, CONFIGS / "twolink.yaml", None, out, jobs=2)
    names = cmp_.controllers
    assert names == ["ude", "adaptive_nn", "idcsmc"]
    configs = {n: yaml.safe_load((out / n / "config.yaml").read_text()) for n in names}
    for n in names:
        assert configs[n]["controller"]["name"] == n
        for section in ("robot", "task", "reference", "initial", "plant", "simulation"):
            assert configs[n][section] == configs[names[0]][section], (n, section)
    runs = {n: load_run(out / n) for n in names}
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
    # what was printed and tabulated is what was written: the same numbers, from memory
    for n in names:
        assert cmp_.metrics[n].to_json()["rms_error"] == cmp["runs"][n]["rms_error"]


def test_a_run_interrupted_before_its_first_step_still_tabulates(tmp_path):
    """A run with only its initial row (NaN MAX, say) must print and tabulate as "-"."""
    import math

    from udetask.compare import Comparison, print_comparison
    from udetask.spec import resolve

    cfg = load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.01"])
    res = resolve(cfg).run()
    res.time, res.series = res.time[:1], {k: v[:1] for k, v in res.series.items()}
    res.status = "interrupted"
    cmp_ = Comparison("x.yaml", [], ["ude"], "ude", 2.0, {"ude": res}, {"ude": res.metrics()})
    assert math.isnan(cmp_.row("ude")[-1])
    print_comparison(cmp_, tmp_path)
    assert "null" not in json.dumps(cmp_.to_json()["runs"]["ude"]["status"])
