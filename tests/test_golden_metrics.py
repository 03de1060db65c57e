"""udetask's answers do not drift: every case of ``tests/golden/metrics.json`` gives the same
metrics to 1e-12 relative.  The file and the script that writes it say when it may change."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(HERE))
import regenerate  # noqa: E402

GOLDEN = json.loads((HERE / "metrics.json").read_text())
CASES = [pytest.param(k, marks=[pytest.mark.slow] if v["slow"] else [])
         for k, v in GOLDEN.items() if not k.startswith("_")]


def test_the_golden_file_lists_every_case_of_the_script():
    assert set(regenerate.CASES) == {k for k in GOLDEN if not k.startswith("_")}


@pytest.mark.parametrize("case", CASES)
def test_metrics_equal_the_golden_file(case):
    expected = GOLDEN[case]["metrics"]
    got = regenerate.run_case(case)
    assert set(got) == set(expected)
    for key, value in expected.items():
        if isinstance(value, (str, int)) or value is None:
            assert got[key] == value, key
        else:
            np.testing.assert_allclose(np.array(got[key], float), np.array(value, float),
                                       rtol=1e-12, atol=1e-15, err_msg=key)
