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
from pydantic import Field

from udetask.controllers.base import (
    ControlOutput,
    Controller,
    ControllerParams,
    ControlSetup,
    per_axis,
    register,
    saturate,
)
from udetask.nsdf import nsdf
from udetask.references import ReferenceSample
from udetask.robot import TaskTerms

GainT = float | list[float]


class UDEParams(ControllerParams):
    """Design constants of the proposed controller; defaults are Table II."""

    c1: GainT = Field(40.0, description="backstepping gain of step 1, eq. (20)")
    c2: GainT = Field(100.0, description="backstepping gain of step 2, eq. (34)")
    r1: float = Field(1.0, gt=0, description="robust term constant of eq. (34)")
    K: float = Field(0.01, gt=0, description="NSDF constant of eq. (7)")
    T: GainT = Field(0.014, description="UDE filter time constants T_i of eq. (30), s")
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
        m = self.m
        self.c1 = per_axis(p.c1, m, "controller.c1")
        self.c2 = per_axis(p.c2, m, "controller.c2")
        self.T = per_axis(p.T, m, "controller.T")
        for field, arr in (("c1", self.c1), ("c2", self.c2), ("T", self.T)):
            if np.any(arr <= 0):
                from udetask.errors import ControllerError

                raise ControllerError(f"controller.{field}", "must be positive")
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
        m = self.m
        eta1 = state[:m]
        eta2 = state[m: 2 * m]
        xi = state[2 * m: 3 * m]
        y, x2 = terms.x, terms.x_dot
        yd, yd_dot = ref.yd, ref.yd_dot
        c1, c2, s = self.c1, self.c2, self.sign

        # Step 1: NSDF, eqs. (7)-(17)
        ns = nsdf(self.K, y, ref.lower, ref.lower_dot, ref.lower_ddot,
                  ref.upper, ref.upper_dot, ref.upper_ddot)
        nd = nsdf(self.K, yd, ref.lower, ref.lower_dot, ref.lower_ddot,
                  ref.upper, ref.upper_dot, ref.upper_ddot)
        mu1, mu2 = ns.zeta_y, s * ns.zeta_t                # eqs. (12), (13)
        mud1, mud2 = nd.zeta_y, s * nd.zeta_t              # eqs. (14), (15)
        e1 = ns.zeta - nd.zeta
        N = -c1 * e1 + mud1 * yd_dot - mu2 + mud2
        alpha1 = N / mu1                                   # eq. (20)
        # α̇1: exact derivative of eq. (20) along ẏ = x2
        e1_dot = ns.zeta_y * x2 + ns.zeta_t - nd.zeta_y * yd_dot - nd.zeta_t
        mu1_dot = ns.zeta_yy * x2 + ns.zeta_yt
        mu2_dot = s * (ns.zeta_yt * x2 + ns.zeta_tt)
        mud1_dot = nd.zeta_yy * yd_dot + nd.zeta_yt
        mud2_dot = s * (nd.zeta_yt * yd_dot + nd.zeta_tt)
        N_dot = -c1 * e1_dot + mud1_dot * yd_dot + mud1 * ref.yd_ddot - mu2_dot + mud2_dot
        alpha1_dot = (N_dot - alpha1 * mu1_dot) / mu1

        # Step 2: UDE and control law, eqs. (25), (34)
        e2 = x2 - alpha1
        v2 = e2 - eta2
        Lam, Lam_inv = terms.task_inertia, terms.task_inertia_inv
        p = Lam @ x2
        D_hat = (p - xi) * self.inv_T
        force = (terms.task_coriolis + terms.task_gravity
                 + Lam @ (alpha1_dot - mu1 * e1 - c2 * e2)
                 - self.robust * (Lam_inv @ v2) - D_hat)                        # eq. (34)
        tau = terms.joint_torque(force, self.posture_torque(terms))
        tau_applied = saturate(tau, self.setup.torque_limit)
        force_applied = terms.force_map @ tau_applied
        deficit = terms.force_map @ (tau_applied - tau)                        # J^{+T} Δu

        # Step 3: auxiliary system, eqs. (21), (36), and the UDE filter state
        zdot = np.empty_like(state)
        zdot[:m] = -c1 * eta1 + mu1 * eta2                                     # eq. (21)
        eta2_dot = -c2 * eta2 - mu1 * eta1 + Lam_inv @ deficit
        known = terms.task_inertia_rate_times_velocity() - terms.task_coriolis - terms.task_gravity
        if self.literal:
            filtered_deficit = state[3 * m:]
            eta2_dot -= Lam_inv @ filtered_deficit                             # eq. (36)
            zdot[3 * m:] = (deficit - filtered_deficit) * self.inv_T
            zdot[2 * m: 3 * m] = known + terms.force_map @ tau + D_hat
        else:
            zdot[2 * m: 3 * m] = known + force_applied + D_hat
        zdot[m: 2 * m] = eta2_dot
        signals = None
        if want_signals:
            signals = {"D_hat": D_hat, "eta1": eta1.copy(), "eta2": eta2.copy(),
                       "alpha1": alpha1, "alpha1_dot": alpha1_dot, "zeta": ns.zeta, "e1": e1, "task_force": force}
        return ControlOutput(tau, zdot, signals)
