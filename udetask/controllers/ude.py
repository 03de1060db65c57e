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

from typing import Literal

import numpy as np
from pydantic import Field

from udetask.controllers.base import Block, Controller, ControllerParams, ControlOutput, Gain
from udetask.controllers.nsdf import nsdf_scalar
from udetask.controllers.registry import register
from udetask.jit import njit
from udetask.linalg import mv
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
class UDEController(Controller[UDEParams]):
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

    def initial_state(self, terms: TaskTerms, ref: ReferenceSample) -> np.ndarray:
        """η1 = η2 = 0 (section 4.1) and ξ = p(0), so D̂(0) = 0."""
        z = np.zeros(self.state_size())
        z[self.state_layout.slice("xi")] = terms.task_momentum
        return z

    def compute(self, t: float, terms: TaskTerms, ref: ReferenceSample, state: np.ndarray,
                want_signals: bool = False) -> ControlOutput:
        """τ from eq. (34) and ż from eqs. (21), (36) and the UDE filter."""
        tau, zdot, sig = ude_law(
            terms.x, terms.x_dot, terms.task_inertia, terms.task_inertia_inv, terms.force_map,
            terms.J, terms.task_coriolis, terms.task_gravity, terms.lamdot_xdot, ref.row, state,
            self.state_layout.offsets, self.signal_layout.offsets, self.signal_layout.size,
            self.c1, self.c2, self.params.K, self.inv_T, self.robust, self.sign, self.literal,
            self.setup.torque_limit, self.posture_for_kernel(terms))
        return ControlOutput(tau, zdot, self.signal_layout.split(sig) if want_signals else None)

    compiled_law = "ude"

    def compiled_parameters(self) -> dict[str, np.ndarray]:
        """The law's constants for the compiled loop (src/engine/controllers/ude.hpp)."""
        return {"c1": self.c1, "c2": self.c2, "inv_T": self.inv_T, "K": self.params.K,
                "robust": self.robust, "sign": self.sign, "literal": float(self.literal)}


@njit(cache=True)
def ude_law(x, x2, Lam, Lam_inv, force_map, J, mu, g_x, lamdot_xdot, ref, state, so, go,
            n_signals, c1, c2, K, inv_T, robust, s, literal, limit, posture):
    """The proposed law for one state: returns τ, ż and the flat signal vector.

    ``so`` and ``go`` are the starts of the state blocks (η1, η2, ξ, deficit filter) and the
    signal blocks (D̂, η1, η2, α1, α̇1, ζ, e1, task force) of :class:`UDEController`.  ``s``
    is +1 for the consistent μ2 sign, -1 for the printed one; ``literal`` selects the
    commanded-torque UDE.
    """
    m = x.shape[0]
    eta1 = state[so[0]: so[0] + m]
    eta2 = state[so[1]: so[1] + m]
    xi = state[so[2]: so[2] + m]
    sig = np.empty(n_signals)
    zeta = np.empty(m)
    e1 = np.empty(m)
    mu1 = np.empty(m)
    alpha1 = np.empty(m)
    alpha1_dot = np.empty(m)
    for i in range(m):  # Step 1 is diagonal: one axis at a time, eqs. (7)-(20)
        yd, yd_dot, yd_ddot = ref[YD, i], ref[YD_DOT, i], ref[YD_DDOT, i]
        lo, lo_d, lo_dd = ref[LOWER, i], ref[LOWER_DOT, i], ref[LOWER_DDOT, i]
        up, up_d, up_dd = ref[UPPER, i], ref[UPPER_DOT, i], ref[UPPER_DDOT, i]
        z, z_y, z_t, z_yy, z_yt, z_tt = nsdf_scalar(K, x[i], lo, lo_d, lo_dd, up, up_d, up_dd)
        zd, zd_y, zd_t, zd_yy, zd_yt, zd_tt = nsdf_scalar(K, yd, lo, lo_d, lo_dd, up, up_d,
                                                          up_dd)
        mu1_i, mu2 = z_y, s * z_t                            # eqs. (12), (13)
        mud1, mud2 = zd_y, s * zd_t                          # eqs. (14), (15)
        e1_i = z - zd
        N = -c1[i] * e1_i + mud1 * yd_dot - mu2 + mud2
        a1 = N / mu1_i                                       # eq. (20)
        # α̇1: exact derivative of eq. (20) along ẏ = x2
        e1_dot = z_y * x2[i] + z_t - zd_y * yd_dot - zd_t
        mu1_dot = z_yy * x2[i] + z_yt
        mu2_dot = s * (z_yt * x2[i] + z_tt)
        mud1_dot = zd_yy * yd_dot + zd_yt
        mud2_dot = s * (zd_yt * yd_dot + zd_tt)
        N_dot = -c1[i] * e1_dot + mud1_dot * yd_dot + mud1 * yd_ddot - mu2_dot + mud2_dot
        zeta[i], e1[i], mu1[i], alpha1[i] = z, e1_i, mu1_i, a1
        alpha1_dot[i] = (N_dot - a1 * mu1_dot) / mu1_i

    # Step 2: UDE and control law, eqs. (25), (34)
    e2 = x2 - alpha1
    v2 = e2 - eta2
    p = mv(Lam, x2)
    D_hat = (p - xi) * inv_T
    force = (mu + g_x + mv(Lam, alpha1_dot - mu1 * e1 - c2 * e2)
             - robust * mv(Lam_inv, v2) - D_hat)                             # eq. (34)
    tau = joint_torque(J, force_map, force, posture)
    tau_applied = saturate(tau, limit)
    deficit = mv(force_map, tau_applied - tau)                               # J^{+T} Δu

    # Step 3: auxiliary system, eqs. (21), (36), and the UDE filter state
    zdot = np.empty_like(state)
    zdot[so[0]: so[0] + m] = -c1 * eta1 + mu1 * eta2                        # eq. (21)
    eta2_dot = -c2 * eta2 - mu1 * eta1 + mv(Lam_inv, deficit)
    known = lamdot_xdot - mu - g_x                                          # Ṁ_x x2 - C_x x2 - G_x
    if literal:
        filtered_deficit = state[so[3]: so[3] + m]
        eta2_dot -= mv(Lam_inv, filtered_deficit)                              # eq. (36)
        zdot[so[3]: so[3] + m] = (deficit - filtered_deficit) * inv_T
        zdot[so[2]: so[2] + m] = known + mv(force_map, tau) + D_hat
    else:
        zdot[so[2]: so[2] + m] = known + mv(force_map, tau_applied) + D_hat
    zdot[so[1]: so[1] + m] = eta2_dot
    sig[go[0]: go[0] + m] = D_hat
    sig[go[1]: go[1] + m] = eta1
    sig[go[2]: go[2] + m] = eta2
    sig[go[3]: go[3] + m] = alpha1
    sig[go[4]: go[4] + m] = alpha1_dot
    sig[go[5]: go[5] + m] = zeta
    sig[go[6]: go[6] + m] = e1
    sig[go[7]: go[7] + m] = force
    return tau, zdot, sig
