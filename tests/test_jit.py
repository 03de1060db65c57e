"""Kernels compiled on their first call: a kernel that calls another is typed through the
callee's own :class:`~udetask.jit.Kernel`, so no module's globals are rewritten."""

from __future__ import annotations

import importlib.util
import sys
import textwrap

import numpy as np

from udetask.jit import Kernel

MODULE = textwrap.dedent("""
    import numpy as np
    from udetask.jit import njit

    @njit
    def twice_into(a, out):
        for i in range(a.shape[0]):
            out[i] = 2.0 * a[i]
        return True

    @njit
    def doubled_sum(a):
        out = np.empty_like(a)
        return out.sum() if twice_into(a, out) else -1.0

    @njit
    def total(a):
        return doubled_sum(a) + a.sum()
""")


def _load(tmp_path, name):
    path = tmp_path / f"{name}.py"
    path.write_text(MODULE)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_a_kernel_calling_kernels_compiles_on_first_call_and_rebinds_nothing(tmp_path):
    module = _load(tmp_path, "udetask_jit_probe")
    try:
        before = dict(vars(module))
        assert all(isinstance(before[k], Kernel) for k in ("twice_into", "doubled_sum", "total"))
        assert all(before[k]._dispatcher is None for k in ("twice_into", "doubled_sum", "total"))
        a = np.arange(5.0)
        assert module.total(a) == 3.0 * a.sum()
        assert vars(module) == before                 # the callees are still the Kernels
        assert module.total.py_func.__globals__["doubled_sum"] is before["doubled_sum"]
        # each callee compiled for the types it was called with, through its own Kernel
        assert module.doubled_sum._dispatcher is not None
        assert module.twice_into._dispatcher is not None
        assert module.doubled_sum(a) == 2.0 * a.sum()  # callable directly as well
    finally:
        sys.modules.pop("udetask_jit_probe", None)
