"""Speed of the closed loop: python benchmarks/run.py [--repeats N] [--out FILE].

For the two-link paper case and the Panda case, each controller: wall time of the whole run,
microseconds per RK4 step and per stage, real-time factor, and the cost split of a stage
(Pinocchio calls, the task-space kernel, the controller, the plant, and the rest: integrator,
reference lookup, checks and logging), medians over repeats, in one process after a warm-up
run.  Also the cold start of `udetask run` (interpreter, imports, build, kernels loaded from
numba's cache) and `udetask compare` against its slowest single controller.  Each run's
Table III metrics are printed with its timings, so a speed-up that changes answers shows.
Figures go to stdout and to a JSON file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from udetask.config import load_config  # noqa: E402
from udetask.spec import resolve  # noqa: E402

CASES = {"twolink": "configs/twolink.yaml", "panda": "configs/panda.yaml"}
CONTROLLERS = ["ude", "adaptive_nn", "idcsmc"]


class Timer:
    """Accumulates the wall time of the wrapped callable."""

    def __init__(self, fn):
        self.fn, self.total, self.calls = fn, 0.0, 0

    def __call__(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **k)
        finally:
            self.total += time.perf_counter() - t0
            self.calls += 1


def pinocchio_cost(robot, states, repeats: int = 3) -> float:
    """Seconds per stage of the Pinocchio calls alone, replayed on logged states."""
    model, data, fid = robot.model, robot.model.createData(), robot.frame_id
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for q, v in states:
            pin.computeAllTerms(model, data, q, v)
            pin.computeCoriolisMatrix(model, data, q, v)
            pin.updateFramePlacements(model, data)
            pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        best = min(best, (time.perf_counter() - t0) / len(states))
    return best


def one_run(config: str, controller: str, overrides: list[str]) -> dict:
    cfg = load_config(ROOT / config, [*overrides, "simulation.on_violation=continue"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = resolve(cfg, controller)
        sim = sc.simulation()
        ev, cp, rs = Timer(sc.robot.evaluate), Timer(sc.controller.compute), Timer(
            sc.plant.respond)
        sc.robot.evaluate, sc.controller.compute, sc.plant.respond = ev, cp, rs
        t0 = time.perf_counter()
        res = sim.run()
        wall = time.perf_counter() - t0
    m = res.metrics()
    steps = round(res.t_end / cfg.simulation.dt)
    stages = ev.calls
    states = [(sc.robot.configuration(q), dq) for q, dq in
              zip(res.series["q"][::20], res.series["dq"][::20])]
    pin_s = pinocchio_cost(sc.robot, states)
    per_stage = wall / max(stages, 1)
    split = {"pinocchio": pin_s, "task_terms_kernel": ev.total / stages - pin_s,
             "controller": cp.total / stages, "plant": rs.total / stages}
    split["integrator_logging_rest"] = per_stage - sum(split.values())
    return {"wall_s": wall, "steps": steps, "stages": stages, "t_end": res.t_end,
            "us_per_step": 1e6 * wall / max(steps, 1), "us_per_stage": 1e6 * per_stage,
            "real_time_factor": res.t_end / wall,
            "split_us_per_stage": {k: 1e6 * v for k, v in split.items()},
            "status": m.status, "rms_error": m.rms_error, "max_error": m.max_error}


def median_of(runs: list[dict]) -> dict:
    out = dict(runs[0])
    for key in ("wall_s", "us_per_step", "us_per_stage", "real_time_factor"):
        out[key] = statistics.median(r[key] for r in runs)
    out["split_us_per_stage"] = {k: statistics.median(r["split_us_per_stage"][k] for r in runs)
                                 for k in runs[0]["split_us_per_stage"]}
    out["repeats"] = len(runs)
    return out


def cold_start(config: str, repeats: int) -> dict:
    """Wall time of the whole `udetask run` command, interpreter start included."""
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "udetask", "run", str(ROOT / config),
                            "--out", f"{tmp}/r{i}", "--quiet"], check=False,
                           capture_output=True)
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import udetask.cli, udetask.spec"],
                       check=True)
        imports = time.perf_counter() - t0
    return {"command_wall_s": statistics.median(times), "imports_s": imports}


def compare_wall(config: str) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "udetask", "compare", str(ROOT / config),
                        "--out", f"{tmp}/c", "--quiet"], check=False, capture_output=True)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results.json"))
    ap.add_argument("--cases", default=",".join(CASES))
    args = ap.parse_args()
    report = {"machine": {"python": platform.python_version(), "cpu": platform.processor()
                          or platform.machine(), "cores": os.cpu_count(),
                          "pinocchio": pin.__version__, "numpy": np.__version__},
              "cases": {}}
    for case in args.cases.split(","):
        config = CASES[case]
        report["cases"][case] = {}
        for ctrl in CONTROLLERS:
            one_run(config, ctrl, ["simulation.duration=1"])          # warm-up (kernels)
            runs = [one_run(config, ctrl, []) for _ in range(args.repeats)]
            r = median_of(runs)
            report["cases"][case][ctrl] = r
            sp = r["split_us_per_stage"]
            print(f"{case:8s} {ctrl:12s} {r['wall_s']:6.2f} s  {r['us_per_step']:7.1f} us/step "
                  f"{r['real_time_factor']:6.1f}x real time | per stage: "
                  f"pinocchio {sp['pinocchio']:.1f}, task kernel {sp['task_terms_kernel']:.1f}, "
                  f"controller {sp['controller']:.1f}, plant {sp['plant']:.1f}, rest "
                  f"{sp['integrator_logging_rest']:.1f} us | {r['status']}, RMS "
                  f"{', '.join(f'{v:.6f}' for v in r['rms_error'])}", flush=True)
        cs = cold_start(config, args.repeats)
        report["cases"][case]["cold_start"] = cs
        print(f"{case:8s} cold `udetask run` (interpreter + imports + build + run + files): "
              f"{cs['command_wall_s']:.2f} s, of which imports {cs['imports_s']:.2f} s",
              flush=True)
    if "twolink" in report["cases"]:
        wall = compare_wall(CASES["twolink"])
        slowest = max(report["cases"]["twolink"][c]["wall_s"] for c in CONTROLLERS)
        total = sum(report["cases"]["twolink"][c]["wall_s"] for c in CONTROLLERS)
        report["compare_twolink"] = {"wall_s": wall, "slowest_single_run_s": slowest,
                                     "sum_of_runs_s": total}
        print(f"compare (twolink, 3 controllers, {os.cpu_count()} cores): {wall:.2f} s wall; "
              f"slowest single run {slowest:.2f} s, sum of the three {total:.2f} s")
    if {"twolink", "panda"} <= set(report["cases"]):
        ratio = (report["cases"]["panda"]["ude"]["us_per_step"]
                 / report["cases"]["twolink"]["ude"]["us_per_step"])
        report["panda_over_twolink_per_step"] = ratio
        print(f"Panda / two-link cost per step (ude): {ratio:.2f}")
    Path(args.out).write_text(json.dumps(report, indent=2))
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
