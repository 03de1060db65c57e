"""The paper's controller driving a MuJoCo simulation: MuJoCo steps the arm with ``mj_step``
(its own integrator and timestep) and the udetask controller runs at 1 kHz from ``qpos``,
``qvel``.  Needs ``pip install "udetask[mujoco]"``.

    python examples/mujoco_loop.py [duration_s]

The arm is the paper's two-link arm with 10 % lighter links (``plant.uncertainty: {type:
inertial, mass_scale: 0.9}``, the uncertainty MuJoCo can represent), τ_d = [sin t, sin t] and
the torque limit U_m.  The comparison is udetask's own run on the MuJoCo plant
(``plant.engine: mujoco``): there MuJoCo only gives q̈ and udetask's RK4 integrates it at
``simulation.dt`` with τ_d evaluated at every RK4 stage.  Here MuJoCo integrates itself, so the
difference in the metrics is the integrator's: semi-implicit Euler (MuJoCo's default) is first
order, its RK4 is fourth order but holds ``qfrc_applied`` (τ_d included) over the step.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from udetask import controller, simulate

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "twolink.yaml"
OVERRIDES = ["control.period=0.001", "plant.engine=mujoco",
             "plant.uncertainty={type: inertial, mass_scale: 0.9}"]


def mujoco_loop(duration: float, integrator: str, timestep: float) -> dict[str, np.ndarray]:
    """MuJoCo steps the arm at ``timestep`` with ``integrator``; ctl.step every 1 ms."""
    import mujoco

    overrides = [*OVERRIDES, f"simulation.duration={duration}"]
    ctl = controller.load(CONFIG, overrides)
    # the MuJoCo model udetask's MuJoCo plant built from the URDF (masses scaled, contacts
    # and joint limits off, Pinocchio's gravity): both runs step the same arm
    plant = ctl.spec.plant
    model = plant.model
    model.opt.integrator = getattr(mujoco.mjtIntegrator, integrator)
    model.opt.timestep = timestep
    data = mujoco.MjData(model)
    qpos, dofs = np.array(plant.qpos), np.array(plant.dofs)
    limit = ctl.torque_limit
    q0, v0 = ctl.initial_measurement()
    data.qpos[qpos], data.qvel[dofs] = q0, v0
    kin = pin.buildModelFromUrdf(str(ROOT / "robots" / "twolink.urdf"))
    kd, tip, neutral = kin.createData(), kin.getFrameId("tip"), pin.neutral(kin)
    per_instant = int(round(ctl.period / timestep))
    log_every = int(round(0.01 / timestep))
    steps = int(round(duration / timestep))
    ctl.reset(0.0, q0, v0)
    times, ys, yds = [], [], []
    tau = np.zeros(2)
    for k in range(steps + 1):
        t = k * timestep
        q, v = data.qpos[qpos].copy(), data.qvel[dofs].copy()
        if k % per_instant == 0:
            tau = ctl.step(t, q, v)
        if k % log_every == 0:
            pin.framesForwardKinematics(kin, kd, pin.integrate(kin, neutral, q))  # (cos, sin)
            times.append(t)
            ys.append(kd.oMf[tip].translation[[0, 2]])
            yds.append([0.2 * np.sin(np.pi * t), 0.2 * np.cos(np.pi * t)])
        if k == steps:
            break
        data.qfrc_applied[dofs] = np.clip(tau, -limit, limit) + np.sin(t)   # U(τ) + τ_d
        mujoco.mj_step(model, data)
    return {"t": np.array(times), "y": np.array(ys), "yd": np.array(yds)}


def table3(log: dict[str, np.ndarray], after: float = 2.0) -> np.ndarray:
    """Table III's RMS (every logged sample) and MAX (t > ``after``) of e3 = y - y_d."""
    e = log["y"] - log["yd"]
    late = e[log["t"] > after]          # (none in a run of `after` s or less: NaN, as udetask)
    return np.concatenate([np.sqrt(np.mean(e**2, axis=0)),
                           np.max(np.abs(late), axis=0) if len(late) else
                           np.full(e.shape[1], np.nan)])


def main(duration: float = 20.0) -> dict[str, float]:
    reference = simulate(CONFIG, [*OVERRIDES, f"simulation.duration={duration}"]).metrics()
    ours = np.array([*reference.rms_error, *reference.max_error])
    print(f"{'':34s}{'RMS e31':>11s}{'RMS e32':>11s}{'MAX e31':>11s}{'MAX e32':>11s}"
          f"{'rel. gap':>10s}")
    print(f"{'udetask run (MuJoCo q̈, RK4 1 ms)':34s}" + "".join(f"{x:11.4e}" for x in ours))
    gaps = {}
    for integrator, timestep in (("mjINT_EULER", 1e-3), ("mjINT_EULER", 2.5e-4),
                                 ("mjINT_RK4", 1e-3)):
        metrics = table3(mujoco_loop(duration, integrator, timestep))
        known = np.isfinite(metrics) & np.isfinite(ours)     # (MAX: none before t = 2 s)
        gap = float(np.max(np.abs(metrics - ours)[known] / ours[known]))
        gaps[f"{integrator}@{timestep:g}"] = gap
        label = f"mj_step {integrator[6:]} {timestep * 1e3:g} ms"
        print(f"{label:34s}" + "".join(f"{x:11.4e}" for x in metrics) + f"{gap:10.2e}")
    print("Why they differ: the controller, its instants and its hold are the same; the arm is "
          "integrated differently.  MuJoCo's semi-implicit Euler is first order (its gap "
          "shrinks with the timestep), its RK4 is fourth order but holds qfrc_applied, so "
          "τ_d = sin t, over each step where udetask's RK4 evaluates it at every stage.")
    return gaps


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 20.0)
