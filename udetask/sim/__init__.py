"""The integrator: the RK4 step (:mod:`.rk4`), the closed-loop run (:mod:`.loop`), its
per-step checks (:mod:`.stops`), its recorder and its settings."""

from udetask.sim.loop import Simulation, request_interrupt
from udetask.sim.rk4 import rk4_step
from udetask.sim.settings import SimulationSettings

__all__ = ["Simulation", "SimulationSettings", "request_interrupt", "rk4_step"]
