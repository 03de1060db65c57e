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

import numpy as np
from pydantic import Field

from udetask.controllers.base import Block, Controller, ControllerParams, ControlOutput, Gain
from udetask.controllers.registry import register
from udetask.jit import njit
from udetask.linalg import mtv, mv
from udetask.references import YD, YD_DDOT, YD_DOT, ReferenceSample
from udetask.robot.task_space import TaskTerms, joint_torque


class IDCSMCParams(ControllerParams):
    """Table II's IDCSMC parameters (gains as one number or one per task axis)."""

    k1: float = Field(10.0, ge=0, description="disturbance-estimate gain")
    Kp: Gain = Field(100.0, description="sliding-surface position gain")
    Kd: Gain = Field(20.0, description="sliding-surface velocity gain")
    Ks: Gain = Field(1.0, description="sliding-surface feedback gain")
    epsilon: float = Field(0.01, gt=0, description="boundary layer of tanh(s/ε) "
                           "(reconstruction)")


@register
class IDCSMCController(Controller[IDCSMCParams]):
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

    def compute(self, t: float, terms: TaskTerms, ref: ReferenceSample, state: np.ndarray,
                want_signals: bool = False) -> ControlOutput:
        """The quoted IDCSMC law and the estimate's derivative."""
        tau, d_hat_dot, s = idcsmc_law(
            terms.x, terms.x_dot, terms.J, terms.J_dot_v, terms.task_inertia, terms.force_map,
            terms.Cv, terms.g, ref.row, state, self.Kp, self.Kd, self.Ks, self.params.k1,
            self.inv_eps, self.posture_for_kernel(terms))
        signals = {"d_hat": state.copy(), "sliding_surface": s} if want_signals else None
        return ControlOutput(tau, d_hat_dot, signals)

    compiled_law = "idcsmc"

    def compiled_parameters(self) -> dict[str, np.ndarray]:
        """The law's constants for the compiled loop (src/engine/controllers/idcsmc.hpp)."""
        return {"Kp": self.Kp, "Kd": self.Kd, "Ks": self.Ks, "k1": self.params.k1,
                "inv_eps": self.inv_eps}


@njit(cache=True)
def idcsmc_law(x, x_dot, J, J_dot_v, Lam, force_map, Cv, g, ref, d_hat, Kp, Kd, Ks, k1,
               inv_eps, posture):
    """τ = Jᵀ Λ (ÿ_d - J̇q̇ + K_s s) + C0 q̇ + G0 - d̂ (+ Nᵀ τ0) and d̂̇ = -k1 Jᵀ Λ tanh(s/ε)."""
    s = Kd * (ref[YD_DOT] - x_dot) + Kp * (ref[YD] - x)
    # Jᵀ Λ is M0 J⁻¹ when J is square
    tau = joint_torque(J, force_map, mv(Lam, ref[YD_DDOT] - J_dot_v + Ks * s), posture) + Cv \
        + g - d_hat
    return tau, -k1 * mtv(J, mv(Lam, np.tanh(s * inv_eps))), s
