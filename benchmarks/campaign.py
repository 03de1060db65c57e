"""Campaign throughput: python benchmarks/campaign.py [--runs 64] [--duration 5].

A campaign of ``--runs`` runs of the paper's two-link case (the UDE controller, mass scale and
disturbance amplitude drawn) on the local process pool and on a Dask LocalCluster with as
many single-threaded worker processes, each after a warm-up.  Prints runs per second, the
machine's load, and the campaign ratio: wall / (sum of the runs' own loop times / workers),
the loop time being each run's simulation alone (its ``wall_time_s``); 1.0 is a campaign that
costs nothing but its runs' loops (the target is at most 1.3).  Also the parallel efficiency
against the runs' whole time in their workers (resolve + simulate).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from udetask import campaign  # noqa: E402
from udetask.campaign.execute import chunk_size  # noqa: E402


def overrides(runs: int, duration: float) -> list[str]:
    return [f"simulation.duration={duration}", "simulation.on_violation=continue",
            "parameters={A: 1.0}", "plant.disturbance=['A*sin(t)', 'A*sin(t)']",
            f"campaign={{runs: {runs}, seed: 1, controllers: [ude], vary: "
            "{plant.uncertainty.inertia: {uniform: [0.8, 1.2]}, parameters.A: "
            "{uniform: [0.0, 2.0]}}}"]


def measure(plan, workers: int, executor=None) -> dict:
    t0 = time.perf_counter()
    df = campaign.run(plan, executor=executor, workers=workers)
    wall = time.perf_counter() - t0
    busy = float(df["run_wall_s"].sum())
    loops = float(df["wall_time_s"].sum())
    return {"runs": len(df), "wall_s": wall, "runs_per_s": len(df) / wall,
            "efficiency": busy / (workers * wall), "ok": int((df["status"] == "ok").sum()),
            "loops_s": loops, "ratio": wall / (loops / workers)}


def report(name: str, r: dict, workers: int) -> None:
    print(f"{name}: {r['wall_s']:.2f} s wall, {r['runs_per_s']:.1f} runs/s; the runs' own "
          f"loops {r['loops_s']:.2f} s / {workers} workers = {r['loops_s'] / workers:.2f} s: "
          f"campaign ratio {r['ratio']:.2f} (target <= 1.3); parallel efficiency "
          f"{r['efficiency']:.2f}; {r['ok']} ok; load {os.getloadavg()[0]:.2f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    plan = campaign.plan(ROOT / "configs" / "twolink.yaml", overrides(args.runs, args.duration))
    warm = campaign.plan(ROOT / "configs" / "twolink.yaml", overrides(4 * args.workers, 0.5))
    print(f"{args.runs} runs of {args.duration:g} s (two-link, UDE), {args.workers} workers, "
          f"{os.cpu_count()} cores, chunks of {chunk_size(plan)} run(s)")
    campaign.run(warm, workers=args.workers)
    report("local process pool", measure(plan, args.workers), args.workers)
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        print("Dask: not installed (pip install 'udetask[cluster]')")
        return
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        executor = client.get_executor()
        campaign.run(warm, executor=executor, workers=args.workers)
        d = measure(plan, args.workers, executor)
    report("Dask LocalCluster", d, args.workers)


if __name__ == "__main__":
    main()
