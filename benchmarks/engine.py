"""What the one compiled loop costs for each way a run can go (issue: one engine).

Prints, measured in one run on this machine, the loop time (the engine's own: wall time of
``Simulation.run`` minus nothing, best of a few) of

* the paper case, continuous control, against the same at a 1 ms control period (sampled-data
  control in the engine), with actuator dynamics, and on the MuJoCo plant (MuJoCo's
  mj_forward called by the engine through its C API at every stage);
* ``examples/custom_controller.py``'s task-space PD (a numpy plugin inside the compiled loop)
  against the built-in UDE, per step, on the same arm and duration.

    python benchmarks/engine.py
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from udetask.loading import load_config  # noqa: E402
from udetask.spec import resolve  # noqa: E402

CONFIG = ROOT / "configs" / "twolink.yaml"


def loop_time(overrides: list[str], controller: str | None = None, repeats: int = 3
              ) -> tuple[float, str, str, int]:
    """Best wall time of the run itself (resolution excluded), its engine, law and steps."""
    spec = resolve(load_config(CONFIG, overrides), controller)
    best = float("inf")
    result = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = spec.run()
        best = min(best, time.perf_counter() - t0)
    assert result is not None
    return best, result.engine, result.law, spec.settings.steps


def main() -> int:
    duration = "simulation.duration=5"
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    base, engine, law, steps = loop_time([duration])
    print(f"paper case, continuous:          {base:7.3f} s ({engine} loop, {law} law, "
          f"{1e6 * base / steps:.2f} µs/step)")
    rows = [("1 ms control period", ["control.period=0.001"]),
            ("1 ms period, 1 ms delay, noise", ["control.period=0.001", "control.delay=0.001",
                                                "control.noise.q=1e-5"]),
            ("5 ms actuator lag", ["plant.actuator={time_constant: 0.005}"])]
    for name, extra in rows:
        t, engine, law, _ = loop_time([duration, *extra])
        base = min(base, loop_time([duration])[0])     # (the baseline again, beside it)
        print(f"{name + ':':32s} {t:7.3f} s ({engine} loop, {law} law): {t / base:.2f}x "
              "the continuous run")
    if importlib.util.find_spec("mujoco") is not None:
        t, engine, law, _ = loop_time([duration, "plant.engine=mujoco",
                                       "plant.uncertainty={type: inertial, mass_scale: 1.0}"],
                                      repeats=1)
        print(f"{'MuJoCo plant:':32s} {t:7.3f} s ({engine} loop, {law} law): {t / base:.2f}x")
    else:
        print("MuJoCo plant: mujoco is not installed (pip install 'udetask[mujoco]')")
    sys.path.insert(0, str(ROOT / "examples"))
    import custom_controller  # (registers the plugin)

    from udetask.controllers.base import Controller

    plugin = next(c for c in vars(custom_controller).values() if isinstance(c, type)
                  and issubclass(c, Controller) and c.__module__ == custom_controller.__name__)

    # interleaved, best of each (this VM's speed drifts within seconds)
    ude = pd = float("inf")
    for _ in range(4):
        t, engine, law, steps = loop_time(["simulation.duration=2"])
        ude = min(ude, t)
        t, engine_pd, law_pd, _ = loop_time(["simulation.duration=2"],
                                            controller=plugin.name)
        pd = min(pd, t)
    print(f"built-in UDE:  {1e6 * ude / steps:7.2f} µs/step ({engine} loop, {law} law)")
    print(f"numpy plugin:  {1e6 * pd / steps:7.2f} µs/step ({engine_pd} loop, {law_pd} law): "
          f"{pd / ude:.1f}x the UDE")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
