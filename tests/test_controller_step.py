"""udetask.controller: a config's law called from a user's own loop (issue 22).

The own loop (examples/own_loop.py: plain-Pinocchio RK4 of the true arm, ctl.step every
1 ms) must reproduce ``udetask run`` with the same control.period to 1e-9, on the paper's
case and on the Panda; bad input raises one typed error naming it; tau_applied changes
exactly the equations it is documented to change; a checkpoint resumes exactly.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from udetask import controller, prepare
from udetask.controllers.registry import available_controllers
from udetask.controllers.ude import UDEController
from udetask.errors import ControlLawError, StepInputError, UdetaskError

ROOT = Path(__file__).resolve().parent.parent
TWOLINK = ROOT / "configs" / "twolink.yaml"
PANDA = ROOT / "configs" / "panda.yaml"
PERIOD = ["control.period=0.001"]


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


own_loop = _example("own_loop")


def _own_loop_against_run(config: Path, overrides: list[str], scales, disturbance,
                          controller_name: str | None = None):
    """(own loop's log, udetask's result) with every step logged."""
    overrides = [*PERIOD, "simulation.log_interval=0.001", *overrides]
    ctl = controller.load(config, overrides, controller_name)
    robot = ctl.robot
    arm = own_loop.ScaledArm(robot.model, scales, ctl.torque_limit, disturbance)
    q0, v0 = ctl.initial_measurement()
    reference = ctl.spec.reference
    log = own_loop.own_loop(ctl, arm, robot.frame_id, list(robot.axes), robot.origin, q0, v0,
                            ctl.spec.settings.duration, ctl.spec.settings.dt, 1,
                            lambda t: reference.at(t).yd)
    result = prepare(config, overrides, controller_name).run()
    return log, result


def test_own_loop_reproduces_udetask_run_on_the_paper_case():
    log, result = _own_loop_against_run(TWOLINK, ["simulation.duration=1"], (0.9, 0.8, 0.9),
                                        lambda t: np.array([np.sin(t), np.sin(t)]))
    assert result.status == "ok" and result.control["mode"] == "sampled"
    assert log["y"].shape == result.series["y"].shape == (1001, 2)
    np.testing.assert_allclose(log["t"], result.time, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log["y"], result.series["y"], rtol=0, atol=1e-9)
    rms, _mx = own_loop.table3(log, 0.5)
    e = result.series["y"] - result.series["yd"]
    np.testing.assert_allclose(rms, np.sqrt(np.mean(e**2, axis=0)), rtol=0, atol=1e-9)


def test_own_loop_reproduces_udetask_run_on_the_panda():
    tau_d = np.array([1, 1, 1, 1, 0.3, 0.3, 0.3])
    log, result = _own_loop_against_run(PANDA, ["simulation.duration=0.3"], (0.9, 0.8, 0.9),
                                        lambda t: tau_d * np.sin(t))
    assert result.status == "ok"
    np.testing.assert_allclose(log["y"], result.series["y"], rtol=0, atol=1e-9)


def _shipped_controllers() -> list[str]:
    """udetask's own and the entry points' (not the toy laws other test modules register,
    which are for other arms)."""
    from udetask.controllers.registry import get_controller

    return sorted(n for n in available_controllers()
                  if not get_controller(n).__module__.startswith(("test_", "tests.")))


@pytest.mark.parametrize("name", _shipped_controllers())
def test_every_registered_controller_reproduces_its_sampled_run(name):
    log, result = _own_loop_against_run(TWOLINK, ["simulation.duration=0.04"], (0.9, 0.8, 0.9),
                                        lambda t: np.array([np.sin(t), np.sin(t)]), name)
    rows = result.series["y"].shape[0]         # up to where the run stopped, if it did
    assert rows > 1
    np.testing.assert_allclose(log["y"][:rows], result.series["y"], rtol=0, atol=1e-9)


class _PythonUDE(UDEController):
    """The UDE law computed in Python (a class that changes compute runs as a plugin)."""

    def compute(self, t, terms, ref, state, want_signals=False):
        return super().compute(t, terms, ref, state, want_signals)


def _python_law_controller():
    spec = prepare(TWOLINK, PERIOD)
    ctrl = _PythonUDE(spec.controller.setup, spec.controller.params)
    return controller.from_spec(dataclasses.replace(spec, controller=ctrl))


def test_a_python_law_runs_its_own_compute_and_equals_the_compiled_law():
    plugin, compiled = _python_law_controller(), controller.load(TWOLINK, PERIOD)
    assert (plugin.law, compiled.law) == ("python", "compiled")
    q, v = compiled.initial_measurement()
    for ctl in (plugin, compiled):
        ctl.reset(0.0, q, v)
    for k in range(20):
        t = k * 0.001
        qk, vk = q + 1e-3 * np.sin(k), v + 1e-2 * np.cos(k)
        np.testing.assert_allclose(plugin.step(t, qk, vk), compiled.step(t, qk, vk),
                                   rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(plugin.signals["D_hat"], compiled.signals["D_hat"], atol=1e-9)
    with pytest.raises(StepInputError) as err:
        plugin.step(0.02, q, v, tau_applied=np.zeros(2))
    assert err.value.field == "tau_applied"


@pytest.fixture()
def ctl():
    c = controller.load(TWOLINK, PERIOD)
    c.reset(0.0, *c.initial_measurement())
    return c


@pytest.mark.parametrize("call, field", [
    (lambda c, q, v: c.step(0.0, q[:1], v), "q"),
    (lambda c, q, v: c.step(0.0, q, np.zeros(3)), "dq"),
    (lambda c, q, v: c.step(0.0, np.array([np.nan, 0.0]), v), "q[0]"),
    (lambda c, q, v: c.step(0.0, q, np.array([0.0, np.inf])), "dq[1]"),
    (lambda c, q, v: c.step(float("nan"), q, v), "t"),
    (lambda c, q, v: c.step(-0.001, q, v), "t"),
    (lambda c, q, v: c.step(0.0, q, v, tau_applied=[1.0]), "tau_applied"),
    (lambda c, q, v: c.step(0.0, q, v, tau_applied=[np.nan, 1.0]), "tau_applied[0]"),
    (lambda c, q, v: c.step(0.0, "abc", v), "q"),
])
def test_bad_input_raises_one_typed_error_naming_it_and_changes_nothing(ctl, call, field):
    q, v = ctl.initial_measurement()
    before = ctl.state
    with pytest.raises(StepInputError) as err:
        call(ctl, q, v)
    assert err.value.field == field
    assert isinstance(err.value, UdetaskError) and isinstance(err.value, ValueError)
    after = ctl.state
    np.testing.assert_array_equal(after.z, before.z)
    assert after.t_last == before.t_last and after.have_last == before.have_last


def test_time_must_increase_and_step_needs_reset(ctl):
    q, v = ctl.initial_measurement()
    ctl.step(0.0, q, v)
    for t in (0.0, -1.0):
        with pytest.raises(StepInputError) as err:
            ctl.step(t, q, v)
        assert err.value.field == "t"
    fresh = controller.load(TWOLINK, PERIOD)
    with pytest.raises(StepInputError) as err:
        fresh.step(0.0, q, v)
    assert err.value.field == "reset"


def test_a_config_without_control_period_is_refused_naming_it():
    from udetask.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        controller.load(TWOLINK)
    assert err.value.field == "control.period"


def test_a_checkpoint_resumes_exactly(ctl):
    q, v = ctl.initial_measurement()
    for k in range(5):
        ctl.step(k * 0.001, q + 1e-3 * k, v)
    saved = ctl.state
    first = [ctl.step(k * 0.001, q - 1e-3 * k, v, tau_applied=[1.0, -1.0]) for k in range(5, 9)]
    ctl.state = saved
    again = [ctl.step(k * 0.001, q - 1e-3 * k, v, tau_applied=[1.0, -1.0]) for k in range(5, 9)]
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_tau_applied_equal_to_the_saturated_command_changes_nothing():
    a, b = controller.load(TWOLINK, PERIOD), controller.load(TWOLINK, PERIOD)
    q, v = a.initial_measurement()
    a.reset(0.0, q, v)
    b.reset(0.0, q, v)
    prev = None
    saturated = 0
    for k in range(30):
        # saturated (the output kept inside its box, where the UDE is defined)
        qk, vk = q + 2e-3 * np.sin(0.3 * k), v + 0.1 * np.sin(0.7 * k)
        ta = a.step(k * 0.001, qk, vk)
        tb = b.step(k * 0.001, qk, vk, tau_applied=prev)
        saturated += bool(np.any(np.abs(tb) > b.torque_limit))
        np.testing.assert_allclose(ta, tb, rtol=1e-13, atol=1e-12)
        prev = np.clip(tb, -b.torque_limit, b.torque_limit)
    assert saturated > 0


def test_tau_applied_enters_the_ude_filter_as_eq_25_says(ctl):
    """ξ_{k+1} = ξ_k + P (Ṁ_x x2 - C_x x2 - G_x + J^{+T} U_k + D̂_k): an applied torque a in
    place of U(τ_k) moves D̂_{k+1} = (p_{k+1} - ξ_{k+1})/T by -P J^{+T} (a - U(τ_k)) / T."""
    other = controller.load(TWOLINK, PERIOD)
    q, v = ctl.initial_measurement()
    other.reset(0.0, q, v)
    tau = ctl.step(0.0, q, v)
    other.step(0.0, q, v)
    applied = np.clip(tau, -ctl.torque_limit, ctl.torque_limit) + np.array([0.5, -0.25])
    ctl.step(0.001, q, v, tau_applied=applied)
    other.step(0.001, q, v)
    robot = ctl.robot
    force_map = robot.evaluate(robot.configuration(q), v).force_map
    shift = -0.001 * force_map @ (applied - np.clip(tau, -ctl.torque_limit, ctl.torque_limit))
    T = np.asarray(ctl.law_object.params.T, float)
    np.testing.assert_allclose(ctl.signals["D_hat"] - other.signals["D_hat"], shift / T,
                               rtol=1e-9, atol=1e-12)
    tau = ctl.step(0.002, q, v)           # no tau_applied: the law used U(τ) of eq. (2)
    np.testing.assert_allclose(ctl.applied, np.clip(tau, -ctl.torque_limit, ctl.torque_limit))


def test_a_time_off_the_grid_uses_the_reference_at_that_time():
    a, b = controller.load(TWOLINK, PERIOD), controller.load(TWOLINK, PERIOD)
    q, v = a.initial_measurement()
    a.reset(0.0, q, v)
    b.reset(0.000437, q, v)             # b's grid starts there: a tabulated row
    np.testing.assert_array_equal(a.step(0.000437, q, v), b.step(0.000437, q, v))


def test_the_output_buffer_is_filled_in_place(ctl):
    q, v = ctl.initial_measurement()
    out = np.zeros(2)
    assert ctl.step(0.0, q, v, out=out) is out and np.any(out != 0)
    with pytest.raises(StepInputError) as err:
        ctl.step(0.001, q, v, out=np.zeros(3))
    assert err.value.field == "out"


@pytest.mark.slow
def test_the_own_loop_example_agrees_to_1e9_over_20_s(capsys):
    assert own_loop.main(20.0) <= 1e-9
    assert "udetask run" in capsys.readouterr().out


@pytest.mark.slow
def test_the_mujoco_loop_example_prints_its_gaps(capsys):
    pytest.importorskip("mujoco")
    gaps = _example("mujoco_loop").main(4.0)
    text = capsys.readouterr().out
    assert "Why they differ" in text
    # semi-implicit Euler is first order: a 4x smaller timestep closes most of its gap
    assert gaps["mjINT_EULER@0.00025"] < gaps["mjINT_EULER@0.001"]


@pytest.mark.slow
def test_the_latency_benchmark_prints_its_figures(capsys):
    spec = importlib.util.spec_from_file_location("controller_step",
                                                  ROOT / "benchmarks" / "controller_step.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    figures = bench.main(2000)
    assert set(figures) >= {"two-link", "Panda"}
    assert "p99" in capsys.readouterr().out



def _unchanged(ctl, before):
    after = ctl.state
    np.testing.assert_array_equal(after.z, before.z)
    assert after.t_last == before.t_last and after.have_last == before.have_last


@pytest.mark.parametrize("q", [[0.0, 0.0], [np.pi / 2, 0.0]])
def test_a_singular_measurement_raises_as_a_run_stops_singular(ctl, q):
    """A run stops ``singular`` where σ_min(J) < simulation.singular_threshold: the own loop
    raises there too (it returned a torque of thousands of N m from the damped inverse)."""
    from udetask.errors import ControlLawError

    before = ctl.state
    with pytest.raises(ControlLawError, match="Jacobian singular") as err:
        ctl.step(0.0, np.array(q), np.zeros(2))
    assert err.value.status == "singular"
    _unchanged(ctl, before)


def test_an_output_outside_its_box_raises_for_a_law_defined_inside_it_only(ctl):
    from udetask.errors import ControlLawError

    q = np.array([0.3, 0.02])          # the tip at x = 0.63 m, the box ends at 0.24 m
    before = ctl.state
    with pytest.raises(ControlLawError, match=r"y_1 \(x\) = 0\.6286.* left") as err:
        ctl.step(0.0, q, np.zeros(2))
    assert err.value.status == "constraint_violated"
    _unchanged(ctl, before)
    idcsmc = controller.load(TWOLINK, PERIOD, "idcsmc")      # defined everywhere: a torque
    idcsmc.reset(0.0, *idcsmc.initial_measurement())
    assert np.isfinite(idcsmc.step(0.0, q, np.zeros(2))).all()


def test_a_damped_inverse_is_said_once_in_the_warnings():
    ctl = controller.load(TWOLINK, PERIOD, "idcsmc")
    ctl.reset(0.0, *ctl.initial_measurement())
    ctl.step(0.0, *ctl.initial_measurement())
    assert not any("damped" in w for w in ctl.warnings)
    q = np.array([0.3, 0.01])               # σ_min(J) ≈ 3e-3 < robot.damping_threshold
    ctl.step(0.001, q, np.zeros(2))
    ctl.step(0.002, q, np.zeros(2))
    said = [w for w in ctl.warnings if "damped task-space inverse" in w]
    assert len(said) == 1 and "t=0.001" in said[0], ctl.warnings


class _NanTorque(UDEController):
    def compute(self, t, terms, ref, state, want_signals=False):
        out = super().compute(t, terms, ref, state, want_signals)
        if t >= 0.002:
            return out._replace(torque=np.array([np.nan, 0.0]))
        return out


class _NanState(UDEController):
    def compute(self, t, terms, ref, state, want_signals=False):
        out = super().compute(t, terms, ref, state, want_signals)
        if t >= 0.002:
            return out._replace(state_derivative=np.full(state.shape, np.inf))
        return out


@pytest.mark.parametrize("law, match", [(_NanTorque, "torque on joint 'joint1' is not finite"),
                                        (_NanState, r"next state z\[0\] is not finite")])
def test_a_non_finite_torque_or_state_of_the_law_raises_and_changes_nothing(law, match):
    from udetask.errors import ControlLawError

    spec = prepare(TWOLINK, PERIOD)
    ctl = controller.from_spec(dataclasses.replace(
        spec, controller=law(spec.controller.setup, spec.controller.params)))
    q, v = ctl.initial_measurement()
    ctl.reset(0.0, q, v)
    ctl.step(0.0, q, v)
    ctl.step(0.001, q, v)
    before = ctl.state
    with pytest.raises(ControlLawError, match=match) as err:
        ctl.step(0.002, q, v)
    assert err.value.status == "diverged"
    _unchanged(ctl, before)


def test_the_own_loop_example_runs_shorter_than_the_max_window(capsys):
    """A run of 1 s ends before metrics.max_error_after (2 s): MAX is NaN on both sides (the
    example crashed on an empty maximum)."""
    assert own_loop.main(1.0) < 1e-9
    assert "nan" in capsys.readouterr().out


def test_a_torque_or_speed_beyond_the_runs_divergence_bounds_raises():
    """A run stops ``diverged`` beyond simulation.max_torque (|τ|) and max_velocity (|q̇|):
    the own loop too (it handed 7.8e12 N m to the drive 1 µm inside the UDE's box)."""
    from udetask.errors import ControlLawError

    ctl = controller.load(TWOLINK, [*PERIOD, "simulation.max_torque=1e-3"])
    q, v = ctl.initial_measurement()
    ctl.reset(0.0, q, v)
    before = ctl.state
    with pytest.raises(ControlLawError, match=r"exceeds simulation\.max_torque=0\.001") as err:
        ctl.step(0.0, q, v)
    assert err.value.status == "diverged"
    _unchanged(ctl, before)
    ctl = controller.load(TWOLINK, [*PERIOD, "simulation.max_velocity=0.5"])
    ctl.reset(0.0, q, v)
    with pytest.raises(ControlLawError, match=r"speed of joint 'joint2', 0\.7, exceeds "
                                              r"simulation\.max_velocity=0\.5") as err:
        ctl.step(0.0, q, np.array([0.1, -0.7]))
    assert err.value.status == "diverged"
    assert np.isfinite(ctl.step(0.001, q, v)).all()          # the next good step works


def test_a_data_reference_serves_every_instant_inside_its_data_to_its_end(tmp_path):
    # (an outside tester: the 1024-instant look-ahead reached past a 6 s file's end and the
    # step at t = 5.12 s, inside the data, raised a ConfigError)
    import yaml

    data = ROOT / "examples" / "data" / "twolink_path.csv"
    cfg = yaml.safe_load(TWOLINK.read_text())
    cfg["robot"]["urdf"] = str(ROOT / "robots" / "twolink.urdf")
    cfg["reference"] = {side: {"file": str(data), "columns": columns} for side, columns in
                        (("desired", ["x", "z"]), ("lower", ["lower_x", "lower_z"]),
                         ("upper", ["upper_x", "upper_z"]))}
    (tmp_path / "data.yaml").write_text(yaml.safe_dump(cfg))
    ctl = controller.load(tmp_path / "data.yaml", [*PERIOD, "simulation.duration=6"])
    q, dq = ctl.initial_measurement()
    ctl.reset(0.0, q, dq)
    for t in (5.12, 5.999, 6.0):       # inside: served (a torque, or the law's own refusal)
        with contextlib.suppress(ControlLawError):   # (the start's q leaves the box by then)
            assert np.isfinite(ctl.step(t, q, dq)).all()
    with pytest.raises(StepInputError, match="the reference is not defined there") as info:
        ctl.step(6.5, q, dq)                                  # beyond the data
    assert info.value.field == "t"


def test_a_complex_measurement_is_refused_not_cast(ctl):
    with pytest.raises(StepInputError) as info:
        ctl.step(0.0, ctl.initial_measurement()[0] + 1e-3j, np.zeros(ctl.n))
    assert info.value.field == "q"
