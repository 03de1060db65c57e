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
:attr:`LawBridge.stop_message`.  Any other exception propagates out of the run.
"""

from __future__ import annotations

import numpy as np

from udetask.controllers.base import BarrierBroken, Controller
from udetask.errors import ContractError
from udetask.plant.base import Plant
from udetask.references import ROWS, ReferenceSample
from udetask.robot.task_space import HeldTerms

#: the bridges' stop answers (src/engine/python_plugins.hpp, PluginStopped)
STOP_BARRIER, STOP_SINGULAR = 1, 2


def mirror_terms(n: int, m: int, nq: int) -> HeldTerms:
    """A TaskTerms whose arrays the engine fills (C-contiguous float64, fixed sizes, never
    rebound)."""
    return HeldTerms(n, m, nq)


def _stopped(bridge: LawBridge | PlantBridge, exc: Exception) -> int:
    """The stop a bridge answers for a plugin's BarrierBroken or LinAlgError (module
    docstring), its message kept in ``bridge.stop_message``."""
    bridge.stop_message = str(exc)
    return STOP_BARRIER if isinstance(exc, BarrierBroken) else STOP_SINGULAR


def _answer(bridge: LawBridge | PlantBridge, call, *args):
    """``call(*args)``, or the stop the bridge answers instead (:func:`_stopped`)."""
    try:
        return call(*args)
    except (BarrierBroken, np.linalg.LinAlgError) as exc:
        return _stopped(bridge, exc)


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

    def compute(self, t: float, want_signals: bool) -> tuple[np.ndarray, ...] | int:
        """τ, ż and the flat signal vector at the state the engine wrote (a signal the law
        leaves out is NaN, as in the Python loop's log)."""
        ctrl = self.controller
        try:
            out = ctrl.compute(t, self.terms, self._sample, self.state, want_signals)
        except (BarrierBroken, np.linalg.LinAlgError) as exc:
            return _stopped(self, exc)
        torque, zdot = out.torque, out.state_derivative
        if type(torque) is not np.ndarray or torque.dtype != np.float64 \
                or not torque.flags.c_contiguous:
            torque = np.ascontiguousarray(torque, dtype=float)
        if type(zdot) is not np.ndarray or zdot.dtype != np.float64 \
                or not zdot.flags.c_contiguous:
            zdot = np.ascontiguousarray(zdot, dtype=float)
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
                self.signals[where] = value
        return torque, zdot, self.signals


class PlantBridge:
    """What the engine calls for a Python plant (:meth:`Plant.respond`)."""

    def __init__(self, plant: Plant, n: int, m: int, nq: int) -> None:
        self.plant = plant
        self.terms = mirror_terms(n, m, nq)
        self.torque = np.zeros(n)
        self.disturbance = np.zeros(n)
        self.stop_message = ""

    def respond(self) -> tuple[np.ndarray, np.ndarray] | int:
        """(q̈, U(τ)) at the state, torque and τ_d the engine wrote (the engine refuses
        anything but two float64 vectors of n numbers)."""
        answer = _answer(self, self.plant.respond, self.terms, self.torque, self.disturbance)
        if isinstance(answer, int):
            return answer
        a, applied = answer
        return (np.ascontiguousarray(a, dtype=float),
                np.ascontiguousarray(applied, dtype=float))
