"""Track a path recorded as CSV: the paper's y_d and box read back from samples every 10 ms.

    python examples/data_reference.py

``examples/data/twolink_path.csv`` holds the paper's y_d(t) and constraint functions F(t)
(configs/twolink.yaml) sampled every 10 ms for 6 s, as a recording or a planner would give
them.  Each of ``reference.desired``, ``lower`` and ``upper`` names its columns; a quintic
spline through the samples, with its exact derivatives, feeds the controller.  The run equals
the one with the expressions, and ``time_scale`` plays the same recording 25 % slower.
"""

import json
from pathlib import Path

from udetask import load_config, resolve

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / "configs" / "twolink.yaml"
DATA = HERE / "data" / "twolink_path.csv"
COLUMNS = {"desired": ["x", "z"], "lower": ["lower_x", "lower_z"],
           "upper": ["upper_x", "upper_z"]}


def from_data(**settings):
    """``--set`` overrides that read y_d and the box from the CSV (the path as a YAML
    string: JSON's quoting is valid YAML)."""
    extra = "".join(f", {k}: {v}" for k, v in settings.items())
    return [f"reference.{name}={{file: {json.dumps(str(DATA))}, columns: [{', '.join(cols)}]"
            f"{extra}}}" for name, cols in COLUMNS.items()]


def report(label, overrides):
    cfg = load_config(CONFIG, ["simulation.duration=4", *overrides])
    spec = resolve(cfg)
    m = spec.run().metrics()
    print(f"{label:<34} {m.status:>3}  RMS {m.rms_error[0]:.6f} {m.rms_error[1]:.7f}  "
          f"MAX(t>2s) {m.max_error[0]:.3e} {m.max_error[1]:.3e}")
    return m, spec


expressions, _ = report("expressions of t", [])
recorded, spec = report("CSV, quintic spline", from_data())
slower, _ = report("CSV played 25 % slower", from_data(time_scale=1.25))
worst = max(abs(a - b) / abs(a) for a, b in zip(expressions.rms_error + expressions.max_error,
                                                recorded.rms_error + recorded.max_error))
print(f"CSV against expressions: largest relative difference {worst:.1e}")
print(f"config.yaml records the data: {spec.config['reference']['desired']['sha256'][:16]}... "
      f"(sha256 of {DATA.name})")
