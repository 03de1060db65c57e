"""Python laws and plants inside the compiled loop (udetask.sim.plugins and the engine's
bridge): what a plugin returns is checked, its stops end the run in the words of the numpy
oracle loop (tests/oracles/loop.py), and what the engine computes itself a plugin may not
change."""

from __future__ import annotations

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


def test_a_torque_of_the_wrong_size_is_refused_not_read_past():
    from udetask.controllers.ude import UDEController

    spec = _spec()

    class Short(UDEController):
        def compute(self, t, terms, ref, state, want_signals=False):
            out = super().compute(t, terms, ref, state, want_signals)
            return out._replace(torque=out.torque[:1])

    spec.controller.__class__ = Short
    with pytest.raises(ContractError, match="torque of shape"):
        spec.run()


def test_a_plant_answer_of_the_wrong_size_is_refused():
    from udetask.plant.scaled import ScaledPlant

    spec = _spec()

    class Short(ScaledPlant):
        def respond(self, terms, tau, tau_d):
            a, applied = super().respond(terms, tau, tau_d)
            return a, applied[:1]

    spec.plant.__class__ = Short
    with pytest.raises(ValueError, match="applied torque that is not a float64 vector of "
                                         "length 2"):
        spec.run()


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
    with pytest.raises(ValueError, match=r"rebound TaskTerms\.x"):
        spec.run()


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
