"""A campaign worker resolves the robot and the checked reference once (udetask.spec.Parts):
what it reuses gives exactly the runs a fresh resolution gives, and anything a sample changes
(a reference, the URDF file) is resolved again."""

from __future__ import annotations

import os
import shutil

import numpy as np
from conftest import CONFIGS, load

from udetask.campaign.execute import run_one, worker_parts
from udetask.campaign.sampling import Sample
from udetask.spec import Parts, resolve

SHORT = "simulation.duration=0.3"


def _same_run(a, b) -> None:
    assert (a.status, a.reason, a.t_end, a.warnings) == (b.status, b.reason, b.t_end, b.warnings)
    for key, series in a.series.items():
        np.testing.assert_array_equal(series, b.series[key], err_msg=key)


def test_reused_parts_give_exactly_the_fresh_run():
    parts = Parts()
    first = resolve(load("twolink.yaml", SHORT), parts=parts)
    again = resolve(load("twolink.yaml", SHORT, "controller.c1=35"), parts=parts)
    fresh = resolve(load("twolink.yaml", SHORT, "controller.c1=35"))
    assert again.robot is first.robot and again.reference is first.reference   # reused
    assert fresh.robot is not first.robot
    _same_run(again.run(), fresh.run())
    assert again.warnings == fresh.warnings


def test_a_sample_that_changes_the_reference_or_the_grid_resolves_it_again():
    parts = Parts()
    first = resolve(load("twolink.yaml", SHORT), parts=parts)
    wider = resolve(load("twolink.yaml", SHORT, "reference.upper=['0.9', '0.9']"), parts=parts)
    longer = resolve(load("twolink.yaml", "simulation.duration=0.4"), parts=parts)
    assert wider.robot is first.robot
    assert wider.reference is not first.reference and longer.reference is not first.reference
    _same_run(wider.run(), resolve(load("twolink.yaml", SHORT,
                                        "reference.upper=['0.9', '0.9']")).run())


def test_an_edited_urdf_file_is_loaded_again(tmp_path):
    folder = tmp_path / "arm"
    shutil.copytree(CONFIGS.parent / "robots", folder)
    urdf = next(p for p in folder.rglob("*.urdf") if "twolink" in p.name)
    overrides = [SHORT, f"robot.urdf={urdf}"]
    parts = Parts()
    first = resolve(load("twolink.yaml", *overrides), parts=parts)
    assert resolve(load("twolink.yaml", *overrides), parts=parts).robot is first.robot
    st = urdf.stat()
    os.utime(urdf, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))   # "edited"
    assert resolve(load("twolink.yaml", *overrides), parts=parts).robot is not first.robot


def test_at_most_keep_of_each_kind_are_held():
    parts = Parts()
    for k in range(Parts.KEEP + 3):
        resolve(load("twolink.yaml", f"simulation.duration={0.05 + 0.01 * k}"), parts=parts)
    assert len(parts._references) == Parts.KEEP and len(parts._robots) == 1


def test_a_campaign_worker_gives_the_rows_of_fresh_resolutions():
    from udetask.config import read_yaml

    data = read_yaml(CONFIGS / "twolink.yaml")
    data.setdefault("simulation", {})["duration"] = 0.3
    base = str(CONFIGS)
    samples = [Sample(i, 7 + i, {"plant.uncertainty.inertia": 0.8 + 0.05 * i})
               for i in range(3)]
    worker_parts.cache_clear()
    reused = [run_one(data, base, s, "ude") for s in samples]
    fresh = []
    for s in samples:
        worker_parts.cache_clear()
        fresh.append(run_one(data, base, s, "ude"))
    for a, b in zip(reused, fresh):
        assert a["status"] == "ok", a["reason"]
        assert {k: v for k, v in a.items() if "wall" not in k} == \
            {k: v for k, v in b.items() if "wall" not in k}


def test_a_parameter_the_reference_reads_resolves_it_again_one_it_does_not_keeps_it():
    parts = Parts()
    common = [SHORT, "plant.disturbance=['A*sin(t)', 'A*sin(t)']"]
    first = resolve(load("twolink.yaml", *common, "parameters={A: 1.0, w: 1.0}"), parts=parts)
    other_a = resolve(load("twolink.yaml", *common, "parameters={A: 2.0, w: 1.0}"), parts=parts)
    assert other_a.reference is first.reference          # A is the disturbance's only
    reads = ["reference.desired=['0.2*sin(w*pi*t)', '0.2*cos(pi*t)']"]
    a = resolve(load("twolink.yaml", *common, *reads, "parameters={A: 1.0, w: 1.0}"), parts=parts)
    b = resolve(load("twolink.yaml", *common, *reads, "parameters={A: 1.0, w: 2.0}"), parts=parts)
    assert a.reference is not b.reference
    _same_run(b.run(), resolve(load("twolink.yaml", *common, *reads,
                                    "parameters={A: 1.0, w: 2.0}")).run())


def test_a_parameter_named_in_another_alphabet_is_seen_in_the_reference():
    parts = Parts()
    reads = ["reference.desired=['0.2*sin(α*pi*t)', '0.2*cos(pi*t)']"]
    a = resolve(load("twolink.yaml", SHORT, *reads, "parameters={α: 1.0}"), parts=parts)
    b = resolve(load("twolink.yaml", SHORT, *reads, "parameters={α: 1.1}"), parts=parts)
    assert a.reference is not b.reference
    fresh = resolve(load("twolink.yaml", SHORT, *reads, "parameters={α: 1.1}"))
    t = np.array([0.3])
    np.testing.assert_array_equal(b.reference.table(t).values, fresh.reference.table(t).values)
