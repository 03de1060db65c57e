"""Speed of the closed loop: python benchmarks/run.py [--repeats N] [--configs a,b] [--out F].

For every config in configs/ and every built-in controller, at the config's own duration:

* the compiled loop (udetask._engine): wall time of the run, µs per RK4 step, real-time
  factor (median over repeats, after a warm-up), and where a stage's time goes (Pinocchio's
  calls alone, the rest of the task-space terms, the law, the plant, the integrator, checks,
  logging and Python's part: the reference tables and the recorder);
* the whole `udetask run CONFIG` process (interpreter start, imports, checks, the run, the
  results folder) with the config's own controller, median of repeats, and whether that
  process imported sympy;
* `udetask compare` on the paper case, whole process, figures included.

Each run's status and RMS error are printed beside its timings, so a speed-up that changes
answers shows (the golden metrics pin them: tests/test_golden_metrics.py).  Figures go to
stdout and to a JSON file.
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

from udetask.errors import ConfigError  # noqa: E402
from udetask.loading import load_config  # noqa: E402
from udetask.sim import compiled  # noqa: E402
from udetask.spec import resolve  # noqa: E402

CONTROLLERS = ["ude", "adaptive_nn", "idcsmc"]
#: the ``udetask`` program (its console script's function), saying at exit whether sympy was
#: imported (an exit handler: the program leaves without Python's finalisation)
PROBE = ("import atexit, sys; sys.argv = ['udetask'] + sys.argv[1:]; "
         "atexit.register(lambda: print('IMPORTED', 'sympy' in sys.modules, file=sys.stderr))\n"
         "from udetask.__main__ import command\ncommand()")


def spec_for(config: Path, controller: str):
    """The resolved run, or None when the config refuses this controller (printed)."""
    cfg = load_config(config, ["simulation.on_violation=continue"])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return resolve(cfg, controller)
    except ConfigError as exc:
        print(f"{config.stem:8s} {controller:12s} refused: {exc.field}: {exc.detail[:90]}")
        return None


def stage_split(spec, result, repeats: int = 2000) -> dict[str, float]:
    """µs per call of the parts of one compiled stage, at a state of the run; ``stage_C``:
    the same stage with the Coriolis matrix formed (the terms before the lighter passes)."""
    sim = spec.simulation()
    loop = compiled.build_loop(sim).loop
    with_c = compiled.loop_settings(sim)
    with_c.coriolis_matrix = True
    baseline = compiled.build_loop(sim, with_c).loop
    i = result.time.shape[0] // 2
    q = spec.robot.configuration(result.series["q"][i])
    v = np.ascontiguousarray(result.series["dq"][i])
    z = np.asarray(loop.initial_state(spec.q0, spec.v0), float)
    ref = spec.reference.table(np.array([result.time[i]])).values[0]
    dist = spec.plant.disturbance_table(np.array([result.time[i]]))[0]
    parts, parts_c = [], []
    for _ in range(5):           # interleaved: this VM's speed drifts
        parts.append(loop.time_parts(q, v, z, np.ascontiguousarray(ref),
                                     np.ascontiguousarray(dist), repeats))
        parts_c.append(baseline.time_parts(q, v, z, np.ascontiguousarray(ref),
                                           np.ascontiguousarray(dist), repeats))
    pinocchio_us, terms_us, law_us, plant_us, stage_us = np.min(parts, axis=0)   # least noise
    pinocchio_c, terms_c, _, _, stage_c = np.min(parts_c, axis=0)
    return {"pinocchio": pinocchio_us, "task_terms_rest": terms_us - pinocchio_us,
            "law": law_us, "plant": plant_us, "stage": stage_us, "stage_C": stage_c,
            "pinocchio_C": pinocchio_c, "task_terms_rest_C": terms_c - pinocchio_c}


def timed(sim, runner) -> tuple[float, object]:
    t0 = time.perf_counter()
    res = runner()
    return time.perf_counter() - t0, res


def bench_run(spec, repeats: int) -> dict:
    sim = spec.simulation()
    sim.run()                                         # warm-up
    walls, res = [], None
    for _ in range(repeats):
        wall, res = timed(sim, sim.run)
        walls.append(wall)
    steps = max(1, round(res.t_end / spec.settings.dt))     # a run may stop early
    wall = statistics.median(walls)
    split = stage_split(spec, res)
    per_step = 1e6 * wall / steps
    split["per_step_outside_stages"] = per_step - 4.04 * split["stage"]   # 4 stages + checks
    m = res.metrics()
    return {"wall_s": wall, "steps": steps, "us_per_step": per_step,
            "real_time_factor": res.t_end / wall, "split_us": split,
            "status": m.status, "rms_error": m.rms_error}


def _timed_processes(argv: list[str], repeats: int) -> tuple[list[float], str]:
    """Wall times of ``repeats`` processes ``python -c ARGV`` (``{i}`` in an argument: the
    process's index), after one unmeasured one, and the last one's stderr.  They keep
    Python's bytecode cache, as a user's do: PYTHONDONTWRITEBYTECODE (set on some CI and
    sandbox machines) is left out of their environment, since with it every process compiles
    udetask's sources again (0.1-0.2 s on the 2-core VM); the unmeasured process writes it."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    times, stderr = [], ""
    for i in range(-1, repeats):
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", *(a.replace("{i}", str(i)) for a in argv)],
                             capture_output=True, text=True, env=env, check=False)
        if i >= 0:
            times.append(time.perf_counter() - t0)
            stderr = out.stderr
    return times, stderr


def whole_process(config: Path, repeats: int, *command: str) -> dict:
    """Median wall time of `udetask COMMAND CONFIG --out ... --quiet`, interpreter included,
    and whether sympy was imported."""
    with tempfile.TemporaryDirectory() as tmp:
        times, stderr = _timed_processes([PROBE, *command, str(config), "--out",
                                          f"{tmp}/r{{i}}", "--quiet"], repeats)
    imported = next((ln for ln in stderr.splitlines() if ln.startswith("IMPORTED")),
                    "IMPORTED ?")
    _, sympy = imported.split()
    return {"wall_s": statistics.median(times), "sympy_imported": sympy == "True"}


def import_floor(repeats: int) -> dict:
    """Median wall time of a process that only starts Python and imports what every run
    needs before it can do anything (numpy, Pinocchio's bindings, pydantic): the floor under
    a whole ``udetask run`` process on this machine, measured beside it."""
    times, _ = _timed_processes(["import numpy, pinocchio, pydantic"], repeats)
    return {"wall_s": statistics.median(times)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--configs", default="", help="comma-separated config names (default all)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results.json"))
    args = ap.parse_args()
    names = [n for n in args.configs.split(",") if n] or sorted(
        p.stem for p in (ROOT / "configs").glob("*.yaml"))
    report = {"machine": {"python": platform.python_version(),
                          "cpu": platform.processor() or platform.machine(),
                          "cores": os.cpu_count(), "pinocchio": pin.__version__,
                          "numpy": np.__version__, "load_average": os.getloadavg()},
              "configs": {}}
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; µs per RK4 step "
          "(4 stages), real-time factor, and a stage's parts in µs")
    for name in names:
        config = ROOT / "configs" / f"{name}.yaml"
        entry = report["configs"][name] = {}
        for ctrl in CONTROLLERS:
            spec = spec_for(config, ctrl)
            if spec is None:
                continue
            r = entry[ctrl] = bench_run(spec, args.repeats)
            sp = r["split_us"]
            print(f"{name:8s} {ctrl:12s} compiled {r['wall_s']:6.3f} s {r['us_per_step']:6.1f} "
                  f"us/step {r['real_time_factor']:6.1f}x RT"
                  f" | stage {sp['stage']:.2f} = pinocchio {sp['pinocchio']:.2f} + terms "
                  f"{sp['task_terms_rest']:.2f} + law {sp['law']:.2f} + plant {sp['plant']:.2f};"
                  f" stage / Pinocchio's calls alone {sp['stage'] / sp['pinocchio']:.2f};"
                  f" with the Coriolis matrix {sp['stage_C']:.2f} = {sp['pinocchio_C']:.2f} + "
                  f"{sp['task_terms_rest_C']:.2f} + ...;"
                  f" per step outside stages {sp['per_step_outside_stages']:.2f} | "
                  f"{r['status']} RMS "
                  f"{', '.join(f'{v:.6f}' for v in r['rms_error'])}", flush=True)
        floor = entry["import_floor"] = import_floor(args.repeats)
        cold = entry["udetask_run"] = whole_process(config, args.repeats, "run")
        print(f"{name:8s} whole `udetask run` process: {cold['wall_s']:.2f} s (sympy imported: "
              f"{cold['sympy_imported']}); a process importing only numpy, Pinocchio and "
              f"pydantic: {floor['wall_s']:.2f} s", flush=True)
    paper = ROOT / "configs" / "twolink.yaml"
    cmp_ = report["compare_twolink"] = whole_process(paper, args.repeats, "compare")
    floor = report["import_floor"] = import_floor(args.repeats)
    print(f"whole `udetask compare configs/twolink.yaml` process (3 controllers, figures): "
          f"{cmp_['wall_s']:.2f} s; a process importing only numpy, Pinocchio and pydantic: "
          f"{floor['wall_s']:.2f} s; load average {os.getloadavg()[0]:.2f}", flush=True)
    Path(args.out).write_text(json.dumps(report, indent=2))
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
