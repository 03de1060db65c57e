"""The integrator: the closed-loop run (:mod:`.loop`, in the compiled engine: :mod:`.compiled`),
its Python plugins' bridges (:mod:`.plugins`), the words of its stops (:mod:`.stops`), its
recorder and its constants (:mod:`.settings`; the schema of the ``simulation:`` section is
:mod:`udetask.settings`, below the config)."""

from udetask.sim.loop import Simulation, request_interrupt

__all__ = ["Simulation", "request_interrupt"]
