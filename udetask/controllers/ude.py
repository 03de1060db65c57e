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

so that dD̂/dt = (D_x - D̂)/T exactly (``../shared/design/paper-notes.md``).  For n > m joints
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
from numba import njit
from pydantic import Field

from udetask.controllers.base import (
    Controller,
    ControllerParams,
    ControlOutput,
    ControlSetup,
    Gain,
    register,
)
from udetask.kernels import joint_torque, mv, saturate
from udetask.nsdf import nsdf_scalar
from udetask.references import ReferenceSample
from udetask.robot import TaskTerms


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


@register
class UDEController(Controller):
    """UDE + NSDF + auxiliary-system backstepping controller (the paper's proposal)."""

    name = "ude"
    Params = UDEParams
    needs_feasible_output = True

    def __init__(self, setup: ControlSetup, params: UDEParams | None = None) -> None:
        super().__init__(setup, params)
        p: UDEParams = self.params  # type: ignore[assignment]
        self.c1, self.c2, self.T = self.positive_gains("c1", "c2", "T")
        self.inv_T = 1.0 / self.T
        self.K = p.K
        self.robust = 1.0 / (2.0 * p.r1 * p.r1)
        self.sign = 1.0 if p.mu2_sign == "consistent" else -1.0
        self.literal = p.ude_input == "commanded"

    def state_size(self) -> int:
        """η1, η2, ξ (and the G_f * J^{+T}Δu filter in the literal variant), m each."""
        return (4 if self.literal else 3) * self.m

    def initial_state(self, terms: TaskTerms, ref: ReferenceSample) -> np.ndarray:
        """η1 = η2 = 0 (section 4.1) and ξ = p(0), so D̂(0) = 0."""
        z = np.zeros(self.state_size())
        z[2 * self.m: 3 * self.m] = terms.task_momentum
        return z

    def signal_names(self) -> dict[str, int]:
        """Logged internals."""
        m = self.m
        return {"D_hat": m, "eta1": m, "eta2": m, "alpha1": m, "alpha1_dot": m, "zeta": m,
                "e1": m, "task_force": m}

    def compute(self, t: float, terms: TaskTerms, ref: ReferenceSample, state: np.ndarray,
                want_signals: bool = False) -> ControlOutput:
        """τ from eq. (34) and ż from eqs. (21), (36) and the UDE filter."""
        tau, zdot, sig = ude_law(
            terms.x, terms.x_dot, terms.task_inertia, terms.task_inertia_inv, terms.force_map,
            terms.J, terms.task_coriolis, terms.task_gravity, terms.lamdot_xdot, ref.row, state,
            self.c1, self.c2, self.K, self.inv_T, self.robust, self.sign, self.literal,
            self.setup.torque_limit, self.posture_for_kernel(terms))
        signals = None
        if want_signals:
            signals = dict(zip(_SIGNALS, sig.copy()))
        return ControlOutput(tau, zdot, signals)


_SIGNALS = ("D_hat", "eta1", "eta2", "alpha1", "alpha1_dot", "zeta", "e1", "task_force")
@njit(cache=True)
def ude_law(x, x2, Lam, Lam_inv, force_map, J, mu, g_x, lamdot_xdot, ref, state,
            c1, c2, K, inv_T, robust, s, literal, limit, posture):
    """The proposed law for one state: returns τ, ż and the signals (rows of _SIGNALS).

    ``ref`` rows: y_d, ẏ_d, ÿ_d, F_i1, Ḟ_i1, F̈_i1, F_i2, Ḟ_i2, F̈_i2.  ``s`` is +1 for the
    consistent μ2 sign, -1 for the printed one; ``literal`` selects the commanded-torque UDE.
    """
    m = x.shape[0]
    eta1 = state[:m]
    eta2 = state[m: 2 * m]
    xi = state[2 * m: 3 * m]
    sig = np.empty((8, m))
    zeta, e1, mu1, alpha1, alpha1_dot = sig[5], sig[6], np.empty(m), sig[3], sig[4]
    for i in range(m):  # Step 1 is diagonal: one axis at a time, eqs. (7)-(20)
        yd, yd_dot, yd_ddot = ref[0, i], ref[1, i], ref[2, i]
        lo, lo_d, lo_dd, up, up_d, up_dd = ref[3, i], ref[4, i], ref[5, i], ref[6, i], \
            ref[7, i], ref[8, i]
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
    zdot[:m] = -c1 * eta1 + mu1 * eta2                                      # eq. (21)
    eta2_dot = -c2 * eta2 - mu1 * eta1 + mv(Lam_inv, deficit)
    known = lamdot_xdot - mu - g_x                                          # Ṁ_x x2 - C_x x2 - G_x
    if literal:
        filtered_deficit = state[3 * m:]
        eta2_dot -= mv(Lam_inv, filtered_deficit)                              # eq. (36)
        zdot[3 * m:] = (deficit - filtered_deficit) * inv_T
        zdot[2 * m: 3 * m] = known + mv(force_map, tau) + D_hat
    else:
        zdot[2 * m: 3 * m] = known + mv(force_map, tau_applied) + D_hat
    zdot[m: 2 * m] = eta2_dot
    sig[0] = D_hat
    sig[1] = eta1
    sig[2] = eta2
    sig[7] = force
    return tau, zdot, sig
