"""One exception hierarchy: callers catch :class:`UdetaskError`.

User mistakes (a bad config, an unknown frame, a start outside the constraints) are subclasses
whose message names the field or file and the fix; the CLI prints that one line and exits
non-zero.  Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class UdetaskError(Exception):
    """Root of every error udetask raises on purpose."""

    exit_code = 1


class ConfigError(UdetaskError):
    """The configuration (or a file it names) is wrong; the message names the field and fix."""

    exit_code = 2

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class RobotError(ConfigError):
    """The robot description cannot be used (missing file or mesh, unknown frame or joint)."""


class InfeasibleStartError(ConfigError):
    """Assumptions 1-3 of the paper fail before the run starts."""


class ControllerError(ConfigError):
    """Unknown controller or bad controller parameters."""


class SimulationError(UdetaskError):
    """A run could not be carried out (not a diverged run: that is a result, not an error)."""

    exit_code = 3
