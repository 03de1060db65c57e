"""Every arm config at its own step and at a tenth of it: python benchmarks/arms.py [--jobs K].

Prints the README's arm table (markdown): status, MAX error after 2 s at dt and at dt/10 and
their largest relative difference, box violations, smallest margin, log samples beyond the
URDF's position and velocity limits, and the largest local-error estimate of the accuracy
monitor.  Each run is a whole `udetask run` of the config as shipped.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ["twolink", "panda", "ur3", "ur5", "ur10", "z1", "so100", "so101"]


def run(config: str, fine: bool, tmp: str) -> dict:
    import yaml

    dt = yaml.safe_load((ROOT / "configs" / f"{config}.yaml").read_text())["simulation"]["dt"]
    args = [sys.executable, "-m", "udetask", "run", str(ROOT / "configs" / f"{config}.yaml"),
            "--out", f"{tmp}/{config}-{fine}", "--quiet", "--json"]
    if fine:
        args += ["--set", f"simulation.dt={dt / 10:g}"]
    out = subprocess.run(args, capture_output=True, text=True).stdout
    return json.loads(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    args = ap.parse_args()
    names = args.configs.split(",")
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        coarse = {c: pool.submit(run, c, False, tmp) for c in names}
        fine = {c: pool.submit(run, c, True, tmp) for c in names}
        print("| config | joints | status | MAX error t > 2 s, dt | same, dt/10 | difference "
              "| box violations | min margin | joint-limit samples (position, velocity) | "
              "largest local error (rad) |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for c in names:
            d, f = coarse[c].result(), fine[c].result()
            j = d["joint_limit_violations"]
            diff = max(abs(a - b) / b for a, b in zip(d["max_error"], f["max_error"]))
            e = ", ".join
            print(f"| `configs/{c}.yaml` | {len(d['joints'])} | {d['status']} | "
                  f"{e(f'{x:.1e}' for x in d['max_error'])} | "
                  f"{e(f'{x:.1e}' for x in f['max_error'])} | {100 * diff:.1f} % | "
                  f"{d['constraint_violations']} | {1000 * d['min_constraint_margin']:.1f} mm | "
                  f"{j['position']['samples']}, {j['velocity']['samples']} | "
                  f"{d['accuracy']['max_local_error']:.0e} |", flush=True)


if __name__ == "__main__":
    main()
