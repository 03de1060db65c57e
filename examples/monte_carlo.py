"""Monte Carlo over the true plant: per-link mass and inertia scales drawn around 0.9 with the
config's seed, the proposed controller on each, in parallel processes.

    python examples/monte_carlo.py [runs]
"""

import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from udetask import load_config, resolve

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "twolink.yaml"


def one(seed: int) -> tuple[int, str, float, float]:
    cfg = load_config(CONFIG, [
        f"seed={seed}", "simulation.duration=6",
        "plant.uncertainty={type: inertial, mass_scale: 0.9, mass_spread: 0.3}"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = resolve(cfg).run().metrics()
    return seed, m.status, max(m.max_error), m.min_constraint_margin


if __name__ == "__main__":
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    with ProcessPoolExecutor() as pool:
        results = list(pool.map(one, range(runs)))
    for seed, status, err, margin in results:
        print(f"seed {seed:3d}: {status:>4}, worst MAX error (t > 2 s) {err:.2e} m, "
              f"smallest margin {1000 * margin:.1f} mm")
    errs = np.array([r[2] for r in results])
    ok = sum(r[1] == "ok" for r in results)
    print(f"{ok}/{runs} ok; MAX error median {np.median(errs):.2e}, worst {errs.max():.2e}")
