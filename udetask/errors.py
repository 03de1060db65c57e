"""One exception hierarchy: callers catch :class:`UdetaskError`.

User mistakes (a bad config, an unknown frame, a start outside the constraints) are
:class:`ConfigError` subclasses carrying the field (or file) and the detail separately, so the
CLI prints ``field: detail`` as one line and exits 2 without anyone parsing the text.  A
controller that breaks its own contract raises :class:`ContractError` (a bug, exit 3).
Anything else is a bug in udetask and keeps its traceback.
"""

from __future__ import annotations


class UdetaskError(Exception):
    """Root of every error udetask raises on purpose."""

    exit_code = 3


class ConfigError(UdetaskError):
    """The configuration, an option or a file it names is wrong.

    ``field`` is the dotted config path (``controller.c1``, ``compare.params.idcsmc.Kp``), an
    option (``--out``) or a file; ``detail`` says what is wrong and how to fix it.
    """

    exit_code = 2

    def __init__(self, field: str, detail: str) -> None:
        self.field = field
        self.detail = detail
        super().__init__(f"{field}: {detail}" if field else detail)


class RobotError(ConfigError):
    """The robot description cannot be used (missing file or mesh, unknown frame or joint)."""


class InfeasibleStartError(ConfigError):
    """Assumptions 1-3 of the paper fail before the run starts."""


class ControllerError(ConfigError):
    """Unknown controller, a plugin that failed to load, or bad controller parameters."""


class ResultsError(ConfigError):
    """A results folder cannot be read (missing, truncated or corrupt files)."""


class ContractError(UdetaskError):
    """A controller broke the contract of :class:`udetask.controllers.Controller` (a bug in
    that controller: an undeclared signal, a state derivative of the wrong length, ...)."""
