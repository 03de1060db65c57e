"""The proposed controller: UDE-based backstepping with NSDF output constraints and an
auxiliary system for input saturation (Wu, Wan, Xu, Fang, Robotica 2022, eqs. 7-43).

Step 1 (eqs. 7-22).  ζ and ζ_d are the NSDF of y and y_d (:mod:`udetask.nsdf`);
e1 = ζ - ζ_d, v1 = e1 - η1, and the virtual control is

    α1 = μ1⁻¹ (-c1 e1 + μ_d1 ẏ_d - μ2 + μ_d2)                                   eq. (20)
    η̇1 = -c1 η1 + μ1 η2                                                         eq. (21)

α̇1 is its exact time derivative along ẏ = x2 (the paper leaves it implicit).

Step 2 (eqs. 23-37).  e2 = x2 - α1, v2 = e2 - η2 and

    J^{+T} τ = C_x x2 + G_x + M_x (α̇1 - μ1ᵀ e1 - c2 e2) - M_x⁻¹ v2 / (2 r1²) - D̂    eq. (34)

with the UDE D̂ = G_f * (M_x ẋ2 + C_x x2 + G_x - F), G_f = 1/(T s + 1) (eq. 30), realised
without acceleration through the task momentum p = M_x x2:

    D̂ = (p - ξ) / T,   ξ̇ = Ṁ_x x2 - C_x x2 - G_x + F + D̂,   ξ(0) = p(0),

so that dD̂/dt = (D_x - D̂)/T exactly (``docs/reconstruction.md`` derives it).  For n > m joints
M_x, C_x x2, G_x are the operational-space terms of :mod:`udetask.robot`, τ = Jᵀ F + Nᵀ τ0.

UDE input (``ude_input``).  ``applied`` (default) feeds the UDE F = J^{+T} U(τ), the applied
torque, as eq. (25) writes; then η2 is driven by M_x⁻¹ J^{+T} Δu alone and eq. (37) holds.
``commanded`` is the literal eq. (34)/(36): F = J^{+T} τ and
η̇2 = -c2 η2 - μ1ᵀ η1 + M_x⁻¹ J^{+T} Δu - M_x⁻¹ G_f * (J^{+T} Δu) (eq. 36), with one more
filter state for G_f * (J^{+T} Δu).  Solving eq. (34) for τ hides the integrator
(1 - G_f)⁻¹ = 1 + 1/(T s) of eq. (35): under saturation it winds up (a documented defect).

μ2 sign (``mu2_sign``).  ``consistent`` (default) uses ∂ζ/∂t, which makes eq. (10) true;
``paper`` uses the sign printed in eqs. (13) and (15).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from udetask.controllers.base import Block, CompiledController, ControllerParams, Gain
from udetask.controllers.registry import register
from udetask.engine import typed


class UDEParams(ControllerParams):
    """Design constants of the proposed controller; defaults are Table II."""

    c1: Gain = Field(40.0, description="backstepping gain of step 1, eq. (20)")
    c2: Gain = Field(100.0, description="backstepping gain of step 2, eq. (34)")
    r1: float = Field(1.0, gt=0, description="robust term constant of eq. (34)")
    K: float = Field(0.01, gt=0, description="NSDF constant of eq. (7)")
    T: Gain = Field(0.014, description="UDE filter time constants T_i of eq. (30), s")
    ude_input: Literal["applied", "commanded"] = Field(
        "applied", description="torque fed to the UDE: applied U(τ) (eq. 25) or commanded τ "
        "(literal eq. 34, winds up under saturation)")
    mu2_sign: Literal["consistent", "paper"] = Field(
        "consistent", description="sign of μ2, μ_d2: ∂ζ/∂t (consistent) or as printed (paper)")


def _filter_width(ctrl: UDEController) -> int:
    return ctrl.m if ctrl.params.ude_input == "commanded" else 0


@register
class UDEController(CompiledController[UDEParams]):
    """UDE + NSDF + auxiliary-system backstepping controller (the paper's proposal)."""

    name = "ude"
    label = "Proposed (UDE)"
    color = "tab:red"
    Params = UDEParams
    needs_feasible_output = True
    state_blocks = (
        Block("eta1", doc="η1, auxiliary state of step 1, eq. (21)"),
        Block("eta2", doc="η2, auxiliary state of step 2, eq. (36)"),
        Block("xi", doc="ξ, the UDE filter state: D̂ = (Λẋ - ξ)/T"),
        Block("deficit_filter", _filter_width,
              doc="G_f * (J^{+T}Δu) of eq. (36), literal variant only"),
    )
    signal_blocks = (
        Block("D_hat", doc="UDE estimate D̂_x of the lumped disturbance, eq. (30)"),
        Block("eta1"), Block("eta2"),
        Block("alpha1", doc="virtual control, eq. (20)"),
        Block("alpha1_dot"),
        Block("zeta", doc="NSDF ζ of the output, eq. (7)"),
        Block("e1", doc="ζ - ζ_d"),
        Block("task_force", doc="J^{+T}τ of eq. (34)"),
    )

    def __init__(self, setup, params: UDEParams | None = None) -> None:
        super().__init__(setup, params)
        p = self.params
        self.c1, self.c2, self.T = self.per_axis("c1", "c2", "T")
        self.inv_T = 1.0 / self.T
        self.robust = 1.0 / (2.0 * p.r1 * p.r1)
        self.sign = 1.0 if p.mu2_sign == "consistent" else -1.0
        self.literal = p.ude_input == "commanded"

    compiled_law = "ude"

    def compiled_parameters(self) -> Any:
        """The law's constants as the engine's ``UDEParams`` (src/engine/controllers/ude.hpp:
        τ from eq. (34), ż from eqs. (21), (36) and the UDE filter; z(0): η1 = η2 = 0 and
        ξ = Λẋ(0), so D̂(0) = 0)."""
        return typed("UDEParams", c1=self.c1, c2=self.c2, inv_T=self.inv_T, K=self.params.K,
                     robust=self.robust, sign=self.sign, literal=self.literal)
