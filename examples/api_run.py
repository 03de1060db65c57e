"""Run the paper's case from Python, change a gain, and compare the Table III metrics.

    python examples/api_run.py
"""

from pathlib import Path

from udetask import load_config, resolve

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "twolink.yaml"

for c2 in (50.0, 100.0, 200.0):
    cfg = load_config(CONFIG, [f"controller.c2={c2}", "simulation.duration=6"])
    result = resolve(cfg).run()
    m = result.metrics()
    print(f"c2={c2:5.0f}: status {m.status:>4}, RMS {m.rms_error[0]:.5f} "
          f"{m.rms_error[1]:.6f}, MAX(t>{m.max_error_after:g}s) {m.max_error[0]:.2e} "
          f"{m.max_error[1]:.2e}, min margin {1000 * m.min_constraint_margin:.1f} mm")
