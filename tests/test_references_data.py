"""References from data (udetask/data_reference.py): splines through samples with exact
derivatives, the file formats, every validation rule, pickling, time scale and offset, the
config and the run (the paper's case from a CSV equals the expression run; waypoints on the
Panda)."""

from __future__ import annotations

import copy
import hashlib
import pickle
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import CONFIGS, ROOT

from udetask.config import read_yaml
from udetask.data_reference import (
    LISTED_COLUMNS,
    MAX_OFFSET,
    MAX_TIME_SCALE,
    SampledFunctions,
    read_columns,
)
from udetask.errors import ConfigError, InfeasibleStartError
from udetask.loading import load_config
from udetask.references import Reference
from udetask.spec import resolve

PAPER = CONFIGS / "twolink.yaml"
COLUMNS = {"desired": ["yd_x", "yd_z"], "lower": ["lower_x", "lower_z"],
           "upper": ["upper_x", "upper_z"]}
ROWS = {"desired": 0, "lower": 3, "upper": 6}     # value rows of ReferenceSample


def paper_reference() -> Reference:
    r = load_config(PAPER).reference
    return Reference(r.desired, r.lower, r.upper)


def paper_frame(duration: float = 20.0, step: float = 0.01) -> pd.DataFrame:
    """The paper's y_d and box (configs/twolink.yaml) sampled every ``step`` s."""
    t = np.arange(int(round(duration / step)) + 1) * step
    tab = paper_reference().table(t).values
    frame = {"t": t}
    for name, cols in COLUMNS.items():
        for i, col in enumerate(cols):
            frame[col] = tab[:, ROWS[name], i]
    return pd.DataFrame(frame)


def write_csv(path, frame):
    frame.to_csv(path, index=False, float_format="%.17g")
    return path


def config_file(folder, reference, **overrides):
    """The paper's config written into ``folder`` (so relative data paths are relative to it)
    with ``reference`` parts replaced."""
    data = read_yaml(PAPER)
    data["robot"]["urdf"] = str((CONFIGS / data["robot"]["urdf"]).resolve())
    data["reference"].update(copy.deepcopy(reference))
    for key, value in overrides.items():
        node = data
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    path = folder / "case.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def data_parts(file="paper.csv", **settings):
    return {name: {"file": file, "columns": cols, **settings} for name, cols in COLUMNS.items()}


@pytest.fixture(scope="module")
def paper_csv(tmp_path_factory):
    folder = tmp_path_factory.mktemp("paper")
    write_csv(folder / "paper.csv", paper_frame())
    return folder


# ------------------------------------------------------------------ the spline's maths
def test_a_quintic_reproduces_a_quintic_polynomial_and_its_derivatives_exactly():
    t = np.linspace(0.0, 2.0, 9)
    p = np.polynomial.Polynomial([0.1, -0.3, 0.2, 0.05, -0.02, 0.004])
    f = SampledFunctions(t, p(t), "reference.desired")
    s = np.linspace(0.0, 2.0, 101)
    got = f.evaluate(s)
    for order in range(3):
        np.testing.assert_allclose(got[:, order, 0], p.deriv(order)(s), rtol=1e-9, atol=1e-11)


def test_derivatives_are_the_splines_own_not_differences_of_samples():
    # sin sampled every 10 ms: S'' matches -sin to the spline's accuracy (h^4), far better
    # than the second difference of the samples could at this step at the knots' midpoints
    t = np.arange(0, 401) * 0.01
    f = SampledFunctions(t, np.sin(t), "x")
    s = np.linspace(0.5, 3.5, 77) + 0.005
    got = f.evaluate(s)
    np.testing.assert_allclose(got[:, 0, 0], np.sin(s), atol=1e-12)
    np.testing.assert_allclose(got[:, 1, 0], np.cos(s), atol=1e-10)
    np.testing.assert_allclose(got[:, 2, 0], -np.sin(s), atol=1e-8)


def test_cubic_has_a_continuous_second_derivative_at_its_knots():
    t = np.array([0.0, 1.0, 2.5, 3.0, 4.0, 6.0])
    f = SampledFunctions(t, np.cos(t), "x", degree=3)
    eps = 1e-9
    for knot in t[1:-1]:
        left, right = f.evaluate([knot - eps, knot + eps])[:, 2, 0]
        assert abs(left - right) < 1e-6


def test_time_scale_and_offset_are_what_the_run_sees():
    t = np.linspace(0, 4, 41)
    values = np.column_stack([np.sin(t), t ** 2 / 10])
    plain = SampledFunctions(t, values, "x")
    scaled = SampledFunctions(t, values, "x", time_scale=1.25, offset=[0.5, -1.0])
    s = np.linspace(0, 5, 23)
    base = plain.evaluate(s / 1.25)
    got = scaled.evaluate(s)
    np.testing.assert_allclose(got[:, 0], base[:, 0] + [0.5, -1.0], atol=1e-15)
    np.testing.assert_allclose(got[:, 1], base[:, 1] / 1.25, atol=1e-15)
    np.testing.assert_allclose(got[:, 2], base[:, 2] / 1.25 ** 2, atol=1e-14)
    assert scaled.span() == (0.0, 5.0)


def test_hold_keeps_the_end_values_with_zero_derivatives_and_warns():
    t = np.linspace(0, 1, 11)
    f = SampledFunctions(t, np.column_stack([t, 1 + t ** 2]), "reference.lower",
                         extrapolate="hold")
    got = f.evaluate([-0.5, 1.5])
    np.testing.assert_allclose(got[0, 0], [0.0, 1.0], atol=1e-14)
    np.testing.assert_allclose(got[1, 0], [1.0, 2.0], atol=1e-14)
    assert np.all(got[:, 1:] == 0)
    warning = f.check_span(3.0)
    assert warning.startswith("reference.lower:") and "hold" in warning
    assert f.check_span(1.0) is None


def test_error_refuses_a_run_longer_than_the_data_and_values_beyond_it():
    t = np.linspace(0.5, 2, 11)
    f = SampledFunctions(t, t, "reference.desired")
    with pytest.raises(ConfigError, match=r"covers t in \[0\.5, 2\] s .* from 0 to 3 s") as e:
        f.check_span(3.0)
    assert e.value.field == "reference.desired"
    late = SampledFunctions(np.linspace(0, 2, 11), np.linspace(0, 2, 11), "reference.desired")
    with pytest.raises(ConfigError, match=r"t=2\.5"):
        late.check_finite(np.array([1.0, 2.5]))
    # the run's grid may end a rounding error beyond the data: still inside
    assert late.check_span(2.0 * (1 + 1e-12)) is None
    assert np.isfinite(late.evaluate([2.0 * (1 + 1e-12)])).all()


# ------------------------------------------------------------------ validation of samples
@pytest.mark.parametrize("times, match", [
    ([0, 1, 1, 2, 3, 4, 5], "not strictly increasing at sample 2"),
    ([0, 1, 3, 2, 4, 5, 6], "not strictly increasing at sample 3"),
    ([0, 1, 2, np.nan, 4, 5, 6], "time sample 3 is nan"),
    ([0, 1, 2, np.inf, 4, 5, 6], "time sample 3 is inf"),
])
def test_time_must_be_finite_and_strictly_increasing(times, match):
    with pytest.raises(ConfigError, match=match) as e:
        SampledFunctions(times, np.zeros(len(times)), "reference.desired")
    assert e.value.field == "reference.desired"


def test_values_must_be_finite():
    values = np.zeros((7, 2))
    values[4, 1] = np.nan
    with pytest.raises(ConfigError, match=r"'z' at sample 4 \(t=4\) is nan"):
        SampledFunctions(np.arange(7.0), values, "reference.upper", columns=["x", "z"])


@pytest.mark.parametrize("degree, enough", [(5, 6), (3, 4)])
def test_enough_samples_for_the_degree(degree, enough):
    t = np.arange(float(enough))
    SampledFunctions(t, t, "x", degree=degree)
    with pytest.raises(ConfigError, match=f"{enough - 1} samples are too few .* at least "
                       f"{enough}"):
        SampledFunctions(t[:-1], t[:-1], "x", degree=degree)


@pytest.mark.parametrize("scale", [1e200, 1e-200, MAX_TIME_SCALE * 1.01,
                                   1 / (MAX_TIME_SCALE * 1.01)])
def test_a_time_scale_beyond_its_bounds_is_refused_naming_it(scale):
    """1e200 made s² overflow (an OverflowError) when the run's table was filled."""
    t = np.arange(6.0)
    with pytest.raises(ConfigError, match="is outside") as e:
        SampledFunctions(t, np.zeros((6, 2)), "reference.desired", time_scale=scale)
    assert e.value.field == "reference.desired.time_scale"


@pytest.mark.parametrize("scale", [MAX_TIME_SCALE, 1 / MAX_TIME_SCALE])
def test_the_time_scales_at_the_bounds_give_finite_tables(scale):
    t = np.arange(6.0)
    f = SampledFunctions(t, np.column_stack([t ** 2, t]), "x", time_scale=scale,
                         extrapolate="hold", offset=[MAX_OFFSET, -MAX_OFFSET])
    assert np.all(np.isfinite(f.evaluate(np.linspace(0, 5 * scale, 11))))


def test_an_offset_beyond_its_bound_is_refused_naming_it():
    t = np.arange(6.0)
    with pytest.raises(ConfigError) as e:
        SampledFunctions(t, np.zeros((6, 2)), "reference.desired",
                         offset=[0.0, -MAX_OFFSET * 1.01])
    assert e.value.field == "reference.desired.offset"


def test_validate_refuses_an_overflowing_time_scale_in_one_line(paper_csv):
    parts = data_parts(extrapolate="hold")
    parts["desired"]["time_scale"] = 1e200
    proc = subprocess.run([sys.executable, "-m", "udetask", "validate",
                           str(config_file(paper_csv, parts))],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()], proc.stderr
    assert "reference.desired.time_scale" in proc.stderr and "Traceback" not in proc.stderr


def test_offset_needs_one_number_or_one_per_column():
    t = np.arange(6.0)
    with pytest.raises(ConfigError) as e:
        SampledFunctions(t, np.zeros((6, 2)), "reference.desired", offset=[1, 2, 3])
    assert e.value.field == "reference.desired.offset"


# ------------------------------------------------------------------ files
@pytest.fixture
def small(tmp_path):
    t = np.linspace(0, 1, 11)
    return tmp_path, t, np.column_stack([np.sin(t), np.cos(t)])


def test_csv_npz_and_parquet_give_the_same_functions(small):
    folder, t, v = small
    frame = pd.DataFrame({"time": t, "a": v[:, 0], "b": v[:, 1], "unused": 0.0})
    write_csv(folder / "d.csv", frame)
    np.savez(folder / "d.npz", time=t, a=v[:, 0], b=v[:, 1])
    frame.to_parquet(folder / "d.parquet")
    answers = []
    for name in ("d.csv", "d.npz", "d.parquet"):
        times, values, digest = read_columns(folder / name, "time", ["a", "b"], "reference.x")
        np.testing.assert_array_equal(times, t)
        np.testing.assert_array_equal(values, v)
        assert digest == hashlib.sha256((folder / name).read_bytes()).hexdigest()
        answers.append(SampledFunctions(times, values, "x").evaluate(np.linspace(0, 1, 7)))
    np.testing.assert_array_equal(answers[0], answers[1])
    np.testing.assert_array_equal(answers[0], answers[2])


def test_csv_comments_and_spaces_after_commas_are_read(small):
    folder, t, v = small
    text = "# recorded at 10 Hz\ntime, a, b\n" + "".join(
        f"{a}, {b}, {c}\n" for a, b, c in zip(t, v[:, 0], v[:, 1]))
    (folder / "d.csv").write_text(text)
    _times, values, _ = read_columns(folder / "d.csv", "time", ["b"], "r")
    np.testing.assert_allclose(values[:, 0], v[:, 1], rtol=1e-15)


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".parquet"])
def test_a_missing_column_names_the_field_the_file_and_the_close_name(small, suffix):
    folder, t, v = small
    frame = pd.DataFrame({"time": t, "pos_x": v[:, 0]})
    path = folder / f"d{suffix}"
    {".csv": lambda: write_csv(path, frame),
     ".npz": lambda: np.savez(path, time=t, pos_x=v[:, 0]),
     ".parquet": lambda: frame.to_parquet(path)}[suffix]()
    with pytest.raises(ConfigError, match=r"has no column 'pos_y'; did you mean 'pos_x'") as e:
        read_columns(path, "time", ["pos_y"], "reference.desired")
    assert e.value.field == "reference.desired.columns" and str(path) in e.value.detail
    with pytest.raises(ConfigError) as e:
        read_columns(path, "t", ["pos_x"], "reference.desired")
    assert e.value.field == "reference.desired.time"


@pytest.mark.parametrize("name, content, match", [
    ("d.npz", b"not a zip archive", "cannot be read as npz"),
    ("d.parquet", b"PAR1 not really", "cannot be read as parquet"),
    ("d.csv", b"", "cannot be read as CSV"),
    ("d.csv", b"time,a\n0,1\n1,\xff\xfe\n", "cannot be read as CSV"),
    ("d.csv", b"time,a\n0,1\n1,abc\n2,3\n", r"column 'a' row 2 is not a finite number"),
    ("d.csv", b"time,a\n0,1\n1,inf\n2,3\n", r"column 'a' row 2 is not a finite number"),
    ("d.txt", b"time,a\n0,1\n", "unknown format '.txt'"),
    # a repeated column name (pandas would read the first and call the second a.1)
    ("d.csv", b"time,a,a\n0,1,2\n1,1,2\n", r"the column 'a' appears more than once"),
    ("d.csv", b"time, a,time\n0,1,2\n1,1,3\n", r"the column 'time' appears more than once"),
])
def test_a_file_that_cannot_be_read_is_one_line_naming_it(tmp_path, name, content, match):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=match) as e:
        read_columns(path, "time", ["a"], "reference.upper")
    assert e.value.field == "reference.upper.file"
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_control_characters_of_column_names_are_escaped_in_the_message(tmp_path):
    """A binary file named .csv: its "column names" are shown escaped, never as raw bytes."""
    path = tmp_path / "d.csv"
    path.write_bytes(b"\x00\x01\x1b[31m,b\r\n0,1\n")
    with pytest.raises(ConfigError, match="has no column 'time'") as e:
        read_columns(path, "time", ["a"], "reference.upper")
    assert e.value.field == "reference.upper.time"
    assert "\\x00\\x01" in e.value.detail and "\\x1b[31m" in e.value.detail, e.value.detail
    assert all(ch.isprintable() for ch in str(e.value)), repr(str(e.value))


def test_a_long_list_of_columns_is_cut_in_the_message(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text(",".join(f"c{i}" for i in range(LISTED_COLUMNS + 5)) + "\n"
                    + ",".join("0" * (LISTED_COLUMNS + 5)) + "\n")
    with pytest.raises(ConfigError) as e:
        read_columns(path, "time", ["a"], "reference.upper")
    assert f"c{LISTED_COLUMNS - 1}," in e.value.detail
    assert f"c{LISTED_COLUMNS}," not in e.value.detail
    assert f"({LISTED_COLUMNS + 5} in all)" in e.value.detail


def test_npz_is_read_without_pickles(tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, time=np.arange(6.0), a=np.array([{"x": 1}] * 6, dtype=object))
    with pytest.raises(ConfigError, match=r"cannot be read as npz .*allow_pickle") as e:
        read_columns(path, "time", ["a"], "reference.desired")
    assert e.value.field == "reference.desired.file"


def test_a_missing_file_names_it(tmp_path):
    with pytest.raises(ConfigError, match="no such file") as e:
        read_columns(tmp_path / "nowhere.csv", "t", ["a"], "reference.desired")
    assert e.value.field == "reference.desired.file"


# ------------------------------------------------------------------ pickling, determinism
def test_a_data_reference_pickles_and_gives_bit_identical_tables(paper_csv):
    cfg = load_config(config_file(paper_csv, data_parts(), **{"simulation.duration": 1.0}))
    spec = resolve(cfg)
    t = np.linspace(0, 1, 1001)
    back = pickle.loads(pickle.dumps(spec.reference))
    np.testing.assert_array_equal(back.table(t).values, spec.reference.table(t).values)
    again = resolve(load_config(config_file(paper_csv, data_parts(),
                                            **{"simulation.duration": 1.0})))
    np.testing.assert_array_equal(again.reference.table(t).values,
                                  spec.reference.table(t).values)


# ------------------------------------------------------------------ the config
def test_a_data_reference_in_the_config_names_its_keys():
    bad = {"reference.desired={fle: a.csv, columns: [x, z]}": ("reference.desired.fle",
                                                               "did you mean 'file'"),
           "reference.desired={file: a.csv}": ("reference.desired.columns", "is required"),
           "reference.lower={file: a.csv, columns: [a, b], waypoints: {time: [0, 1], values: "
           "[[0, 0], [1, 1]]}}": ("reference.lower", "exactly one of file"),
           "reference.upper={file: a.csv, columns: [a, b], interpolation: linear}":
               ("reference.upper.interpolation", "'quintic' or 'cubic'"),
           "reference.desired={file: a.csv, columns: [a, b], time_scale: 0}":
               ("reference.desired.time_scale", "greater than 0"),
           "reference.desired={file: a.csv, columns: [a, b], extrapolate: linear}":
               ("reference.desired.extrapolate", "'hold' or 'error'"),
           "reference.desired={waypoints: {time: [0, 1], values: [[0, 0], [1, 1]]}, "
           "columns: [a, b]}": ("reference.desired.columns", "belongs to a file")}
    for assignment, (field, text) in bad.items():
        with pytest.raises(ConfigError, match=text) as e:
            load_config(PAPER, [assignment])
        assert e.value.field == field, assignment


def test_set_reaches_the_time_scale_and_offset_of_a_data_reference(paper_csv):
    path = config_file(paper_csv, data_parts())
    cfg = load_config(path, ["reference.desired.time_scale=1.2",
                             "reference.upper.offset=[0.01, 0.02]"])
    assert cfg.reference.desired.time_scale == 1.2
    assert cfg.reference.upper.offset == [0.01, 0.02]
    assert cfg.reference.lower.time_scale == 1.0


def test_paths_are_relative_to_the_config_file_and_the_run_records_the_data(paper_csv,
                                                                              monkeypatch,
                                                                              tmp_path):
    monkeypatch.chdir(tmp_path)                 # not the config's folder
    path = config_file(paper_csv, data_parts("paper.csv"), **{"simulation.duration": 1.0})
    spec = resolve(load_config(path))
    digest = hashlib.sha256((paper_csv / "paper.csv").read_bytes()).hexdigest()
    for name in COLUMNS:
        recorded = spec.config["reference"][name]
        assert recorded["file"] == str((paper_csv / "paper.csv").resolve())
        assert recorded["sha256"] == digest
    # the recorded config reruns from anywhere, and refuses data that changed since
    rerun = tmp_path / "rerun.yaml"
    rerun.write_text(yaml.safe_dump(spec.config))
    resolve(load_config(rerun))
    changed = dict(spec.config, reference={**spec.config["reference"], "desired": {
        **spec.config["reference"]["desired"], "sha256": "0" * 64}})
    rerun.write_text(yaml.safe_dump(changed))
    with pytest.raises(ConfigError, match="the data changed") as e:
        resolve(load_config(rerun))
    assert e.value.field == "reference.desired.sha256"


def test_columns_are_sized_to_the_task_axes(paper_csv):
    parts = data_parts()
    parts["lower"]["columns"] = ["lower_x"]
    with pytest.raises(ConfigError, match=r"names 1 columns but task.axes has 2 \(x, z\)") as e:
        resolve(load_config(config_file(paper_csv, parts)))
    assert e.value.field == "reference.lower.columns"


def test_waypoints_rows_are_sized_to_the_task_axes(tmp_path):
    way = {"desired": {"waypoints": {"time": [0, 1, 2, 3, 4, 5],
                                     "values": [[0.0, 0.2]] * 5 + [[0.0]]}}}
    with pytest.raises(ConfigError, match=r"has 1 values but task\.axes has 2") as e:
        resolve(load_config(config_file(tmp_path, way)))
    assert e.value.field == "reference.desired.waypoints.values[5]"
    way["desired"]["waypoints"]["values"][-1] = [0.0, 0.2]
    way["desired"]["waypoints"]["time"] = [0, 1, 2, 3, 4]
    with pytest.raises(ConfigError, match="5 times and 6 rows") as e:
        resolve(load_config(config_file(tmp_path, way)))


def test_the_runs_span_must_be_inside_the_data_or_held_with_a_warning(tmp_path):
    write_csv(tmp_path / "short.csv", paper_frame(duration=1.0))
    with pytest.raises(ConfigError, match=r"covers t in \[0, 1\] s .* from 0 to 2 s") as e:
        resolve(load_config(config_file(tmp_path, data_parts("short.csv"),
                                        **{"simulation.duration": 2.0})))
    assert e.value.field == "reference.desired"
    held = resolve(load_config(config_file(tmp_path, data_parts("short.csv",
                                                                extrapolate="hold"),
                                           **{"simulation.duration": 2.0})))
    assert sum("holds its end values" in w for w in held.warnings) == 3
    # time_scale stretches the data over the run: 1 s of data played twice slower covers 2 s
    resolve(load_config(config_file(tmp_path, data_parts("short.csv", time_scale=2.0),
                                    **{"simulation.duration": 2.0})))


def test_assumptions_are_checked_on_the_interpolated_functions(tmp_path):
    frame = paper_frame(duration=2.0)
    late = (frame["t"] > 0.4) & (frame["t"] < 0.6)       # y_d,x is about 0.19 m there
    frame.loc[late, "upper_x"] = 0.5 * frame.loc[late, "yd_x"]   # a box edge below y_d
    write_csv(tmp_path / "bad.csv", frame)
    with pytest.raises(InfeasibleStartError, match=r"at or above its upper bound F_i2 .* "
                       r"on axis x") as e:
        resolve(load_config(config_file(tmp_path, data_parts("bad.csv"),
                                        **{"simulation.duration": 2.0})))
    assert e.value.field == "reference.desired[0]"
    frame = paper_frame(duration=2.0)
    frame["lower_z"] = -0.01                       # F_21 <= 0: Assumption 2
    write_csv(tmp_path / "bad.csv", frame)
    with pytest.raises(InfeasibleStartError, match="F_i1 must be positive") as e:
        resolve(load_config(config_file(tmp_path, data_parts("bad.csv"),
                                        **{"simulation.duration": 2.0})))
    assert e.value.field == "reference.lower[1]"


def test_the_start_must_be_inside_the_box_of_the_data(paper_csv):
    parts = data_parts(extrapolate="error")
    parts["upper"]["offset"] = [-0.006, 0.0]      # F_12(0) = 0.234 < y_1(0) = 0.235
    with pytest.raises(InfeasibleStartError, match="outside its constraint box") as e:
        resolve(load_config(config_file(paper_csv, parts, **{"simulation.duration": 1.0})))
    assert e.value.field == "initial.position[0]"


def test_validate_prints_one_line_naming_an_unreadable_file_and_exits_2(tmp_path):
    (tmp_path / "paper.csv").write_bytes(b"t,yd_x\n0,\xff\n")
    path = config_file(tmp_path, data_parts())
    proc = subprocess.run([sys.executable, "-m", "udetask", "validate", str(path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(tmp_path / "paper.csv") in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_campaign_may_vary_the_time_scale_and_offset_of_a_data_reference(paper_csv):
    from udetask.campaign import plan

    path = config_file(paper_csv, data_parts(), **{
        "simulation.duration": 1.0,
        "campaign": {"runs": 2, "vary": {"reference.desired.time_scale": {"uniform": [0.9, 1.1]},
                                         "reference.lower.offset": {"grid": [0.0, 0.01]}}}})
    p = plan(path)
    assert p.total == 4


# ------------------------------------------------------------------ runs
def _paper_metrics(folder, duration, engine):
    base = {"simulation.duration": duration, "simulation.engine": engine}
    expressions = resolve(load_config(config_file(folder, {}, **base))).run().metrics()
    data = resolve(load_config(config_file(folder, data_parts(), **base))).run().metrics()
    return expressions, data


def _assert_same_table_iii(expressions, data, rtol=1e-5):
    assert expressions.status == data.status == "ok"
    for key in ("rms_error", "max_error"):
        np.testing.assert_allclose(getattr(data, key), getattr(expressions, key), rtol=rtol,
                                   err_msg=key)


def test_the_paper_case_from_a_csv_equals_the_expressions_short(paper_csv):
    _assert_same_table_iii(*_paper_metrics(paper_csv, 2.5, "auto"))


@pytest.mark.slow
def test_the_paper_case_from_a_csv_gives_table_iii_of_the_expressions(paper_csv):
    expressions, data = _paper_metrics(paper_csv, 20.0, "compiled")
    assert expressions.engine == data.engine == "compiled"
    _assert_same_table_iii(expressions, data)


PANDA_WAYPOINTS = {"waypoints": {"time": [0, 4, 8, 12, 16, 20],
                                 "values": [[0.05, 0.0, 0.0866], [0.0, 0.08, 0.0],
                                            [-0.04, 0.0, -0.07], [0.0, -0.08, 0.0],
                                            [0.04, 0.0, 0.07], [0.05, 0.02, 0.0866]]},
                   "interpolation": "cubic"}


def _panda(duration):
    import json

    way = json.dumps(PANDA_WAYPOINTS)          # JSON is YAML
    return resolve(load_config(CONFIGS / "panda.yaml", [f"reference.desired={way}",
                                                        f"simulation.duration={duration}"]))


def test_a_cubic_through_waypoints_runs_on_the_panda_short():
    spec = _panda(1.0)
    m = spec.run().metrics()
    assert m.status == "ok" and m.constraint_violations == 0, m.reason


@pytest.mark.slow
def test_a_cubic_through_waypoints_runs_on_the_panda():
    spec = _panda(20.0)
    ref = spec.reference.table(np.array(PANDA_WAYPOINTS["waypoints"]["time"], float))
    np.testing.assert_allclose(ref.values[:, 0], PANDA_WAYPOINTS["waypoints"]["values"],
                               atol=1e-12)            # through every waypoint
    m = spec.run().metrics()
    assert m.status == "ok" and m.constraint_violations == 0, m.reason
    assert max(m.max_error) < 1e-3


@pytest.mark.slow
def test_the_example_runs_and_the_csv_equals_the_expressions(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "data_reference.py")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    import re

    worst = float(re.search(r"largest relative difference ([\d.e+-]+)", proc.stdout).group(1))
    assert worst < 1e-5, proc.stdout
    assert len(re.findall(r"^\S.*\s+ok\s+RMS", proc.stdout, re.M)) == 3, proc.stdout
    assert list(tmp_path.iterdir()) == []


def test_only_splines_with_a_continuous_second_derivative_are_made():
    t = np.arange(8.0)
    with pytest.raises(ConfigError, match="degree 1 is not one of quintic") as e:
        SampledFunctions(t, t, "reference.desired", degree=1)
    assert e.value.field == "reference.desired.interpolation"


# ------------------------------------------------------------------ what cannot be read right
def _temporal_files(folder, t):
    """Files whose time or value column holds datetimes, durations, dates or times of day."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    us = (t * 1e6).astype("int64")
    parquet = {"duration": ("t", pa.array(us, pa.duration("us"))),
               "timestamp": ("t", pa.array(us, pa.timestamp("us"))),
               "timestamp_tz": ("a", pa.array(us, pa.timestamp("us", tz="UTC"))),
               "date": ("a", pa.array(np.arange(t.size, dtype="int32"), pa.date32())),
               "time": ("t", pa.array(us, pa.time64("us")))}
    for name, (column, array) in parquet.items():
        cols = {"t": pa.array(t), "a": pa.array(np.sin(t))}
        cols[column] = array
        pq.write_table(pa.table(cols), folder / f"{name}.parquet")
        yield folder / f"{name}.parquet", column
    np.savez(folder / "timedelta.npz", t=(t * 1e9).astype("m8[ns]"), a=np.sin(t))
    yield folder / "timedelta.npz", "t"
    np.savez(folder / "datetime.npz", t=t, a=(t * 1e9).astype("M8[ns]"))
    yield folder / "datetime.npz", "a"


def test_a_column_of_datetimes_or_durations_is_refused_never_read_as_nanoseconds(tmp_path):
    """Defect 8: pandas reads a duration or timestamp as nanoseconds, so 1 s became 1e9 s and
    y_d froze; every kind of time value of parquet and npz is refused naming file and column."""
    t = np.arange(0.0, 2.01, 0.01)
    files = list(_temporal_files(tmp_path, t))
    assert len(files) == 7
    for path, column in files:
        with pytest.raises(ConfigError) as e:
            read_columns(path, "t", ["a"], "reference.desired")
        message = str(e.value)
        assert e.value.field == "reference.desired.file", message
        assert str(path) in message and f"column {column!r}" in message, message
        assert "not numbers" in message and "seconds" in message, message
        if column == "t":
            assert "give the times as numbers of seconds" in message, message
        assert "\n" not in message


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_column_of_booleans_is_refused_not_read_as_0_and_1(tmp_path, suffix):
    frame = pd.DataFrame({"t": np.arange(8.0), "a": [True, False] * 4})
    path = tmp_path / f"d{suffix}"
    write_csv(path, frame) if suffix == ".csv" else frame.to_parquet(path)
    with pytest.raises(ConfigError, match=r"column 'a' holds true/false values, not numbers"):
        read_columns(path, "t", ["a"], "reference.desired")


def test_a_duration_time_column_is_refused_by_validate_and_run_writes_nothing(tmp_path):
    frame = paper_frame(duration=2.0)
    frame["t"] = pd.to_timedelta(frame["t"], unit="s")
    frame.to_parquet(tmp_path / "paper.parquet")
    path = config_file(tmp_path, data_parts("paper.parquet"), **{"simulation.duration": 2.0})
    out = tmp_path / "out"
    for args in (["validate", str(path)], ["run", str(path), "--out", str(out), "-q"]):
        proc = subprocess.run([sys.executable, "-m", "udetask", *args], capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "column 't' holds duration[ns]" in lines[0], proc.stderr
        assert str(tmp_path / "paper.parquet") in lines[0]
    assert not out.exists()


def test_a_value_too_large_to_fit_names_its_column_and_sample_without_numpy_warnings():
    """Defect 9: 1e308 overflowed the spline (three numpy warnings, then "undefined at t=0,
    give data that cover the run"); now one error naming the column, the sample and time."""
    t = np.arange(0.0, 2.01, 0.01)
    values = np.column_stack([np.sin(t), np.cos(t)])
    values[20, 1] = 1e308
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigError, match=r"'z' at sample 20 \(t=0.2\) is 1e\+308, too "
                           r"large to fit: the spline through it overflows") as e:
            SampledFunctions(t, values, "reference.upper", columns=["x", "z"])
        assert e.value.field == "reference.upper"
        # 1e300 fits, with finite derivatives, as recorded; played 1e6 times faster its
        # second derivative (S''/s², s = 1e-6) would overflow: refused, naming the time scale
        values[20, 1] = 1e300
        f = SampledFunctions(t, values, "reference.upper", columns=["x", "z"])
        assert np.all(np.isfinite(f.evaluate(np.linspace(0.0, 2.0, 401))))
        with pytest.raises(ConfigError, match=r"'z' at sample 20 .* derivative overflows at "
                           r"time_scale 1e-06"):
            SampledFunctions(t, values, "reference.upper", columns=["x", "z"],
                             time_scale=1e-6)


def test_validate_names_a_value_too_large_in_one_line(tmp_path):
    frame = paper_frame(duration=2.0)
    frame.loc[20, "yd_x"] = 1e308
    write_csv(tmp_path / "paper.csv", frame)
    path = config_file(tmp_path, data_parts(), **{"simulation.duration": 2.0})
    proc = subprocess.run([sys.executable, "-m", "udetask", "validate", str(path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr               # no "warning: overflow encountered"
    assert "reference.desired:" in lines[0] and "'yd_x' at sample 20 (t=0.2)" in lines[0]
    assert "too large to fit" in lines[0] and "cover the run" not in lines[0]


def test_a_value_that_is_not_finite_inside_the_data_is_not_blamed_on_the_span():
    f = SampledFunctions(np.arange(7.0), np.zeros((7, 2)), "reference.desired",
                         columns=["x", "z"])
    times = np.array([0.0, 3.0, 9.0])
    vals = f.evaluate(times)                          # 9 s is beyond the data: NaN
    vals[1, 2, 1] = np.inf
    with pytest.raises(ConfigError, match=r"'z' is not finite at t=3, inside its data") as e:
        f.check_finite(times, vals)
    assert e.value.field == "reference.desired[1]"
    vals[1, 2, 1] = 0.0
    with pytest.raises(ConfigError, match=r"'x' is undefined at t=9 .* cover the run"):
        f.check_finite(times, vals)


def test_times_closer_than_a_spline_resolves_are_refused_naming_the_samples():
    t = np.arange(10.0)
    t[5] = t[4] + 1e-15
    with pytest.raises(ConfigError, match=r"times 4.0 and 4.000000000000001 \(samples 4 and "
                       r"5\) are not distinct enough") as e:
        SampledFunctions(t, np.sin(t), "reference.lower")
    assert e.value.field == "reference.lower"
    t[5] = t[4] + 1e-7                                # 1e-7 s apart over 9 s: resolved
    f = SampledFunctions(t, np.sin(t), "reference.lower")
    np.testing.assert_allclose(f.evaluate(t)[:, 0, 0], np.sin(t), atol=1e-9)


def test_a_folder_is_named_a_folder(tmp_path):
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(ConfigError, match=r"d.csv is a folder, not a data file") as e:
        read_columns(tmp_path / "d.csv", "t", ["a"], "reference.desired")
    assert e.value.field == "reference.desired.file"


def _refused_without_blocking(path):
    """read_columns and file_sha256 of ``path`` in a thread: they must refuse, not block."""
    import threading

    from udetask.data_reference import file_sha256

    outcome = {}

    def attempt():
        try:
            read_columns(path, "t", ["a"], "reference.desired")
        except ConfigError as exc:
            outcome["error"] = exc
        try:
            file_sha256(path)
        except OSError as exc:
            outcome["sha256"] = exc

    worker = threading.Thread(target=attempt, daemon=True)
    worker.start()
    worker.join(timeout=60)               # returns at once unless the read blocks
    assert not worker.is_alive(), f"reading {path} blocked"
    assert "sha256" in outcome
    return outcome["error"]


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_named_and_never_opened_to_block(tmp_path):
    import os

    os.mkfifo(tmp_path / "d.csv")
    os.symlink(tmp_path / "d.csv", tmp_path / "link.csv")
    for name in ("d.csv", "link.csv"):
        error = _refused_without_blocking(tmp_path / name)
        assert "is not a regular file (it is a named pipe (FIFO))" in str(error), str(error)
        assert error.field == "reference.desired.file"


@pytest.mark.skipif(not __import__("os").path.exists("/dev/zero"), reason="no /dev/zero")
def test_a_device_is_named_and_never_read_without_end():
    from pathlib import Path

    error = _refused_without_blocking(Path("/dev/zero"))
    assert "/dev/zero is not a regular file (it is a character device)" in str(error)


def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    from udetask import data_reference

    assert data_reference.MAX_FILE_BYTES == 256 * 2**20        # as the README says
    big = tmp_path / "big.csv"
    with open(big, "wb") as handle:                            # sparse: no disk, no time
        handle.truncate(3 * 2**30)
    monkeypatch.setattr(data_reference, "_read_fd",
                        lambda *a, **k: pytest.fail("read a file over the limit"))
    with pytest.raises(ConfigError, match=r"big.csv has 3072.0 MiB, over the 256 MiB a data "
                       r"file may have") as e:
        read_columns(big, "t", ["a"], "reference.desired")
    assert e.value.field == "reference.desired.file"
    monkeypatch.undo()
    # the limit itself: a file of exactly MAX_FILE_BYTES is read, one byte more is not
    text = b"t,a\n" + b"".join(b"%d,%d\n" % (k, k) for k in range(8))
    (tmp_path / "d.csv").write_bytes(text)
    monkeypatch.setattr(data_reference, "MAX_FILE_BYTES", len(text))
    read_columns(tmp_path / "d.csv", "t", ["a"], "reference.desired")
    (tmp_path / "d.csv").write_bytes(text + b"\n")
    with pytest.raises(ConfigError, match="over the 0 MiB"):
        read_columns(tmp_path / "d.csv", "t", ["a"], "reference.desired")
