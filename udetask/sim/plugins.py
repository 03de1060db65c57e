"""Python plugins inside the compiled loop: the bridges the engine calls.

A controller without a compiled law (a user's plugin, or a subclass of a built-in that changes
its law) and a plant without a compiled counterpart (a user's plant) run in the compiled loop
(``src/engine/python_plugins.hpp``): at every stage the engine writes the nominal terms into
the bridge's :class:`~udetask.robot.task_space.TaskTerms` (its numpy arrays, which the engine
holds), the reference row and the state into the bridge's arrays, and calls the bridge, which
calls the plugin's own ``compute`` or ``respond``.  The loop, the other terms, saturation,
τ_d, the checks and the log stay in C++.

A bridge answers with arrays, or with an int for a stop it recorded: 1 for
:class:`~udetask.controllers.base.BarrierBroken` (the law is undefined: status
``constraint_violated``), 2 for a singular matrix (``singular``), with the message kept in
:attr:`LawBridge.stop_message`.  In a simulated run (``in_run``) every other exception of the
plugin is a stop too: 3, the run ends ``plugin_error`` keeping its prefix, the exception's
words (type, first line, the plugin's file and line) kept in ``stop_message`` (not the
exception: its traceback holds the frame of the run's loop, a cycle through the engine that no
collector can break); a KeyboardInterrupt raised in the plugin (a script's own SIGINT handler), or
Ctrl-C seen at a call (the run's stop flag), is 4: the run ends ``interrupted`` at that step,
not after its block (a slow plugin would take seconds to get there).  In a user's own loop
(:mod:`udetask.controller`) the plugin's exceptions are the caller's: they propagate.
"""

from __future__ import annotations

import os
import signal
import threading
import traceback
from pathlib import Path

import numpy as np

from udetask.controllers.base import BarrierBroken, Controller, ControlOutput
from udetask.errors import ContractError, printable
from udetask.interrupts import interrupted, request_interrupt, standalone_handler
from udetask.plant.base import Plant
from udetask.references import ROWS, ReferenceSample
from udetask.robot.task_space import HeldTerms

#: the bridges' stop answers (src/engine/closed_loop.hpp, PluginStop)
STOP_BARRIER, STOP_SINGULAR, STOP_FAILED, STOP_INTERRUPTED = 1, 2, 3, 4


#: characters of a plugin's message a reason keeps
MESSAGE_CHARACTERS = 300
_UDETASK = str(Path(__file__).resolve().parent.parent) + os.sep   # udetask's own files


def message_of(exc: BaseException, limit: int = MESSAGE_CHARACTERS) -> str:
    """A plugin exception's message on one line, safe for a terminal and a report (line
    breaks and runs of spaces as one space, control characters escaped, at most ``limit``
    characters): its ``str()``, which is the plugin's code and may itself fail."""
    try:
        text = str(exc)
    except Exception:
        return f"(its message could not be read: {type(exc).__name__}.__str__ failed)"
    if not isinstance(text, str):
        return "(its message is not text)"
    return printable(" ".join(text.split()), limit)


def failure_words(what: str, exc: BaseException, t: float | None = None) -> str:
    """``what`` (``controller 'name'``, ``plant Name``) raised ``exc``: its type, its message
    (:func:`message_of`) and where: the innermost frame of the traceback outside udetask's
    own code (the plugin's line), in one line."""
    text = message_of(exc)
    frames = traceback.extract_tb(exc.__traceback__) if exc.__traceback__ else []
    theirs = [f for f in frames if not str(f.filename).startswith(_UDETASK)] or frames
    where = (f" ({printable(theirs[-1].filename, 200)}:{theirs[-1].lineno} in "
             f"{printable(theirs[-1].name, 80)})" if theirs else "")
    when = f" at t={t:.6g}" if t is not None else ""
    kind = printable(type(exc).__name__, 80)
    return f"{what} raised {kind}{': ' + text if text else ''}{when}{where}"


def _sigint_raises_here() -> bool:
    """True when a Ctrl-C could have raised a KeyboardInterrupt where the plugin runs: the
    main thread, with a SIGINT handler that is not udetask's own (a script's handler that
    raises).  Under udetask's handlers (and in workers that ignore SIGINT) Ctrl-C only sets
    the stop flag, so a KeyboardInterrupt there is the plugin's own raise, a failure."""
    if threading.current_thread() is not threading.main_thread():
        return False
    return signal.getsignal(signal.SIGINT) not in (request_interrupt, standalone_handler,
                                                   signal.SIG_IGN, signal.SIG_DFL, None)


def mirror_terms(n: int, m: int, nq: int) -> HeldTerms:
    """A TaskTerms whose arrays the engine fills (C-contiguous float64, fixed sizes, never
    rebound)."""
    return HeldTerms(n, m, nq)


def _stopped(bridge: LawBridge | PlantBridge, exc: Exception) -> int:
    """The stop a bridge answers for a plugin's BarrierBroken or LinAlgError (module
    docstring), its message (one line, :func:`message_of`) kept in ``bridge.stop_message``."""
    bridge.stop_message = message_of(exc)
    bridge.last_stop = STOP_BARRIER if isinstance(exc, BarrierBroken) else STOP_SINGULAR
    return bridge.last_stop


def _failed(bridge: LawBridge | PlantBridge, exc: BaseException, t: float | None) -> int:
    """The stop a bridge in a run answers for any other exception of its plugin (module
    docstring): 4 for a KeyboardInterrupt that a Ctrl-C raised (the run's stop flag is set:
    the run ends ``interrupted``), else 3 with the exception's words kept."""
    if isinstance(exc, KeyboardInterrupt) and (interrupted() or _sigint_raises_here()):
        request_interrupt()
        bridge.last_stop = STOP_INTERRUPTED
        return STOP_INTERRUPTED
    if isinstance(exc, ContractError):       # the bridge's own words, naming the plugin
        bridge.stop_message = message_of(exc, 2 * MESSAGE_CHARACTERS) + (
            f" at t={t:.6g}" if t is not None else "")
    else:
        bridge.stop_message = failure_words(bridge.what, exc, t)
    bridge.last_stop = STOP_FAILED
    return STOP_FAILED


class LawBridge:
    """What the engine calls for a Python control law (:class:`Controller.compute`)."""

    def __init__(self, controller: Controller, n: int, m: int, nq: int) -> None:
        self.controller = controller
        self.terms = mirror_terms(n, m, nq)
        self.state = np.zeros(controller.state_layout.size)
        self.reference = np.zeros((ROWS, m))
        self.signals = np.zeros(controller.signal_layout.size)
        self._sample = ReferenceSample(self.reference)
        self._slices = {name: controller.signal_layout.slice(name)
                        for name in controller.signal_names()}
        self.stop_message = ""
        self.what = f"controller {controller.name!r}"
        #: in a simulated run (set by the loop): every exception of the plugin is a stop
        self.in_run = False
        #: the stop answered last (0: none since it was reset; the step-size check reads it)
        self.last_stop = 0

    def compute(self, t: float, want_signals: bool) -> tuple[np.ndarray, ...] | int:
        """τ, ż and the flat signal vector at the state the engine wrote (a signal the law
        leaves out is NaN, as in the Python loop's log), or a stop (module docstring)."""
        if not self.in_run:
            return self._compute(t, want_signals)
        if interrupted():
            self.last_stop = STOP_INTERRUPTED
            return STOP_INTERRUPTED
        try:
            return self._compute(t, want_signals)
        except BaseException as exc:    # the plugin's own: the run stops, keeping its prefix
            return _failed(self, exc, t)

    def _compute(self, t: float, want_signals: bool) -> tuple[np.ndarray, ...] | int:
        ctrl = self.controller
        try:
            out = ctrl.compute(t, self.terms, self._sample, self.state, want_signals)
        except (BarrierBroken, np.linalg.LinAlgError) as exc:
            return _stopped(self, exc)
        if not isinstance(out, ControlOutput):
            raise ContractError(f"controller {ctrl.name!r}: compute returned "
                                f"{type(out).__name__}, not a ControlOutput(torque, "
                                "state_derivative, signals)")
        torque, zdot = out.torque, out.state_derivative
        try:
            if type(torque) is not np.ndarray or torque.dtype != np.float64 \
                    or not torque.flags.c_contiguous:
                torque = np.ascontiguousarray(torque, dtype=float)
            if type(zdot) is not np.ndarray or zdot.dtype != np.float64 \
                    or not zdot.flags.c_contiguous:
                zdot = np.ascontiguousarray(zdot, dtype=float)
        except (TypeError, ValueError):
            raise ContractError(f"controller {ctrl.name!r} returned a torque or state "
                                "derivative that is not an array of real numbers") from None
        if torque.shape != (ctrl.n,) or zdot.shape != self.state.shape:
            raise ContractError(f"controller {ctrl.name!r} returned a torque of shape "
                                f"{torque.shape} and a state derivative of shape {zdot.shape}; "
                                f"its contract says ({ctrl.n},) and {self.state.shape}")
        if want_signals:
            self.signals.fill(np.nan)
            for name, value in (out.signals or {}).items():
                where = self._slices.get(name)
                if where is None:
                    raise ContractError(
                        f"controller {ctrl.name!r} returned the signal {name!r}, which its "
                        f"signal_blocks do not declare (declared: "
                        f"{', '.join(self._slices) or 'none'})")
                try:
                    self.signals[where] = value
                except (ValueError, TypeError):
                    raise ContractError(
                        f"controller {ctrl.name!r} returned the signal {name!r} of shape "
                        f"{np.shape(value)}; its signal_blocks declare "
                        f"{where.stop - where.start} numbers") from None
        return torque, zdot, self.signals


class PlantBridge:
    """What the engine calls for a Python plant (:meth:`Plant.respond`)."""

    def __init__(self, plant: Plant, n: int, m: int, nq: int) -> None:
        self.plant = plant
        self.terms = mirror_terms(n, m, nq)
        self.torque = np.zeros(n)
        self.disturbance = np.zeros(n)
        self.stop_message = ""
        self.what = f"plant {type(plant).__name__}"       # (only ever in a simulated run)
        self.last_stop = 0

    def respond(self) -> tuple[np.ndarray, np.ndarray] | int:
        """(q̈, U(τ)) at the state, torque and τ_d the engine wrote, or a stop (module
        docstring)."""
        if interrupted():
            self.last_stop = STOP_INTERRUPTED
            return STOP_INTERRUPTED
        try:
            answer = self.plant.respond(self.terms, self.torque, self.disturbance)
            try:
                a, applied = answer
                a = np.ascontiguousarray(a, dtype=float)
                applied = np.ascontiguousarray(applied, dtype=float)
            except (TypeError, ValueError):
                raise ContractError(f"{self.what}: respond returned {type(answer).__name__}, "
                                    "not (q̈, U(τ)): two arrays of real numbers") from None
            n = self.torque.shape[0]
            if a.shape != (n,) or applied.shape != (n,):
                raise ContractError(f"{self.what}: respond returned q̈ of shape {a.shape} and "
                                    f"U(τ) of shape {applied.shape}; the arm needs ({n},) each")
            return a, applied
        except (BarrierBroken, np.linalg.LinAlgError) as exc:
            return _stopped(self, exc)
        except BaseException as exc:    # the plugin's own: the run stops, keeping its prefix
            return _failed(self, exc, None)
