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

import numpy as np
from pydantic import Field

from udetask.controllers.base import (
    BarrierBroken,
    Block,
    Controller,
    ControllerParams,
    ControlOutput,
    Gain,
)
from udetask.controllers.registry import register
from udetask.jit import njit
from udetask.linalg import mtv, mv
from udetask.references import (
    LOWER,
    LOWER_DDOT,
    LOWER_DOT,
    UPPER,
    UPPER_DDOT,
    UPPER_DOT,
    YD,
    YD_DDOT,
    YD_DOT,
    ReferenceSample,
)
from udetask.robot.task_space import TaskTerms, joint_torque
from udetask.saturation import saturate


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
class AdaptiveNNController(Controller[AdaptiveNNParams]):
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

    def compute(self, t: float, terms: TaskTerms, ref: ReferenceSample, state: np.ndarray,
                want_signals: bool = False) -> ControlOutput:
        """τ_x of the quoted law and the adaptation and auxiliary dynamics."""
        p = self.params
        tau, zdot, sig, broken = adaptive_nn_law(
            terms.x, terms.x_dot, terms.J, terms.force_map, ref.row, state,
            self.state_layout.offsets, self.signal_layout.offsets, self.signal_layout.size,
            self.centers, self.input_scale, self.inv_width2, self.K1, self.K2, self.P1, self.P2,
            self.L_inv, self.Mx_bar, self.Mx_bar_inv, self.inv_norm4, p.Gamma1, p.Gamma2,
            p.delta1, p.delta2, p.lambda_tau, p.lambda1, p.lambda2, p.beta,
            self.setup.torque_limit, self.posture_for_kernel(terms))
        if broken >= 0:
            z1 = terms.x - ref.yd - state[self.state_layout.slice("theta1")]
            raise BarrierBroken(self.barrier_reason(broken, z1[broken], t))
        return ControlOutput(tau, zdot, self.signal_layout.split(sig) if want_signals else None)

    @staticmethod
    def barrier_reason(axis: int, z1: float, t: float) -> str:
        """Why the run stops when |z1| reaches its BLF bound (both loops say this)."""
        return f"adaptive_nn: BLF error z1_{axis + 1} = {z1:.4g} reached its bound at t={t:.4g}"

    compiled_law = "adaptive_nn"

    def compiled_parameters(self) -> dict[str, np.ndarray]:
        """The law's constants for the compiled loop (src/engine/controllers/adaptive_nn.hpp)."""
        p = self.params
        return {"K1": self.K1, "K2": self.K2, "P1": self.P1, "P2": self.P2, "L_inv": self.L_inv,
                "Mx_bar": self.Mx_bar, "Mx_bar_inv": self.Mx_bar_inv,
                "input_scale": self.input_scale, "centers": self.centers.ravel(),
                "nodes": self.nodes, "inv_width2": self.inv_width2,
                "inv_norm4": self.inv_norm4, "Gamma1": p.Gamma1, "Gamma2": p.Gamma2,
                "delta1": p.delta1, "delta2": p.delta2, "lambda_tau": p.lambda_tau,
                "lambda1": p.lambda1, "lambda2": p.lambda2, "beta": p.beta}


@njit(cache=True)
def adaptive_nn_law(x1, x2, J, force_map, ref, state, so, go, n_signals, centers, input_scale,
                    inv_width2, K1, K2, P1, P2, L_inv, Mx_bar, Mx_bar_inv, inv_norm4, Gamma1,
                    Gamma2, delta1, delta2, lambda_tau, lambda1, lambda2, beta, limit, posture):
    """The reconstructed adaptive NN law: τ, ż, the flat signal vector and the index of a
    broken barrier (-1 when |z1| < k on every axis).

    ``so`` and ``go`` are the starts of the state blocks (θ1, θ2, D̂, Ŵ, Δ̂_τ) and the signal
    blocks (θ1, θ2, NN output, D̂, τ_x, ‖Ŵ‖) of :class:`AdaptiveNNController`.
    """
    m = x1.shape[0]
    N = centers.shape[0]
    th1 = state[so[0]: so[0] + m]
    th2 = state[so[1]: so[1] + m]
    D_hat = state[so[2]: so[2] + m]
    W = state[so[3]: so[3] + N * m].reshape(N, m)
    Delta_hat = state[so[4]]
    yd, yd_dot, yd_ddot = ref[YD], ref[YD_DOT], ref[YD_DDOT]
    zdot = np.zeros_like(state)
    sig = np.zeros(n_signals)

    z1 = x1 - yd - th1
    k = np.empty(m)
    k_dot = np.empty(m)
    k_ddot = np.empty(m)
    for i in range(m):
        if z1[i] >= 0:          # above: k_b = F_i2 - x_di
            k[i], k_dot[i], k_ddot[i] = ref[UPPER, i] - yd[i], ref[UPPER_DOT, i] - yd_dot[i], \
                ref[UPPER_DDOT, i] - yd_ddot[i]
        else:                   # below: k_a = F_i1 + x_di
            k[i], k_dot[i], k_ddot[i] = ref[LOWER, i] + yd[i], ref[LOWER_DOT, i] + yd_dot[i], \
                ref[LOWER_DDOT, i] + yd_ddot[i]
        if abs(z1[i]) >= k[i]:
            return np.zeros(J.shape[1]), zdot, sig, i
    r = k_dot / k
    K_bar = np.sqrt(r * r + beta)
    gain = K1 + K_bar
    th1_dot = -P1 * th1 + th2
    z1_dot = x2 - yd_dot - th1_dot
    r_dot = (k_ddot * k - k_dot * k_dot) / (k * k)
    K_bar_dot = r * r_dot / K_bar
    alpha = yd_dot - P1 * th1 - gain * z1
    alpha_dot = yd_ddot - P1 * th1_dot - K_bar_dot * z1 - gain * z1_dot
    z2 = x2 - alpha - th2

    Z = np.concatenate((x1, x2)) * input_scale
    phi = np.empty(N)
    for j in range(N):
        d2 = 0.0
        for c in range(2 * m):
            d = Z[c] - centers[j, c]
            d2 += d * d
        phi[j] = np.exp(-d2 * inv_width2)
    nn = L_inv * mtv(W, phi)
    phi_b = z1 / (k * k - z1 * z1)                          # BLF cross term
    th2_sq = np.sum(th2 * th2)
    robust = z2 * th2_sq * inv_norm4 * lambda1 * Delta_hat
    force = -Mx_bar * (K2 * z2 + nn + D_hat - alpha_dot + th1 + P2 * th2 + robust + phi_b)
    tau = joint_torque(J, force_map, force, posture)
    applied = saturate(tau, limit)
    deficit = mv(force_map, applied - tau)                   # Δτ_x

    zdot[so[0]: so[0] + m] = th1_dot
    zdot[so[1]: so[1] + m] = -P2 * th2 - th1 + Mx_bar_inv * deficit
    zdot[so[2]: so[2] + m] = Gamma2 * (z2 - delta2 * D_hat)
    Lz2 = L_inv * z2
    for j in range(N):
        for c in range(m):
            zdot[so[3] + j * m + c] = Gamma1 * (phi[j] * Lz2[c] - delta1 * W[j, c])
    zdot[so[4]] = lambda_tau * (lambda1 * np.sum(z2 * z2) * th2_sq * inv_norm4
                                - lambda2 * Delta_hat)
    sig[go[0]: go[0] + m] = th1
    sig[go[1]: go[1] + m] = th2
    sig[go[2]: go[2] + m] = nn
    sig[go[3]: go[3] + m] = D_hat
    sig[go[4]: go[4] + m] = force
    sig[go[5]] = np.sqrt(np.sum(W * W))
    return tau, zdot, sig, -1
