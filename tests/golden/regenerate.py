"""Regenerate ``tests/golden/metrics.json``: the metrics of a fixed set of runs.

    python tests/golden/regenerate.py          # writes tests/golden/metrics.json
    python tests/golden/regenerate.py --check  # compares instead of writing (exit 1 on change)

The file pins udetask's answers: ``tests/test_golden_metrics.py`` runs every case and demands
the same metrics to 1e-12 relative.  Regenerate it only when a change is *meant* to change an
answer (a fixed defect, a new default), say so in the commit message, and show the old and new
figures side by side there; a refactoring or a speed-up must pass against the file as it is.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
FILE = HERE / "metrics.json"

#: name -> (config in configs/, overrides, controller, slow)
CASES = {
    "ude": ("twolink.yaml", ["simulation.duration=3"], "ude", False),
    "ude_literal": ("twolink.yaml", ["simulation.duration=3", "controller.ude_input=commanded"],
                    "ude", False),
    "ude_paper_sign": ("twolink.yaml", ["simulation.duration=3", "controller.mu2_sign=paper"],
                       "ude", False),
    "adaptive_nn": ("twolink.yaml", ["simulation.duration=3", "simulation.on_violation=continue"],
                    "adaptive_nn", False),
    "idcsmc": ("twolink.yaml", ["simulation.duration=3", "simulation.on_violation=continue"],
               "idcsmc", False),
    "ude_inertial": ("twolink.yaml", ["simulation.duration=3",
                                      "plant.uncertainty={type: inertial, mass_scale: 0.9}"],
                     "ude", False),
    "panda_ude": ("panda.yaml", ["simulation.duration=1"], "ude", False),
    "panda_adaptive_nn": ("panda.yaml", ["simulation.duration=1"], "adaptive_nn", False),
    "ur5_idcsmc": ("ur5.yaml", ["simulation.duration=1"], "idcsmc", False),
    "z1_ude": ("z1.yaml", ["simulation.duration=1"], "ude", False),
    # the README's Table III: the paper case, whole 20 s, as `udetask compare` runs it
    "paper_ude": ("twolink.yaml", ["simulation.on_violation=continue"], "ude", True),
    "paper_adaptive_nn": ("twolink.yaml", ["simulation.on_violation=continue"], "adaptive_nn",
                          True),
    "paper_idcsmc": ("twolink.yaml", ["simulation.on_violation=continue"], "idcsmc", True),
}

#: the metrics pinned (every number a run's answer depends on; not wall time or versions)
KEYS = ("status", "t_end", "samples", "rms_error", "max_error", "constraint_violations",
        "min_constraint_margin", "min_constraint_margin_time", "tau_commanded_max",
        "tau_applied_max", "saturated_fraction", "disturbance_estimate_rms_error",
        "disturbance_rms")


def run_case(name: str) -> dict:
    """The pinned metrics of one case, as plain JSON data (udetask's one loop: the engine)."""
    sys.path.insert(0, str(ROOT))
    from udetask.api import simulate

    config, overrides, controller, _ = CASES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = simulate(ROOT / "configs" / config, overrides,
                           controller=controller).metrics()
    data = metrics.to_json()
    return {k: data[k] for k in KEYS if k in data}


def same(a: object, b: object, rtol: float = 1e-12) -> bool:
    """Equal metrics: the same keys and strings, numbers to ``rtol``."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k], rtol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y, rtol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= rtol * max(abs(a), abs(b)) + 1e-15
    return a == b


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args()
    got = {"_about": "written by tests/golden/regenerate.py; see its docstring for when",
           **{name: {"config": c, "overrides": o, "controller": k, "slow": s,
                     "metrics": run_case(name)}
              for name, (c, o, k, s) in CASES.items()}}
    if args.check:
        old = json.loads(FILE.read_text())
        changed = [n for n in CASES if not same(old.get(n, {}).get("metrics"),
                                                got[n]["metrics"])]
        print("unchanged" if not changed else f"changed: {', '.join(changed)}")
        return 1 if changed else 0
    FILE.write_text(json.dumps(got, indent=1) + "\n")
    print(f"wrote {FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
