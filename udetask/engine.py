"""The compiled core, ``udetask._engine`` (``src/engine``): udetask's one closed loop.

Built by ``pip install`` (scikit-build-core, a C++ compiler required) and linked against the
``pin`` wheel's Pinocchio, it holds the task-space terms, the three laws with the null-space
posture, the plants, saturation, the RK4 loop and its checks.  Python prepares a run, fills the
engine's typed parameter structs (:func:`typed`) and receives arrays; numpy versions of every
part live in ``tests/oracles`` and are checked against it function by function.

:func:`core` loads the module once; a missing or mismatched build is an
:class:`EngineMissingError` saying how to get it.
"""

from __future__ import annotations

import importlib
from functools import cache
from typing import Any

from udetask.errors import UdetaskError

#: how to get the engine when it does not load
HOW_TO_BUILD = ("install a C++ compiler (apt-get install g++), then reinstall udetask with "
                "pip install -e .")


class EngineMissingError(UdetaskError):
    """udetask._engine is not built, or was built for another Pinocchio: an install problem
    (exit 2, one line saying how to fix it)."""

    exit_code = 2


@cache
def core() -> Any:
    """The ``udetask._engine`` module; raises :class:`EngineMissingError`."""
    try:
        module = importlib.import_module("udetask._engine")
    except ImportError as exc:
        if isinstance(exc, ModuleNotFoundError) and exc.name == "udetask._engine":
            raise EngineMissingError(f"udetask's compiled engine is not installed; "
                                     f"{HOW_TO_BUILD}") from None
        raise EngineMissingError(f"udetask's compiled engine does not load ({exc}); "
                                 f"{HOW_TO_BUILD}") from None
    import pinocchio as pin

    built = getattr(module, "PINOCCHIO_VERSION", "?")
    if built != pin.__version__:
        raise EngineMissingError(f"udetask's compiled engine was built for Pinocchio {built} "
                                 f"but {pin.__version__} is installed; {HOW_TO_BUILD}")
    return module


def typed(struct_name: str, /, **fields: Any) -> Any:
    """An engine struct ``struct_name`` (``UDEParams``, ``Posture``, ``Settings``, ...) with
    ``fields`` set: a field the struct does not have is an AttributeError, a field left out
    keeps a value the engine refuses when it is used (src/engine/seam.hpp)."""
    struct = getattr(core(), struct_name)()
    for name, value in fields.items():
        if not hasattr(struct, name):
            raise AttributeError(f"the engine's {struct_name} has no field {name!r}")
        setattr(struct, name, value)
    return struct
