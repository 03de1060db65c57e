"""The closed loop: fourth-order convergence through the real simulation, saturation, stops,
exact peaks, the stop row's signals, warnings."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA, load

from udetask.controllers import Block, Controller, ControllerParams, ControlOutput, register
from udetask.loading import config_from_dict
from udetask.spec import resolve


class SpringParams(ControllerParams):
    stiffness: float = 3.0


@register
class SpringController(Controller[SpringParams]):
    """τ = -k θ, with a decaying internal state ż = -z: a known closed-form solution."""

    name = "test_spring"
    Params = SpringParams
    state_blocks = (Block("decay", 1),)

    def initial_state(self, terms, ref):
        return np.ones(1)

    def compute(self, t, terms, ref, state, want_signals=False):
        angle = np.arctan2(terms.q[1], terms.q[0]) if terms.q.size == 2 else terms.q
        return ControlOutput(-self.params.stiffness * np.atleast_1d(angle), -state)


def _oscillator(dt: float, duration: float = 2.0):
    # the link turns in the x-y plane; its y = sin q has J = cos q, far from singular here
    cfg = config_from_dict({
        "robot": {"urdf": str(DATA / "onelink.urdf"), "end_effector": "tip"},
        "task": {"axes": ["y"]},
        "reference": {"desired": ["0"], "lower": ["10"], "upper": ["10"]},
        "initial": {"q": [0.5]},
        "plant": {"uncertainty": {"type": "scaled", "inertia": 1, "coriolis": 1, "gravity": 1},
                  "torque_limit": [1e6]},
        "controller": {"name": "test_spring"},
        "simulation": {"duration": duration, "dt": dt, "log_interval": dt},
    })
    res = resolve(cfg).run()
    assert res.status == "ok" and not res.warnings, (res.reason, res.warnings)
    inertia = 0.05 + 1.0 * 0.5**2          # izz + m r² about the joint
    omega = np.sqrt(3.0 / inertia)
    exact = 0.5 * np.cos(omega * res.time)
    return max(np.max(np.abs(res.series["q"][:, 0] - exact)), 0.0)


def test_the_closed_loop_is_fourth_order():
    errors = [_oscillator(dt) for dt in (0.04, 0.02, 0.01)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.8), (errors, orders)
    assert np.all(orders < 4.3), (errors, orders)


def test_applied_torque_never_exceeds_the_limits():
    res = resolve(load("twolink.yaml", "simulation.duration=0.5")).run()
    limit = np.array([15.0, 5.0])
    cmd, app = np.abs(res.series["tau_cmd"]), np.abs(res.series["tau_applied"])
    assert np.all(cmd.max(axis=0) > limit)          # the start does saturate...
    assert np.all(app <= limit + 1e-12)             # ...and U(τ) keeps within U_m
    np.testing.assert_array_equal(app[cmd <= limit], cmd[cmd <= limit])


def test_literal_ude_input_winds_up_and_stops_with_a_reason():
    res = resolve(load("twolink.yaml", "controller.ude_input=commanded",
                              "simulation.duration=2")).run()
    assert res.status in ("diverged", "singular", "constraint_violated")
    assert res.reason and res.t_end < 1.0
    assert len(res.time) > 10                       # the prefix is kept
    assert np.all(np.isfinite(res.series["y"]))


def test_default_ude_input_keeps_the_constraints_through_saturation():
    res = resolve(load("twolink.yaml", "simulation.duration=1.0")).run()
    m = res.metrics()
    assert m.status == "ok" and m.constraint_violations == 0
    assert m.min_constraint_margin > 0


@pytest.mark.parametrize("status_key", ["status", "reason", "t_end", "rms_error", "max_error",
                                        "constraint_violations", "min_constraint_margin",
                                        "tau_commanded_max", "tau_applied_max", "wall_time_s"])
def test_metrics_have_the_documented_keys(status_key):
    res = resolve(load("twolink.yaml", "simulation.duration=0.05")).run()
    assert status_key in res.metrics().to_json()


def test_a_diverging_run_stops_with_the_reason_and_a_finite_prefix():
    # c2 = 3000 is too stiff for RK4 at dt = 1e-3 (the step check refuses it; switched off
    # here to show the run's own monitors): the commanded torque explodes
    res = resolve(load("twolink.yaml", "simulation.duration=2", "controller.c2=3000",
                       "simulation.check_step=false")).run()
    assert res.status == "diverged", res.reason
    assert "max_torque" in res.reason and 0 < res.t_end < 1
    assert len(res.time) >= 3 and np.all(np.isfinite(res.series["tau_cmd"]))
    m = res.metrics()
    assert np.all(np.isfinite(m.rms_error))


def test_peak_torques_are_exact_over_every_step():
    res = resolve(load("twolink.yaml", "simulation.duration=0.3")).run()
    logged = np.max(np.abs(res.series["tau_cmd"]), axis=0)
    m = res.metrics()
    assert np.all(np.array(m.tau_commanded_max) >= logged)      # never below the samples...
    # ...and here the true peak falls between two log samples
    assert np.any(np.array(m.tau_commanded_max) > logged * (1 + 1e-6))
    assert np.all(np.array(m.tau_applied_max) <= np.array(m.torque_limit) + 1e-12)


def test_a_run_stopping_between_samples_logs_its_signals_on_the_stop_row():
    # the literal UDE winds up and stops between two 0.01 s samples
    res = resolve(load("twolink.yaml", "controller.ude_input=commanded",
                       "simulation.duration=2")).run()
    assert res.status != "ok"
    last = res.time[-1] / res.settings["log_interval"]
    assert abs(last - round(last)) > 1e-6                 # the stop row is off the grid
    assert np.all(np.isfinite(res.series["D_hat"][-1]))
    assert np.all(np.isfinite(res.series["eta1"][-1]))


def test_a_damped_inverse_is_a_recorded_warning():
    # a damping threshold above the arm's smallest singular value forces the damped inverse
    res = resolve(load("twolink.yaml", "simulation.duration=0.05",
                       "robot.damping_threshold=10")).run()
    assert any("damped task-space inverse" in w for w in res.warnings), res.warnings
    assert res.metrics().warnings == tuple(res.warnings)


def test_an_undeclared_signal_ends_the_run_naming_it():
    @register
    class Chatty(SpringController):
        name = "test_chatty"

        def compute(self, t, terms, ref, state, want_signals=False):
            out = super().compute(t, terms, ref, state)
            return ControlOutput(out.torque, out.state_derivative,
                                 {"surprise": np.zeros(1)} if want_signals else None)

    cfg = config_from_dict({
        "robot": {"urdf": str(DATA / "onelink.urdf"), "end_effector": "tip"},
        "task": {"axes": ["y"]},
        "reference": {"desired": ["0"], "lower": ["10"], "upper": ["10"]},
        "initial": {"q": [0.5]}, "plant": {"torque_limit": [1e6]},
        "controller": {"name": "test_chatty"},
        "simulation": {"duration": 0.01, "dt": 0.001, "log_interval": 0.001},
    })
    result = resolve(cfg).run()        # the plugin's bug: the run stops at once, saying it
    assert result.status == "plugin_error" and result.t_end == 0.0
    assert "returned the signal 'surprise', which its signal_blocks do not declare" in \
        result.reason


def _peak_traced_memory(duration: float) -> tuple[int, object]:
    import tracemalloc

    spec = resolve(load("twolink.yaml", f"simulation.duration={duration}"))
    tracemalloc.start()
    try:
        res = spec.run()
        m = res.metrics()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak, (res, m)


@pytest.mark.slow
def test_memory_stays_flat_with_the_duration(monkeypatch):
    """With the log streamed to disk (forced here by a zero threshold and small blocks) a run
    eight times longer needs no more memory: the log chunk, the reference block and the
    metrics block bound it, whatever the duration (a 10 h run at dt = 1e-3 is 3.6 million log
    rows on disk and the same few MB in memory)."""
    from udetask.results import result as result_module
    from udetask.sim import recorder, settings

    monkeypatch.setattr(recorder, "SPOOL_BYTES", 0)
    monkeypatch.setattr(recorder, "CHUNK_ROWS", 128)
    monkeypatch.setattr(settings, "TABLE_BLOCK_STEPS", 512)
    monkeypatch.setattr(result_module, "METRICS_BLOCK", 128)
    short, _ = _peak_traced_memory(1.0)
    long, (res, m) = _peak_traced_memory(8.0)
    assert m.samples == 801 and m.status == "ok"
    assert long < 1.1 * short + 1e5, (short, long)
    # and far below what holding the whole run would take
    whole = m.samples * (1 + sum(v.shape[1] for v in res.series.values())) * 8 \
        + 2 * 8000 * 9 * 2 * 8
    assert long - short < whole / 20, (short, long, whole)


def test_a_spooled_run_gives_the_same_answer(monkeypatch):
    from udetask.sim import recorder

    base = resolve(load("twolink.yaml", "simulation.duration=1")).run()
    monkeypatch.setattr(recorder, "SPOOL_BYTES", 0)
    monkeypatch.setattr(recorder, "CHUNK_ROWS", 7)
    spooled = resolve(load("twolink.yaml", "simulation.duration=1")).run()
    for k, v in base.series.items():
        np.testing.assert_array_equal(np.asarray(spooled.series[k]), v, err_msg=k)
    got, want = spooled.metrics().to_json(), base.metrics().to_json()
    got.pop("wall_time_s"), want.pop("wall_time_s")
    assert got == want


def test_run_html_of_a_run_that_logged_no_sample_says_so_and_exits_1(tmp_path):
    """The folder is written; no page (nothing to show), one warning line; exit 1 as for any
    run that did not end ok (it was exit 2, "bad input", after the folder was written)."""
    import yaml
    from click.testing import CliRunner

    from udetask.cli import main

    @register
    class FailsAtOnce(SpringController):
        name = "test_fails_at_once"

        def compute(self, t, terms, ref, state, want_signals=False):
            if want_signals:        # the run's first step (the step-size check asks for none)
                raise RuntimeError("broken from the start")
            return super().compute(t, terms, ref, state, want_signals)

    cfg = {"robot": {"urdf": str(DATA / "onelink.urdf"), "end_effector": "tip"},
           "task": {"axes": ["y"]},
           "reference": {"desired": ["0"], "lower": ["10"], "upper": ["10"]},
           "initial": {"q": [0.5]}, "plant": {"torque_limit": [1e6]},
           "controller": {"name": "test_fails_at_once"},
           "simulation": {"duration": 0.01, "dt": 0.001, "log_interval": 0.001}}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    res = CliRunner().invoke(main, ["run", str(tmp_path / "c.yaml"), "--out",
                                    str(tmp_path / "out"), "--html", str(tmp_path / "p.html"),
                                    "-q"])
    assert res.exit_code == 1, res.output
    assert "no view of the run: it logged no sample" in res.stderr
    assert not (tmp_path / "p.html").exists()
    metrics = yaml.safe_load((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["status"] == "plugin_error" and "broken from the start" in metrics["reason"]
