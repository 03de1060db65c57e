"""One exception hierarchy: callers catch :class:`UdetaskError`.

User mistakes (a bad config, an unknown frame, a start outside the constraints) are
:class:`ConfigError` subclasses carrying the field (or file) and the detail separately, so the
CLI prints ``field: detail`` as one line and exits 2 without anyone parsing the text.  A
controller that breaks its own contract raises :class:`ContractError` (a bug, exit 3).
Anything else is a bug in udetask and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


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


class UnknownKeyError(ConfigError):
    """A key the schema does not have: a typo, a section that does not exist, or a key set
    under something that is not a section.  Callers that must tell "no such key" from "a bad
    value" (a campaign's varied keys) catch this type."""


class RobotError(ConfigError):
    """The robot description cannot be used (missing file or mesh, unknown frame or joint)."""


class InfeasibleStartError(ConfigError):
    """Assumptions 1-3 of the paper fail before the run starts."""


class ControllerError(ConfigError):
    """Unknown controller, a plugin that failed to load, or bad controller parameters."""


class UnknownParameterError(ControllerError):
    """A key that is not a parameter of the controller it is given to.  Not an
    :class:`UnknownKeyError`: which parameters exist depends on the controller, which a
    campaign may vary with them (``controller.name`` and ``controller.Kp`` together)."""


class ResultsError(ConfigError):
    """A results folder cannot be read (missing, truncated or corrupt files)."""


class ContractError(UdetaskError):
    """A controller broke the contract of :class:`udetask.controllers.Controller` (a bug in
    that controller: an undeclared signal, a state derivative of the wrong length, ...)."""


class StepInputError(UdetaskError, ValueError):
    """A call of :meth:`udetask.controller.SampledController.step` (or ``reset``) got an input
    it cannot use: an array of the wrong size, a NaN or inf, a time before the previous
    instant, a step before ``reset``.  ``field`` names the argument (``q``, ``dq``, ``t``,
    ``tau_applied``; ``q[2]`` for one entry), ``detail`` says what is wrong; the controller's
    state is unchanged."""

    exit_code = 2

    def __init__(self, field: str, detail: str) -> None:
        self.field = field
        self.detail = detail
        super().__init__(f"{field}: {detail}")


class ControlLawError(UdetaskError):
    """The control law is undefined at a measured state (a barrier crossed, a singular
    task-space inertia): what ends a simulated run ``constraint_violated`` or ``singular``
    ends a user's loop with this, ``status`` saying which; the state is unchanged."""

    def __init__(self, status: str, detail: str) -> None:
        self.status = status
        self.detail = detail
        super().__init__(detail)


def resolved_or_refused(path: Path, field: str) -> Path:
    """``path.resolve()``, a loop of symbolic links (Python 3.11 raises RuntimeError there:
    a traceback) refused as a :class:`ConfigError` naming ``field``."""
    try:
        return path.resolve()
    except RuntimeError:
        raise ConfigError(field, f"{str(path)[:200]!r} is a loop of symbolic links; give a "
                          "path to a file or folder") from None


def printable(text: object, limit: int | None = None) -> str:
    """``text`` safe for a terminal: every non-printable character (a control byte, a line
    break) replaced by its Python escape (``\\x00``), cut to ``limit`` characters with "..."."""
    shown = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in str(text))
    return shown if limit is None or len(shown) <= limit else shown[:limit] + "..."
