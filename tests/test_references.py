"""Trajectories and constraint functions: sympy's exact derivatives against finite
differences, the row constants, the assumptions check, pickling."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from udetask import references as refs
from udetask.errors import ConfigError, InfeasibleStartError
from udetask.references import Reference, TimeFunctions

EXPRS = ["0.2*sin(pi*t)", "0.21 - 0.03*cos(pi*t + pi/2)", "exp(-t)*tanh(2*t) + t**2/10",
         "sqrt(1 + t**2) * atan(t)"]


def test_derivatives_equal_finite_differences():
    f = TimeFunctions(EXPRS, "reference.desired")
    t = np.linspace(0.1, 3.0, 17)
    h = 1e-4
    vals = f.evaluate(t)
    plus, minus = f.evaluate(t + h), f.evaluate(t - h)
    np.testing.assert_allclose(vals[:, 1], (plus[:, 0] - minus[:, 0]) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(vals[:, 2], (plus[:, 1] - minus[:, 1]) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(vals[:, 0, 0], 0.2 * np.sin(np.pi * t), atol=1e-15)


def test_row_constants_follow_the_sample_fields():
    names = [refs.YD, refs.YD_DOT, refs.YD_DDOT, refs.LOWER, refs.LOWER_DOT, refs.LOWER_DDOT,
             refs.UPPER, refs.UPPER_DOT, refs.UPPER_DDOT]
    assert names == list(range(refs.ROWS)) and len(refs.ReferenceSample.FIELDS) == refs.ROWS
    ref = Reference(["0.1*t"], ["1 + t"], ["2 + t**2"])
    s = ref.at(1.0)
    np.testing.assert_allclose([s.yd[0], s.yd_dot[0], s.lower[0], s.lower_dot[0], s.upper[0],
                                s.upper_dot[0], s.upper_ddot[0]], [0.1, 0.1, 2, 1, 3, 2, 2])


def test_a_trajectory_leaving_its_box_names_the_time_and_axis():
    ref = Reference(["0.5*t"], ["1"], ["1"])
    with pytest.raises(InfeasibleStartError, match=r"t=2") as info:
        ref.check_assumptions(np.linspace(0, 3, 301), ["x"])
    assert info.value.field == "reference.desired[0]"


def test_unknown_names_are_refused():
    with pytest.raises(ConfigError, match="unknown"):
        TimeFunctions(["foo(t)"], "reference.desired")
    with pytest.raises(ConfigError, match="unknown name"):
        TimeFunctions(["x + t"], "reference.desired")


def test_references_pickle_by_their_texts():
    ref = Reference(EXPRS[:2], ["1", "1"], ["1", "1"])
    back = pickle.loads(pickle.dumps(ref))
    t = np.linspace(0, 1, 11)
    np.testing.assert_array_equal(back.table(t).values, ref.table(t).values)


def test_a_family_of_functions_stands_for_expressions_and_pickles_with_the_reference():
    from udetask.data_reference import SampledFunctions

    t = np.linspace(0, 2, 41)
    lower = SampledFunctions(t, np.column_stack([1 + 0 * t, 1 + t]), "reference.lower")
    ref = Reference(["0.1*t", "0"], lower, ["1", "2"])
    assert ref.families[1] is lower
    s = ref.at(1.0)
    np.testing.assert_allclose([s.lower[1], s.lower_dot[1], s.lower_ddot[1]], [2, 1, 0],
                               atol=1e-12)
    back = pickle.loads(pickle.dumps(ref))
    np.testing.assert_array_equal(back.table(t).values, ref.table(t).values)


def test_a_family_of_the_wrong_size_or_order_is_refused():
    from udetask.data_reference import SampledFunctions

    t = np.linspace(0, 2, 41)
    with pytest.raises(ConfigError, match=r"has 1 entries but reference\.desired has 2") as e:
        Reference(["0", "0"], SampledFunctions(t, t, "reference.lower"), ["1", "1"])
    assert e.value.field == "reference.lower"
    with pytest.raises(ConfigError, match="orders 3"):
        Reference(["0"], TimeFunctions(["1"], "reference.lower", orders=1), ["1"])
