"""Validation takes seconds whatever the duration: the time grid is checked up to
``spec.VALIDATED_POINTS`` stage times before the run, the rest by the loop as it tabulates it
(status ``infeasible`` where Assumption 2 or 3 fails); an unreasonable step count is refused."""

from __future__ import annotations

import pytest
from conftest import load

from udetask import spec as spec_module
from udetask.errors import ConfigError
from udetask.spec import resolve, validated_until

# F_12 shrinks until y_d = 0.2 sin(πt) meets it at about t = 5.3 s (Assumption 3)
SHRINKING = "reference.upper=['0.3 - 0.02*t', '0.21 + 0.03*cos(pi*t + pi/2)']"


def test_a_short_run_is_checked_whole_before_it_starts():
    with pytest.raises(ConfigError, match="Assumption 3") as info:
        resolve(load("twolink.yaml", "simulation.duration=8", SHRINKING))
    assert info.value.field == "reference.desired[0]"


def test_a_long_run_checks_the_rest_as_it_goes(monkeypatch):
    monkeypatch.setattr(spec_module, "VALIDATED_POINTS", 2 * 4096 + 1)   # one table block
    spec = resolve(load("twolink.yaml", "simulation.duration=8", SHRINKING))
    horizon = validated_until(spec.settings)
    assert horizon == pytest.approx(4.096)
    assert any("checked before the run up to t=4.096" in w for w in spec.warnings)
    res = spec.run()
    assert res.engine == "compiled"
    assert res.status == "infeasible"
    assert "Assumption 3" in res.reason and "reference.desired[0]" in res.reason
    # the run stopped at the block where it fails, keeping what it computed before
    assert res.t_end == pytest.approx(4.096)
    assert res.time[-1] == pytest.approx(4.09)
    assert not res.metrics().ok


def test_a_duration_of_too_many_steps_is_refused_naming_the_duration():
    with pytest.raises(ConfigError, match=r"simulation\.duration .* steps, more than 1e\+09"):
        load("twolink.yaml", "simulation.duration=1e7")


def test_validating_the_longest_run_checks_a_bounded_grid(monkeypatch):
    tabulated = []
    original = spec_module.Reference.check_assumptions

    def counting(self, times, *args, **kwargs):
        tabulated.append(times.size)
        return original(self, times, *args, **kwargs)

    monkeypatch.setattr(spec_module.Reference, "check_assumptions", counting)
    spec = resolve(load("twolink.yaml", "simulation.duration=1e6"))   # 1e9 steps: allowed
    assert sum(tabulated) == spec_module.VALIDATED_POINTS
    assert validated_until(spec.settings) < 1e6
