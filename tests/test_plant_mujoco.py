"""MuJoCo as an independent true arm: its forward dynamics against Pinocchio's at random
states, the paper case's metrics against the Pinocchio inertial plant, and what armature and
joint damping change."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from conftest import CONFIGS

from udetask.config import load_config
from udetask.errors import ConfigError
from udetask.plant import InertialPlant
from udetask.spec import resolve

mujoco = pytest.importorskip("mujoco")
from udetask.plant.mujoco import MujocoPlant  # noqa: E402

LIMIT = np.array([1e6, 1e6])
INERTIAL = "plant.uncertainty={type: inertial, mass_scale: 0.9}"


@pytest.mark.parametrize("scale", [1.0, [0.8, 1.3]])
def test_mujocos_forward_dynamics_equal_pinocchios(twolink, scale):
    ours = InertialPlant(twolink.model, LIMIT, scale)
    theirs = MujocoPlant(CONFIGS.parent / "robots" / "twolink.urdf", twolink, LIMIT, scale)
    rng = np.random.default_rng(3)
    terms = twolink.workspace()
    for _ in range(50):
        q = twolink.configuration(rng.uniform(-3, 3, 2))
        v, tau, tau_d = rng.uniform(-3, 3, 2), rng.uniform(-20, 20, 2), rng.uniform(-1, 1, 2)
        twolink.evaluate(q, v, terms)
        a_pin, _ = ours.respond(terms, tau, tau_d)
        a_mj, applied = theirs.respond(terms, tau, tau_d)
        np.testing.assert_allclose(a_mj, a_pin, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(applied, tau)
    again = pickle.loads(pickle.dumps(theirs))          # compare's workers receive it pickled
    np.testing.assert_array_equal(again.respond(terms, tau, tau_d)[0], a_mj)


@pytest.mark.slow
def test_the_paper_case_on_mujoco_gives_the_pinocchio_plants_metrics():
    common = ["simulation.duration=8", INERTIAL]
    pin_run = resolve(load_config(CONFIGS / "twolink.yaml", common)).run()
    mj_run = resolve(load_config(CONFIGS / "twolink.yaml", [*common, "plant.engine=mujoco"])
                     ).run()
    assert mj_run.engine == "python" and pin_run.status == mj_run.status == "ok"
    a, b = mj_run.metrics(), pin_run.metrics()
    for key in ("rms_error", "max_error", "tau_commanded_max", "disturbance_rms",
                "disturbance_estimate_rms_error"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=1e-6, err_msg=key)
    assert a.min_constraint_margin == pytest.approx(b.min_constraint_margin, rel=1e-6)


def test_armature_and_damping_change_the_arm_the_ude_sees():
    common = ["simulation.duration=3", INERTIAL, "plant.engine=mujoco"]
    plain = resolve(load_config(CONFIGS / "twolink.yaml", common)).run().metrics()
    heavy = resolve(load_config(CONFIGS / "twolink.yaml", [
        *common, "plant.mujoco={armature: 0.01, damping: 0.1}"])).run().metrics()
    assert heavy.status == "ok" and heavy.constraint_violations == 0
    # the rotor inertia and the damping are part of the lumped disturbance D_x
    assert heavy.disturbance_rms[0] > 1.01 * plain.disturbance_rms[0]
    assert heavy.max_error[0] != pytest.approx(plain.max_error[0], rel=1e-3)


@pytest.mark.parametrize("overrides, field", [
    (["plant.engine=mujoco"], "plant.uncertainty"),               # the default scaled plant
    (["plant.engine=mujoco", "plant.uncertainty={type: inertial, mass_spread: 0.1}"],
     "plant.uncertainty"),
    (["plant.engine=mujoco", INERTIAL, "plant.mujoco={armature: [1, 2, 3]}"],
     "plant.mujoco.armature"),
    (["plant.engine=mujoco", INERTIAL, "simulation.engine=compiled"], "simulation.engine"),
])
def test_mujoco_settings_it_cannot_honour_name_their_field(overrides, field):
    with pytest.raises(ConfigError) as info:
        resolve(load_config(CONFIGS / "twolink.yaml", overrides))
    assert info.value.field == field, info.value
