"""Controllers by name: the built-in ones and those of other packages.

Built-in controllers register with :func:`register`; third-party packages list theirs under
the entry-point group ``udetask.controllers``::

    [project.entry-points."udetask.controllers"]
    my_ctrl = "my_package.module:MyController"

A plugin that fails to load (an import error, not a Controller) is remembered with its reason
and does not hide the others: asking for it by name gives that reason as a one-line error.
"""

from __future__ import annotations

import difflib
from importlib import metadata

from udetask.controllers.base import Controller, ControllerParams
from udetask.errors import ControllerError

_REGISTRY: dict[str, type[Controller]] = {}
_BROKEN: dict[str, str] = {}
_LOADED = [False]


def register(cls: type[Controller]) -> type[Controller]:
    """Class decorator: make ``cls`` available under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise TypeError(f"{cls!r} is not a udetask Controller subclass")
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a non-empty `name`")
    if not (isinstance(cls.Params, type) and issubclass(cls.Params, ControllerParams)):
        raise TypeError(f"{cls.__name__}.Params must subclass ControllerParams")
    _REGISTRY[cls.name] = cls
    return cls


def _load_entry_points() -> None:
    if _LOADED[0]:
        return
    _LOADED[0] = True
    for ep in metadata.entry_points(group="udetask.controllers"):
        if ep.name in _REGISTRY:
            continue
        try:
            cls = ep.load()
            register(cls)
        except Exception as exc:  # a broken third-party plugin must not break the others
            first = (str(exc).splitlines() or [type(exc).__name__])[0]
            _BROKEN[ep.name] = f"{ep.value}: {type(exc).__name__}: {first}"
            continue
        if cls.name != ep.name:
            _REGISTRY.setdefault(ep.name, cls)


def available_controllers() -> list[str]:
    """Names of every registered controller, built-in and from entry points that loaded."""
    _load_entry_points()
    return sorted(_REGISTRY)


def broken_plugins() -> dict[str, str]:
    """Entry points that failed to load: {name: reason}."""
    _load_entry_points()
    return dict(_BROKEN)


def get_controller(name: str, field: str = "controller.name") -> type[Controller]:
    """The controller class registered as ``name`` (errors name ``field``)."""
    if name not in _REGISTRY:
        _load_entry_points()
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name in _BROKEN:
        raise ControllerError(field, f"the plugin {name!r} failed to load ({_BROKEN[name]}); "
                              "fix or uninstall the package that provides it")
    names = available_controllers()
    close = difflib.get_close_matches(str(name), names, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise ControllerError(field, f"unknown controller {name!r}; {hint}available: "
                          f"{', '.join(names)}")
