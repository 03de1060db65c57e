"""numba kernels compiled on their first call, so that importing udetask never imports numba.

The Python loop's small-matrix kernels are numba functions (``cache=True``: compiled once per
machine, then loaded).  Importing numba costs about 0.4 s, which a run served by the compiled
engine (:mod:`udetask.sim.compiled`) never needs; :func:`njit` therefore returns a
:class:`Kernel` that imports numba and compiles the function on its first call.  Before
compiling, the kernels a function calls (module globals that are themselves :class:`Kernel`
objects) are compiled and rebound in its module, so numba sees dispatchers it can call.
``NUMBA_DISABLE_JIT=1`` still runs the identical source as plain Python.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


class Kernel:
    """A numba kernel compiled on first use (module docstring)."""

    def __init__(self, fn: Callable[..., Any], options: dict[str, Any]) -> None:
        self.py_func = fn
        self.options = options
        self._dispatcher: Callable[..., Any] | None = None
        functools.update_wrapper(self, fn)

    def dispatcher(self) -> Callable[..., Any]:
        """The numba dispatcher (compiling this kernel's callees first)."""
        if self._dispatcher is None:
            import numba

            scope = self.py_func.__globals__
            for name in self.py_func.__code__.co_names:
                callee = scope.get(name)
                if isinstance(callee, Kernel):
                    scope[name] = callee.dispatcher()
            self._dispatcher = numba.njit(**self.options)(self.py_func)
        return self._dispatcher

    def __call__(self, *args: Any) -> Any:
        return self.dispatcher()(*args)


def njit(fn: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit`` with the same options, deferred to the first call."""
    if fn is not None:
        return Kernel(fn, options)
    return lambda f: Kernel(f, options)
