"""numba kernels compiled on their first call, so that importing udetask never imports numba.

The Python loop's small-matrix kernels are numba functions (``cache=True``: compiled once per
machine, then loaded).  Importing numba costs about 0.4 s, which a run served by the compiled
engine (:mod:`udetask.sim.compiled`) never needs; :func:`njit` therefore returns a
:class:`Kernel` that imports numba and compiles the function on its first call.  A kernel
that calls another (a module global that is a :class:`Kernel`) is typed by numba through
that :class:`Kernel` itself: numba's ``typeof`` is taught, once, that a :class:`Kernel` has
the type of its own dispatcher, so the callee compiles for the argument types it is called
with and nothing is rebound in any module (each module's globals stay what its source says).
``NUMBA_DISABLE_JIT=1`` still runs the identical source as plain Python.

Compiling the kernels takes tens of seconds on the first run on a machine, which would
otherwise be silent: the first time numba actually compiles one in a process (its
``numba:compile`` event, which numba raises only on a cache miss, never when it loads a kernel
from its cache) one line goes to stderr, :data:`COMPILING_NOTICE`.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any

#: said once per process when numba compiles a kernel instead of loading it from its cache
COMPILING_NOTICE = ("udetask: compiling the Python loop's numba kernels (first run only, "
                    "then cached; tens of seconds) ...")
_LISTENING = [False]
_TYPED = [False]


def _announce_compiles() -> None:
    """Print :data:`COMPILING_NOTICE` on the first ``numba:compile`` event of this process."""
    if _LISTENING[0]:
        return
    _LISTENING[0] = True
    from numba.core import event

    class FirstCompile(event.Listener):
        said = False

        def on_start(self, data: Any) -> None:
            if not self.said:
                self.said = True
                print(COMPILING_NOTICE, file=sys.stderr, flush=True)

        def on_end(self, data: Any) -> None:
            pass

    event.register("numba:compile", FirstCompile())


def _type_kernels_as_their_dispatchers() -> None:
    """Teach numba, once per process, that a :class:`Kernel` called from a kernel has its
    dispatcher's type (how numba types a call to any jitted function)."""
    if _TYPED[0]:
        return
    _TYPED[0] = True
    from numba.core.typing.typeof import typeof_impl

    @typeof_impl.register(Kernel)
    def _typeof_kernel(kernel: Kernel, context: Any) -> Any:
        return typeof_impl(kernel.dispatcher(), context)


class Kernel:
    """A numba kernel compiled on first use (module docstring)."""

    def __init__(self, fn: Callable[..., Any], options: dict[str, Any]) -> None:
        self.py_func = fn
        self.options = options
        self._dispatcher: Callable[..., Any] | None = None
        functools.update_wrapper(self, fn)

    def dispatcher(self) -> Callable[..., Any]:
        """The numba dispatcher of this kernel (made on first use; numba compiles it for each
        new argument type, or loads it from its cache)."""
        if self._dispatcher is None:
            import numba

            _announce_compiles()
            _type_kernels_as_their_dispatchers()
            self._dispatcher = numba.njit(**self.options)(self.py_func)
        return self._dispatcher

    def __call__(self, *args: Any) -> Any:
        return self.dispatcher()(*args)


def njit(fn: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit`` with the same options, deferred to the first call."""
    if fn is not None:
        return Kernel(fn, options)
    return lambda f: Kernel(f, options)
