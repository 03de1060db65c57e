"""Python laws and plants inside the compiled loop (udetask.sim.plugins and the engine's
bridge): what a plugin returns is checked, its stops end the run in the words of the numpy
oracle loop (tests/oracles/loop.py), and what the engine computes itself a plugin may not
change."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from conftest import CONFIGS
from oracles import loop as oracle_loop

from udetask.errors import ContractError
from udetask.loading import load_config
from udetask.spec import resolve


def _spec(*overrides):
    return resolve(load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.3",
                                                          *overrides]))


def _prefix_until(result, t_stop):
    """The run stopped at ``t_stop`` (one step) and kept its rows up to there."""
    assert abs(result.t_end - t_stop) <= 1.5e-3, result.t_end
    assert len(result.time) > 0 and result.time[-1] <= result.t_end + 1e-12
    assert result.time[-1] >= t_stop - 0.011          # the last logged sample before it


def test_a_torque_of_the_wrong_size_ends_the_run_keeping_its_prefix():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Short(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            out = super().compute(t, terms, ref, state, want_signals)
            return out._replace(torque=out.torque[:1]) if t >= 0.1 else out

    spec.controller.__class__ = Short
    result = spec.run()
    assert result.status == "plugin_error"
    assert result.reason.startswith("controller 'ude' returned a torque of shape (1,)")
    assert result.reason.endswith("at t=0.1")
    _prefix_until(result, 0.1)


def test_a_plant_answer_of_the_wrong_size_ends_the_run_naming_the_plant():
    from udetask.plant.scaled import ScaledPlant

    spec = _spec()

    class Short(ScaledPlant):
        def respond(self, terms, tau, tau_d):
            a, applied = super().respond(terms, tau, tau_d)
            return a, applied[:1]

    spec.plant.__class__ = Short
    result = spec.run()
    assert result.status == "plugin_error"
    assert result.reason.startswith("plant Short: respond returned")
    assert "U(τ) of shape (1,)" in result.reason


def test_a_plugins_exception_ends_the_run_with_its_words_and_keeps_the_prefix():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Raises(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            if t >= 0.15:
                raise RuntimeError("my law has a bug\nsecond line")
            return super().compute(t, terms, ref, state, want_signals)

    spec.controller.__class__ = Raises
    result = spec.run()
    assert result.status == "plugin_error"
    assert result.reason.startswith("controller 'ude' raised RuntimeError: my law has a bug "
                                    "second line at t=0.15")          # (one line)
    assert "test_sim_plugins.py:" in result.reason
    _prefix_until(result, 0.15)
    assert result.metrics().status == "plugin_error"


@pytest.mark.parametrize("exit_code", [0, 1])
def test_a_plugin_that_calls_sys_exit_ends_the_run_as_a_failure(exit_code):
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Exits(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            if t >= 0.05:
                raise SystemExit(exit_code)
            return super().compute(t, terms, ref, state, want_signals)

    spec.controller.__class__ = Exits
    result = spec.run()
    assert result.status == "plugin_error" and "raised SystemExit" in result.reason
    _prefix_until(result, 0.05)


def _raises_keyboard_interrupt():
    from udetask.controllers.ude import UDEController

    class RaisesKeyboardInterrupt(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            if t >= 0.12:
                raise KeyboardInterrupt
            return super().compute(t, terms, ref, state, want_signals)

    return RaisesKeyboardInterrupt


def test_a_keyboard_interrupt_a_scripts_handler_raised_stops_the_run_at_that_step():
    """A script with its own SIGINT handler that raises: its Ctrl-C lands in the plugin."""
    import signal

    from udetask import interrupts

    def scripts_own(signum, frame):
        raise KeyboardInterrupt

    spec = _spec()
    spec.controller.__class__ = _raises_keyboard_interrupt()
    previous = signal.signal(signal.SIGINT, scripts_own)
    try:
        result = spec.run()
    finally:
        signal.signal(signal.SIGINT, previous)
        interrupts.clear()
    assert result.status == "interrupted"
    _prefix_until(result, 0.12)


def test_a_keyboard_interrupt_no_ctrl_c_raised_is_the_plugins_failure():
    """Under udetask's own handlers (a run, a campaign or tune worker) Ctrl-C only sets the
    stop flag: a KeyboardInterrupt is the plugin's own raise, a failure of its run (as an
    interrupt it stopped every later run of a campaign's worker, and resumes never ended)."""
    from udetask import interrupts

    spec = _spec()
    spec.controller.__class__ = _raises_keyboard_interrupt()
    result = spec.run()
    assert result.status == "plugin_error" and "raised KeyboardInterrupt" in result.reason
    assert not interrupts.interrupted()
    _prefix_until(result, 0.12)


def test_a_plugins_message_is_one_safe_line_of_bounded_length():
    from udetask.controllers.ude import UDEController
    from udetask.sim.plugins import MESSAGE_CHARACTERS

    class Loud(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            raise RuntimeError("\n\nfirst\nsecond \x1b[2J\x00" + "x" * 100_000)

    class BadText(Exception):
        def __str__(self):
            raise ValueError("no words")

    class Mute(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            raise BadText

    class Nothing(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            return None

    for law, words in ((Loud, "raised RuntimeError: first second \\x1b[2J\\x00xxx"),
                       (Mute, "raised BadText: (its message could not be read"),
                       (Nothing, "compute returned NoneType, not a ControlOutput")):
        spec = _spec()
        spec.controller.__class__ = law
        result = spec.run()
        assert result.status == "plugin_error" and words in result.reason, result.reason
        assert result.reason.isprintable() and len(result.reason) < MESSAGE_CHARACTERS + 200


def test_a_plugins_failure_in_the_step_size_check_is_said_not_skipped():
    """The check's derivative calls the plugin; its exception there is refused in its words
    (taken as "no derivative here", the check was skipped and an unstable dt ran)."""
    from udetask.controllers.registry import register
    from udetask.controllers.ude import UDEController

    @register
    class FirstCallFails(UDEController):
        name = "test_first_call_fails"
        calls: ClassVar[list[int]] = [0]

        def compute(self, t, terms, ref, state, want_signals=False):
            type(self).calls[0] += 1
            if type(self).calls[0] == 1:
                raise RuntimeError("not ready yet")
            return super().compute(t, terms, ref, state, want_signals)

    cfg = load_config(CONFIGS / "twolink.yaml", ["simulation.duration=0.3",
                                                 "controller.name=test_first_call_fails"])
    with pytest.raises(ContractError, match=r"raised RuntimeError: not ready yet.*in the "
                                            r"step-size check at the start"):
        resolve(cfg)


def test_an_interrupt_reaches_a_slow_plugin_at_its_next_call_not_at_the_blocks_end():
    from udetask import interrupts
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Signalled(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            if t >= 0.1:                      # Ctrl-C arrives while the plugin runs
                interrupts.request_interrupt()
            return super().compute(t, terms, ref, state, want_signals)

    spec.controller.__class__ = Signalled
    try:
        result = spec.run()                   # 0.3 s: one block of the engine
    finally:
        interrupts.clear()
    assert result.status == "interrupted"
    _prefix_until(result, 0.1)


def test_a_nan_state_derivative_of_a_plugin_is_a_divergence_as_in_the_oracle():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class NanState(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            out = super().compute(t, terms, ref, state, want_signals)
            if t >= 0.1:
                return out._replace(state_derivative=np.full_like(out.state_derivative, np.nan))
            return out

    spec.controller.__class__ = NanState
    sim = spec.simulation()
    fast, slow = sim.run(), oracle_loop.run(sim)
    assert fast.status == slow.status == "diverged"
    assert fast.reason == slow.reason
    assert fast.t_end == slow.t_end and abs(fast.t_end - 0.1) <= 1.5e-3
    assert len(fast.time) == len(slow.time)


@pytest.mark.parametrize("what", ["applied", "acceleration"])
def test_a_python_plants_nan_answer_is_a_divergence_as_in_the_oracle(what):
    from udetask.plant.scaled import ScaledPlant

    spec = _spec()

    class NanPlant(ScaledPlant):
        def respond(self, terms, tau, tau_d):
            a, applied = super().respond(terms, tau, tau_d)
            if terms.x[0] < 0.2:               # the arm reaches it at about 0.1 s
                if what == "applied":
                    applied = np.full_like(applied, np.nan)
                else:
                    a = np.full_like(a, np.nan)
            return a, applied

    spec.plant.__class__ = NanPlant
    sim = spec.simulation()
    fast, slow = sim.run(), oracle_loop.run(sim)
    assert fast.status == slow.status == "diverged", (fast.status, fast.reason)
    assert fast.reason == slow.reason and fast.t_end == slow.t_end < 0.3
    assert len(fast.time) == len(slow.time)
    assert np.isfinite(fast.series["tau_applied"]).all()


def test_a_plugins_initial_state_that_raises_is_one_line_naming_it():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class BadStart(UDEController):
        def initial_state(self, terms, ref):
            raise RuntimeError("cannot start")

    spec.controller.__class__ = BadStart
    with pytest.raises(ContractError, match=r"controller 'ude': initial_state raised "
                                            r"RuntimeError: cannot start"):
        spec.run()


@pytest.mark.parametrize("width", [-1, 1.5, True, lambda ctrl: 1 / 0])
def test_a_block_of_a_bad_width_is_a_contract_error_naming_it(width):
    from udetask.controllers.base import Block
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Odd(UDEController):
        state_blocks = (Block("s", width),)

    spec.controller.__class__ = Odd
    spec.controller.__dict__.pop("state_layout", None)
    with pytest.raises(ContractError, match="block 's'"):
        _ = spec.controller.state_layout


def test_an_initial_state_of_the_wrong_size_is_a_contract_error():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Long(UDEController):
        def initial_state(self, terms, ref):
            return np.zeros(super().initial_state(terms, ref).size + 3)

    spec.controller.__class__ = Long
    with pytest.raises(ContractError, match="initial_state returned shape"):
        spec.run()


def test_a_python_plant_that_finds_a_singular_matrix_ends_the_run_as_the_oracle_does():
    from udetask.plant.scaled import ScaledPlant

    spec = _spec()

    class Breaks(ScaledPlant):
        def respond(self, terms, tau, tau_d):
            if terms.x[0] < 0.2:               # the arm reaches it at about 0.1 s
                raise np.linalg.LinAlgError("the plant's mass matrix is singular here")
            return super().respond(terms, tau, tau_d)

    spec.plant.__class__ = Breaks
    sim = spec.simulation()
    fast, slow = sim.run(), oracle_loop.run(sim)
    assert fast.engine == "compiled"
    assert fast.status == slow.status == "singular"
    assert fast.reason == slow.reason and "mass matrix is singular" in fast.reason
    assert fast.t_end == slow.t_end < 0.3


def test_a_plant_that_changes_respond_with_is_refused():
    from udetask.plant.scaled import ScaledPlant

    spec = _spec("plant.actuator={time_constant: 0.005}")

    class Instant(ScaledPlant):              # its own actuator model: the engine has another
        def respond_with(self, terms, tau, tau_d, torque):
            a, applied = self.respond(terms, tau, tau_d)
            return a, applied, np.zeros_like(torque)

    spec.plant.__class__ = Instant
    with pytest.raises(ContractError, match="defines respond_with"):
        spec.run()


def test_a_law_that_rebinds_the_terms_it_is_given_is_refused():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Rebinds(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            terms.x = terms.x.copy()         # the engine writes into terms.x: refused
            return super().compute(t, terms, ref, state, want_signals)

    spec.controller.__class__ = Rebinds
    result = spec.run()
    assert result.status == "plugin_error"
    assert "TaskTerms" in result.reason and "ude" in result.reason


def test_a_signal_a_law_leaves_out_is_nan_as_in_the_oracle():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Quiet(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            out = super().compute(t, terms, ref, state, want_signals)
            signals = None if out.signals is None else {
                k: v for k, v in out.signals.items() if k != "D_hat"}
            return out._replace(signals=signals)

    spec.controller.__class__ = Quiet
    sim = spec.simulation()
    fast, slow = sim.run(), oracle_loop.run(sim)
    assert fast.law == "python"
    assert np.isnan(fast.series["D_hat"]).all() and np.isnan(slow.series["D_hat"]).all()
    np.testing.assert_allclose(fast.series["eta1"], slow.series["eta1"], rtol=1e-9, atol=1e-9)


def test_a_plugins_terms_can_be_copied_and_pickled_as_plain_terms():
    import copy
    import pickle

    from udetask.robot.task_space import TaskTerms
    from udetask.sim.plugins import mirror_terms

    held = mirror_terms(2, 2, 4)
    held.M[:] = [[1.0, 2.0], [3.0, 4.0]]
    for made in (copy.copy(held), copy.deepcopy(held), pickle.loads(pickle.dumps(held))):
        assert type(made) is TaskTerms
        np.testing.assert_array_equal(made.M, held.M)
        made.x = np.ones(2)                      # a copy is the plugin's own: rebinding is fine
    with pytest.raises(ValueError, match=r"rebound TaskTerms\.M"):
        held.M = np.zeros((2, 2))
