"""Baseline (b): inverse dynamics control with a chattering-free continuous sliding-mode
controller (IDCSMC) of ref. [42] (Asar, Elawady, Sarhan, Multibody Syst. Dyn. 2019).

**Re-implemented from the law quoted in the paper and Table II's parameters, not from ref.
[42]'s full text.**  The quoted law is

    τ = M0 J⁻¹ (ÿ_d - J̇ q̇ + K_s s) + C0 q̇ + G0 - d̂(t),
    s = K_d (ẏ_d - ẏ) + K_p (y_d - y),

and the reconstructed disturbance estimate is continuous sliding mode,

    d̂̇ = -k1 M0 J⁻¹ tanh(s / ε),   d̂(0) = 0,

with the boundary layer ε a named option.  For n > m joints M0 J⁻¹ becomes Jᵀ Λ (that is
M0 J̄, J̄ the dynamically consistent inverse) and the null-space posture term is added.  It
has no saturation or constraint handling by design: the paper reports that it violates both.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from udetask.controllers.base import Block, CompiledController, ControllerParams, Gain
from udetask.controllers.registry import register
from udetask.engine import typed


class IDCSMCParams(ControllerParams):
    """Table II's IDCSMC parameters (gains as one number or one per task axis)."""

    k1: float = Field(10.0, ge=0, description="disturbance-estimate gain")
    Kp: Gain = Field(100.0, description="sliding-surface position gain")
    Kd: Gain = Field(20.0, description="sliding-surface velocity gain")
    Ks: Gain = Field(1.0, description="sliding-surface feedback gain")
    epsilon: float = Field(0.01, gt=0, description="boundary layer of tanh(s/ε) "
                           "(reconstruction)")


@register
class IDCSMCController(CompiledController[IDCSMCParams]):
    """Inverse dynamics + continuous sliding-mode disturbance estimate (reconstruction of [42])."""

    name = "idcsmc"
    label = "IDCSMC [42]"
    color = "tab:green"
    Params = IDCSMCParams
    needs_feasible_output = False
    state_blocks = (Block("d_hat", "n", doc="d̂, joint-space disturbance estimate"),)
    signal_blocks = (Block("d_hat", "n"), Block("sliding_surface", doc="s"))

    def __init__(self, setup, params: IDCSMCParams | None = None) -> None:
        super().__init__(setup, params)
        self.Kp, self.Kd, self.Ks = self.per_axis("Kp", "Kd", "Ks")
        self.inv_eps = 1.0 / self.params.epsilon

    compiled_law = "idcsmc"

    def compiled_parameters(self) -> Any:
        """The law's constants as the engine's ``IDCSMCParams``
        (src/engine/controllers/idcsmc.hpp: the quoted law and the estimate's derivative)."""
        return typed("IDCSMCParams", Kp=self.Kp, Kd=self.Kd, Ks=self.Ks, k1=self.params.k1,
                     inv_eps=self.inv_eps)
