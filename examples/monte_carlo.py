"""Monte Carlo over the true plant: per-link mass and inertia scales drawn around 0.9 (spread
0.3) from each seed, the proposed controller on each, 6 s of the paper's case per run, in
parallel processes.  It shows that the UDE controller keeps its box and its accuracy on plants
it does not know: every run should end ``ok`` with 0 samples outside the box.

    python examples/monte_carlo.py [runs]        # 6 runs (seeds 0-5) by default
"""

import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from udetask import load_config, resolve

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "twolink.yaml"


RUNS = 6


def one(seed: int) -> tuple[int, str, float, float, int]:
    cfg = load_config(CONFIG, [
        f"seed={seed}", "simulation.duration=6",
        "plant.uncertainty={type: inertial, mass_scale: 0.9, mass_spread: 0.3}"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = resolve(cfg).run().metrics()
    return seed, m.status, max(m.max_error), m.min_constraint_margin, m.constraint_violations


if __name__ == "__main__":
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else RUNS
    start = time.perf_counter()
    with ProcessPoolExecutor() as pool:
        results = list(pool.map(one, range(runs)))
    wall = time.perf_counter() - start
    for seed, status, err, margin, outside in results:
        print(f"seed {seed:3d}: {status:>4}, worst MAX error (t > 2 s) {err:.2e} m, "
              f"smallest margin {1000 * margin:.1f} mm, {outside} samples outside the box")
    errs = np.array([r[2] for r in results])
    ok = sum(r[1] == "ok" for r in results)
    print(f"{ok}/{runs} ok in {wall:.1f} s; MAX error median {np.median(errs):.2e} m, "
          f"worst {errs.max():.2e} m; {sum(r[4] for r in results)} samples outside the box")
