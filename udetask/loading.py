"""Reading a run config with udetask's controllers: :func:`load_config` and
:func:`config_from_dict` of :mod:`udetask.config`, bound to the controller registry.

The schema (:mod:`udetask.config`) sits below the controllers and finds a controller only
through the lookup its caller passes; this module, above both, passes
:func:`udetask.controllers.registry.get_controller` (the built-in controllers, those
registered in this process and the entry-point plugins).  Pass ``controllers=`` to validate
against another lookup.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import udetask.config as _schema
from udetask.config import Config, ControllerLookup
from udetask.controllers.registry import get_controller

__all__ = ["config_from_dict", "load_config"]


def load_config(path: str | Path, overrides: list[str] | tuple[str, ...] = (), *,
                controllers: ControllerLookup = get_controller) -> Config:
    """Read, override (``a.b=value`` items) and validate a config file, its controllers
    found in udetask's registry unless ``controllers`` is given."""
    return _schema.load_config(path, overrides, controllers=controllers)


def config_from_dict(data: dict[str, Any], base_dir: Path = Path("."), *,
                     controllers: ControllerLookup = get_controller) -> Config:
    """Validate plain data as a :class:`~udetask.config.Config` (relative paths against
    ``base_dir``), its controllers found in udetask's registry unless ``controllers`` is
    given."""
    return _schema.config_from_dict(data, base_dir, controllers=controllers)
