"""Baseline (a): adaptive RBF-NN backstepping controller of ref. [41] (Wu, Huang, Wang, Wang,
Asian J. Control 2021), as compared in section 4 of the paper.

**Re-implemented from the quoted law and Table II's parameters, not from ref. [41]'s full
text** (which could not be obtained); every reconstructed piece is a named option.  The paper
quotes only

    τ_x = -M̄_x (K2 z2 + L⁻¹ Ŵᵀ φ(Z) + D̂ - α̇ + θ1 + P2 θ2 + z2 ‖θ2‖² ‖M̄_x⁻¹‖⁴ λ1 Δ̂_τ + φ_b)

Reconstruction (``docs/reconstruction.md`` gives the reasons):

* model ẋ2 = M̄_x⁻¹ τ_x + f(Z) with a constant nominal task inertia M̄_x; τ = Jᵀ τ_x
  (plus the null-space posture term for n > m);
* auxiliary system θ̇1 = -P1 θ1 + θ2, θ̇2 = -P2 θ2 - θ1 + M̄_x⁻¹ Δτ_x, θ(0) = 0, with
  Δτ_x = J^{+T}(U(τ) - τ) the task-space saturation deficit;
* errors z1 = x1 - x_d - θ1, z2 = x2 - α - θ2;
* asymmetric time-varying barrier Lyapunov function on z1, bounds k_a = F_i1 + x_di (below)
  and k_b = F_i2 - x_di (above), k = k_b for z1 >= 0 else k_a; virtual control
  α = ẋ_d - P1 θ1 - (K1 + K̄(t)) z1 with K̄ = diag(√((k̇/k)² + β)); α̇ exact;
  φ_b = z1 / (k² - z1²) the BLF cross term;
* RBF network on Z = [x1; x2], each input scaled by ``nn_position_range`` or
  ``nn_velocity_range``, Gaussian nodes φ_j = exp(-‖Z̃ - c_j‖² / b²) on a grid of
  ``nn_nodes_per_input`` points in [-1, 1] per input (width b = ``nn_width``): 81 nodes for
  the paper's planar task, 64 for a 3-D task by default;
* adaptation, σ-modified: Ŵ̇ = Γ1 (φ z2ᵀ L⁻¹ - δ1 Ŵ), D̂̇ = Γ2 (z2 - δ2 D̂),
  Δ̂̇_τ = λ_τ (λ1 ‖z2‖² ‖θ2‖² ‖M̄_x⁻¹‖⁴ - λ2 Δ̂_τ); all adaptive states start at zero.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from pydantic import Field

from udetask.controllers.base import Block, CompiledController, ControllerParams, Gain
from udetask.controllers.registry import register
from udetask.engine import typed


class AdaptiveNNParams(ControllerParams):
    """Table II's adaptive NN parameters (gains as one number or one per task axis)."""

    K1: Gain = Field(30.0, description="virtual-control gain")
    K2: Gain = Field(110.0, description="second-step gain")
    Gamma1: float = Field(80.0, gt=0, description="NN weight adaptation rate Γ1")
    Gamma2: float = Field(80.0, gt=0, description="D̂ adaptation rate Γ2")
    delta1: float = Field(0.001, ge=0, description="σ-modification of Ŵ")
    delta2: float = Field(0.001, ge=0, description="σ-modification of D̂")
    P1: Gain = Field(3.0, description="auxiliary system gain P1")
    P2: Gain = Field(5.0, description="auxiliary system gain P2")
    lambda_tau: float = Field(1.0, gt=0, description="Δ̂_τ adaptation rate")
    lambda1: float = Field(1.0, ge=0, description="weight of the saturation-robust term")
    lambda2: float = Field(1.0, ge=0, description="σ-modification of Δ̂_τ")
    beta: float = Field(0.1, gt=0, description="K̄ = sqrt((k̇/k)² + β)")
    L: Gain = Field(6.0, description="NN output scaling L (diagonal)")
    Mx_bar: Gain = Field(4.0, description="constant nominal task inertia M̄_x (diagonal)")
    nn_nodes_per_input: int | None = Field(
        None, ge=1, le=7, description="grid points per NN input (reconstruction; nodes = this "
        "** (2 m)); default 3 for m <= 2 task axes, 2 for m = 3 (64 nodes)")
    nn_position_range: float = Field(0.25, gt=0, description="position scale of the NN input, m")
    nn_velocity_range: float = Field(1.0, gt=0, description="velocity scale of the NN input, m/s")
    nn_width: float = Field(1.0, gt=0, description="Gaussian width b on the scaled inputs")


def _weights(ctrl: AdaptiveNNController) -> int:
    return ctrl.nodes * ctrl.m


@register
class AdaptiveNNController(CompiledController[AdaptiveNNParams]):
    """Adaptive RBF-NN backstepping with BLF and auxiliary system (reconstruction of [41])."""

    name = "adaptive_nn"
    label = "Adaptive NN [41]"
    color = "tab:blue"
    Params = AdaptiveNNParams
    # the BLF bounds z1 = x1 - x_d - θ1, not the output itself: the law stays defined (and
    # the run may go on) after the output leaves its box, but not once |z1| reaches k
    needs_feasible_output = False
    state_blocks = (
        Block("theta1", doc="θ1, auxiliary saturation state"),
        Block("theta2", doc="θ2, auxiliary saturation state"),
        Block("D_hat_nn", doc="D̂, adaptive disturbance bound"),
        Block("W", _weights, doc="Ŵ, RBF weights (nodes x m, row-major)"),
        Block("Delta_hat", 1, doc="Δ̂_τ"),
    )
    signal_blocks = (
        Block("theta1"), Block("theta2"),
        Block("nn_output", doc="L⁻¹ Ŵᵀ φ(Z)"),
        Block("D_hat_nn"),
        Block("task_force", doc="τ_x"),
        Block("weight_norm", 1, doc="‖Ŵ‖ (Frobenius)"),
    )

    def __init__(self, setup, params: AdaptiveNNParams | None = None) -> None:
        super().__init__(setup, params)
        p = self.params
        m = self.m
        self.K1, self.K2, self.P1, self.P2, L, self.Mx_bar = self.per_axis(
            "K1", "K2", "P1", "P2", "L", "Mx_bar")
        self.L_inv = 1.0 / L
        self.Mx_bar_inv = 1.0 / self.Mx_bar
        self.inv_norm4 = float(np.max(self.Mx_bar_inv)) ** 4      # ‖M̄_x⁻¹‖⁴, 2-norm
        per_input = p.nn_nodes_per_input or (3 if m <= 2 else 2)
        grid = np.linspace(-1.0, 1.0, per_input) if per_input > 1 else np.zeros(1)
        self.centers = np.array(list(itertools.product(grid, repeat=2 * m)))
        self.nodes = self.centers.shape[0]
        self.input_scale = np.concatenate([np.full(m, 1.0 / p.nn_position_range),
                                           np.full(m, 1.0 / p.nn_velocity_range)])
        self.inv_width2 = 1.0 / p.nn_width**2

    @staticmethod
    def barrier_reason(axis: int, z1: float, t: float) -> str:
        """Why the run stops when |z1| reaches its BLF bound (both loops say this)."""
        return f"adaptive_nn: BLF error z1_{axis + 1} = {z1:.4g} reached its bound at t={t:.4g}"

    compiled_law = "adaptive_nn"

    def compiled_parameters(self) -> Any:
        """The law's constants as the engine's ``AdaptiveNNParams``
        (src/engine/controllers/adaptive_nn.hpp: τ_x of the quoted law and the adaptation and
        auxiliary dynamics)."""
        p = self.params
        return typed("AdaptiveNNParams", K1=self.K1, K2=self.K2, P1=self.P1, P2=self.P2,
                     L_inv=self.L_inv, Mx_bar=self.Mx_bar, Mx_bar_inv=self.Mx_bar_inv,
                     input_scale=self.input_scale, centers=np.asarray(self.centers, float),
                     inv_width2=self.inv_width2, inv_norm4=self.inv_norm4, Gamma1=p.Gamma1,
                     Gamma2=p.Gamma2, delta1=p.delta1, delta2=p.delta2,
                     lambda_tau=p.lambda_tau, lambda1=p.lambda1, lambda2=p.lambda2,
                     beta=p.beta)
