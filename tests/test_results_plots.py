"""The figures (udetask.results.plots): written lines keep what the pixels show (every run of
samples keeps its minimum and maximum).  Who draws compare's figures: test_figure_process."""

from __future__ import annotations

import numpy as np

from udetask.results import plots


def test_a_decimated_line_keeps_every_run_of_samples_extremes():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 20.0, 20001)
    y = np.sin(t) + 0.3 * rng.standard_normal(t.size)      # a noisy, chattering line
    td, yd = plots.decimated(t, y, 1000)
    assert yd.size <= 1000 + 2 and td.size == yd.size
    assert np.all(np.diff(td) > 0)                          # in order, samples of the line
    assert np.isin(td, t).all()
    width = -(-t.size // 500)
    for start in range(0, t.size - width, width):          # each run's min and max are kept
        chunk = y[start:start + width]
        assert chunk.min() in yd and chunk.max() in yd
    assert (td[0], td[-1]) == (t[0], t[-1])


def test_a_break_in_the_line_is_kept_and_short_lines_are_untouched():
    t = np.linspace(0.0, 1.0, 5001)
    y = np.cos(t)
    y[2500] = np.nan                                        # a diverged sample: a gap
    _, yd = plots.decimated(t, y, 200)
    assert np.isnan(yd).sum() == 1 and yd.size <= 200 + 4
    short = np.arange(10.0)
    assert plots.decimated(short, short, 200)[1] is short
    assert plots.decimated(t, y, None)[1] is y              # interactive: every sample
