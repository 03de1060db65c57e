"""udetask's loop (the compiled engine, udetask._engine) against its numpy oracle
(tests/oracles/loop.py, the Python loop it replaced): the same runs to 1e-9.

Every built-in law, every config, both plants, friction, actuators, sampled-data control, the
posture variants and every way a run can stop are run through both and compared: the series,
the metrics, the status, the reason and the warnings.  The oracle is plain numpy (slow), so the
runs are short; the golden metrics (tests/test_golden_metrics.py) pin whole runs.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import CONFIGS
from oracles import loop as oracle_loop

from udetask.errors import ConfigError
from udetask.loading import load_config
from udetask.sim import compiled
from udetask.spec import resolve

CONTROLLERS = ("ude", "adaptive_nn", "idcsmc")
TOL = 1e-9


def both(config: str, *overrides: str, controller: str | None = None):
    """The same resolved run through the engine and through the numpy oracle."""
    spec = resolve(load_config(CONFIGS / config, list(overrides)), controller)
    sim = spec.simulation()
    return sim.run(), oracle_loop.run(sim)


def assert_same(fast, slow, tol: float = TOL) -> None:
    assert fast.engine == "compiled" and slow.engine == "oracle"
    assert (fast.status, fast.reason) == (slow.status, slow.reason)
    assert fast.warnings == slow.warnings
    assert fast.t_end == slow.t_end
    assert set(fast.series) == set(slow.series)
    for name, series in slow.series.items():
        assert fast.series[name].shape == series.shape, name
        np.testing.assert_allclose(fast.series[name], series, rtol=tol, atol=tol, err_msg=name)
    a, b = fast.metrics().to_json(), slow.metrics().to_json()
    for key in b:
        if key in ("wall_time_s", "engine", "law"):
            continue
        _close(a[key], b[key], tol, key)


def _close(a, b, tol, key):
    if isinstance(b, dict):
        assert a.keys() == b.keys(), key
        for k in b:
            _close(a[k], b[k], tol, f"{key}.{k}")
    elif isinstance(b, list):
        assert len(a) == len(b), key
        for x, y in zip(a, b):
            _close(x, y, tol, key)
    elif isinstance(b, float):
        assert a == pytest.approx(b, rel=tol, abs=tol), key
    else:
        assert a == b, key


CASES = [(c.name, k) for c in sorted(CONFIGS.glob("*.yaml")) for k in CONTROLLERS]


@pytest.mark.parametrize("config, controller", CASES)
def test_every_config_and_controller_gives_the_same_run_as_the_oracle(config, controller):
    overrides = ["simulation.duration=0.15"]    # (the numpy oracle is slow; 150+ steps)
    try:
        resolve(load_config(CONFIGS / config, overrides), controller)
    except ConfigError as exc:   # refused at this dt: compare the unstable run itself
        assert exc.field == "simulation.dt"
        overrides.append("simulation.check_step=false")
    fast, slow = both(config, *overrides, controller=controller)
    assert_same(fast, slow)


@pytest.mark.parametrize("overrides", [
    ["controller.ude_input=commanded"],
    ["controller.mu2_sign=paper"],
    ["plant.uncertainty={type: inertial, mass_scale: 0.9, mass_spread: 0.2}"],
    ["plant.uncertainty={type: inertial, mass_scale: 1.1, com_shift: [0.01, 0.0, 0.0]}"],
    ["simulation.log_interval=0.001"],
    ["simulation.log_interval=0.003"],
    ["simulation.accuracy_check_every=7"],
    ["plant.friction={viscous: [0.5, 0.2], coulomb: 0.3, smoothing: 0.05}"],
    ["plant.uncertainty={type: inertial, mass_scale: 0.9}",
     "plant.friction={viscous: 0.4, coulomb: [0.2, 0.1], from_urdf: true}"],
    ["plant.friction={viscous: 0.1, coulomb: 0.2, smoothing: [0.05, 0.02]}"],
    ["plant.actuator={time_constant: 0.005}"],
    ["plant.actuator={time_constant: 0.005, rate_limit: [500.0, 200.0]}"],
    ["control.period=0.002"],
    ["control.period=0.003", "control.delay=0.002", "control.noise={q: 1e-5, dq: 1e-4}",
     "control.quantization=1e-5"],
    ["control.delay=0.001", "control.noise={q: 2e-5}"],
    ["control.period=0.002", "plant.actuator={time_constant: 0.004, rate_limit: 800.0}",
     "plant.uncertainty={type: inertial, mass_scale: 0.9}"],
], ids=["ude-literal", "mu2-paper", "inertial-spread", "inertial-com", "log-every-step",
        "log-every-3", "check-every-7", "friction-scaled", "friction-inertial",
        "friction-smoothing-per-joint", "actuator", "actuator-rate-limit", "sampled",
        "sampled-delay-noise-quantised", "delay-noise-every-step", "sampled-actuator-inertial"])
def test_the_variants_of_the_paper_case_are_the_same_as_the_oracle(overrides):
    assert_same(*both("twolink.yaml", "simulation.duration=0.5", *overrides))


def test_a_run_over_several_engine_blocks_is_the_same_as_the_oracle(monkeypatch):
    # blocks of 300 steps: tables, quarter steps, log rows and the accuracy checks all cross
    # block boundaries that are not multiples of the log or check stride
    from udetask.sim import settings

    monkeypatch.setattr(settings, "TABLE_BLOCK_STEPS", 301)
    assert_same(*both("twolink.yaml", "simulation.duration=2", "simulation.log_interval=0.007",
                      "simulation.accuracy_check_every=13"))


def test_sampled_control_over_several_engine_blocks_is_the_same_as_the_oracle(monkeypatch):
    # control instants, the delay's history and the noise stream across block boundaries
    from udetask.sim import settings

    monkeypatch.setattr(settings, "TABLE_BLOCK_STEPS", 301)
    assert_same(*both("twolink.yaml", "simulation.duration=2", "control.period=0.007",
                      "control.delay=0.003", "control.noise={q: 1e-5, dq: 1e-4}",
                      "plant.actuator={time_constant: 0.005}"))


@pytest.mark.parametrize("config, overrides", [
    ("ur5.yaml", ["task.orientation=free"]),
    ("panda.yaml", ["task.posture={stiffness: 100, damping: 20, limit_avoidance: 0}"]),
    ("z1.yaml", ["task.posture={stiffness: 400, damping: 40, limit_band: 0.4}"]),
], ids=["ur5-free", "panda-no-limits", "z1-wide-band"])
def test_the_posture_variants_are_the_same_as_the_oracle(config, overrides):
    assert_same(*both(config, "simulation.duration=0.4", *overrides))


@pytest.mark.parametrize("config, overrides, controller, status", [
    ("twolink.yaml", ["simulation.max_velocity=0.05"], None, "diverged"),
    ("twolink.yaml", ["simulation.max_torque=5"], None, "diverged"),
    ("twolink.yaml", ["simulation.singular_threshold=0.01",
                      "reference.desired=['0.01 + 0.6*t', '0.19']",   # to the stretched arm
                      "reference.upper=['1.0', '1.0']", "reference.lower=['1.0', '1.0']"],
     None, "singular"),
    ("twolink.yaml", [], "adaptive_nn", "constraint_violated"),
    ("twolink.yaml", ["simulation.on_violation=continue"], "adaptive_nn", "constraint_violated"),
    ("z1.yaml", ["initial.position=[0.0, 0.0, 0.052]", "simulation.on_joint_limit=stop"], None,
     "joint_limit"),
    ("z1.yaml", ["initial.position=[0.0, 0.0, 0.052]"], None, "joint_limit_exceeded"),
    ("panda.yaml", ["simulation.check_step=false", "task.posture={stiffness: 400, "
                    "damping: 6000}"], None, "inaccurate"),
    ("twolink.yaml", ["simulation.check_step=false", "simulation.dt=0.0095",
                      "simulation.log_interval=0.0095", "simulation.accuracy_check_every=1"],
     None, "inaccurate"),
    ("twolink.yaml", ["robot.damping_threshold=0.5"], None, "ok"),
], ids=["too-fast", "too-much-torque", "singular", "box-left", "box-left-continue",
        "joint-limit-stop", "joint-limit-warn", "unstable", "inaccurate", "damped"])
def test_every_way_a_run_stops_or_warns_is_the_same_as_the_oracle(config, overrides,
                                                                   controller, status):
    fast, slow = both(config, "simulation.duration=1.5", *overrides, controller=controller)
    assert fast.status == status, fast.reason
    if "continue" in " ".join(overrides):
        assert fast.reason.startswith("first violation")
    if "damping_threshold" in " ".join(overrides):
        assert any("damped" in w for w in fast.warnings)
    assert_same(fast, slow)


def test_the_adaptive_nn_barrier_is_refused_by_the_law_and_its_derivative():
    from udetask.controllers.base import BarrierBroken
    from udetask.references import ReferenceSample

    spec = resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.2"]),
                   "adaptive_nn")
    z0, p0, derivative = compiled.derivative_function(spec.simulation())
    row = spec.reference.table(np.array([0.0])).values[0]
    a, _, _ = derivative(spec.q0, spec.v0, z0, p0, row, np.zeros(2))
    assert np.all(np.isfinite(a))
    z = z0.copy()
    z[spec.controller.state_layout.slice("theta1")] = 1.0   # |z1| far beyond its bound k
    a, _, _ = derivative(spec.q0, spec.v0, z, p0, row, np.zeros(2))
    assert np.isnan(a).all()
    terms = spec.robot.evaluate(spec.q0, spec.v0)
    with pytest.raises(BarrierBroken, match="BLF error z1_1"):
        spec.controller.compute(0.0, terms, ReferenceSample(row), z)


def test_an_interrupt_keeps_the_prefix_the_compiled_loop_computed():
    from udetask.interrupts import clear, request_interrupt

    spec = resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=10"]))
    full = spec.simulation().run()
    try:
        cut = spec.simulation().run(progress=lambda t: request_interrupt())
    finally:
        clear()
    assert cut.status == "interrupted" and cut.engine == "compiled"
    rows = cut.time.shape[0]
    assert 0 < rows < full.time.shape[0]
    assert cut.time[-1] == pytest.approx(cut.t_end)
    for name, series in cut.series.items():   # every row before the stop row is the same
        np.testing.assert_array_equal(series[:-1], full.series[name][:rows - 1], err_msg=name)
    assert full.time[rows - 2] < cut.time[-1] <= full.time[rows - 1]


def test_a_subclass_that_changes_nothing_runs_the_compiled_law():
    from udetask.controllers.ude import UDEController

    spec = resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.2"]))

    class Tweaked(UDEController):
        label = "a new label"

    spec.controller.__class__ = Tweaked
    assert compiled.compiled_law(spec.controller) == "ude"
    res = spec.run()
    assert (res.engine, res.law) == ("compiled", "compiled")


def test_a_subclass_that_changes_the_law_runs_it_inside_the_compiled_loop():
    from udetask.controllers.ude import UDEController

    spec = resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.5"]))
    calls = []

    class Softer(UDEController):            # the built-in law with half the torque
        def compute(self, t, terms, ref, state, want_signals=False):
            calls.append(t)
            out = super().compute(t, terms, ref, state, want_signals)
            return out._replace(torque=0.5 * out.torque)

    spec.controller.__class__ = Softer
    assert compiled.compiled_law(spec.controller) is None
    sim = spec.simulation()
    fast, slow = sim.run(), oracle_loop.run(sim)
    assert (fast.engine, fast.law) == ("compiled", "python")
    assert calls                          # the Python law ran, called by the engine
    assert_same(fast, slow)


def test_a_python_plant_runs_inside_the_compiled_loop():
    from udetask.plant.scaled import ScaledPlant

    spec = resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.5",
                                                          "plant.actuator={time_constant: 0.005}"]))

    class Windy(ScaledPlant):             # the paper's plant with a constant extra push
        def respond(self, terms, tau, tau_d):
            return super().respond(terms, tau, tau_d + 0.3)

    spec.plant.__class__ = Windy
    assert compiled.compiled_plant(spec.plant) is None
    sim = spec.simulation()
    fast, slow = sim.run(), oracle_loop.run(sim)
    assert (fast.engine, fast.law) == ("compiled", "compiled")
    assert_same(fast, slow)


def test_the_python_loop_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match="the Python loop left udetask") as caught:
        load_config(CONFIGS / "twolink.yaml", ["simulation.engine=python"])
    assert caught.value.field == "simulation.engine"
    for accepted in ("auto", "compiled"):
        spec = resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.05",
                                                              f"simulation.engine={accepted}"]))
        assert spec.run().engine == "compiled"


def test_the_example_plugin_runs_inside_the_compiled_loop():
    sys.path.insert(0, str(CONFIGS.parent / "examples"))
    try:
        import custom_controller  # noqa: F401  (registers task_pi)
    finally:
        sys.path.pop(0)
    spec = resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.5"]),
                   "task_pi")
    sim = spec.simulation()
    fast, slow = sim.run(), oracle_loop.run(sim)
    assert (fast.engine, fast.law) == ("compiled", "python")
    assert_same(fast, slow)
