"""The built-in control laws in numpy: NSDF, saturation, τ = Jᵀ F + Nᵀ τ0, the proposed UDE
law, the adaptive NN baseline and IDCSMC (the old numba kernels of udetask.controllers), and
:func:`compute`, which runs the law of a controller instance.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from udetask.controllers.base import BarrierBroken, ControlOutput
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
)

#: "no null-space posture term"
NO_POSTURE = np.zeros(0)


def saturate(tau: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """U(τ) of eq. (2)."""
    return np.minimum(np.maximum(tau, -limit), limit)


def joint_torque(J: np.ndarray, force_map: np.ndarray, force: np.ndarray,
                 posture: np.ndarray | None = None) -> np.ndarray:
    """τ = Jᵀ F + Nᵀ τ0, Nᵀ = I - Jᵀ J̄ᵀ (``posture`` None or empty: no posture term)."""
    tau = J.T @ force
    if posture is not None and posture.shape[0] > 0:
        tau = tau + (posture - J.T @ (force_map @ posture))
    return tau


def nsdf_scalar(K: float, y: float, a: float, a_dot: float, a_ddot: float, b: float,
                b_dot: float, b_ddot: float) -> tuple[float, ...]:
    """ζ = K y / ((a + y)(b - y)) and ζ_y (μ1), ζ_t, ζ_yy, ζ_yt, ζ_tt for one axis."""
    u = a + y
    w = b - y
    uw = u * w
    uw2 = uw * uw
    P = a * b + y * y
    Ky = K * y
    zeta = Ky / uw
    zeta_y = K * P / uw2
    f_a = -Ky / (u * uw)
    f_b = -Ky / (w * uw)
    zeta_t = f_a * a_dot + f_b * b_dot
    zeta_yy = 2.0 * K * (y * uw + P * (u - w)) / (uw2 * uw)
    f_ya = K * (b * u - 2.0 * P) / (uw2 * u)
    f_yb = K * (a * w - 2.0 * P) / (uw2 * w)
    zeta_yt = f_ya * a_dot + f_yb * b_dot
    f_aa = 2.0 * Ky / (u * u * uw)
    f_bb = 2.0 * Ky / (w * w * uw)
    f_ab = Ky / uw2
    zeta_tt = (f_aa * a_dot * a_dot + 2.0 * f_ab * a_dot * b_dot + f_bb * b_dot * b_dot
               + f_a * a_ddot + f_b * b_ddot)
    return zeta, zeta_y, zeta_t, zeta_yy, zeta_yt, zeta_tt


def ude_law(x, x2, Lam, Lam_inv, force_map, J, mu, g_x, lamdot_xdot, ref, state, so, go,
            n_signals, c1, c2, K, inv_T, robust, s, literal, limit, posture):
    """The proposed law (eqs. 7-43) for one state: τ, ż and the flat signal vector.

    ``so``/``go``: the starts of the state blocks (η1, η2, ξ, deficit filter) and of the signal
    blocks (D̂, η1, η2, α1, α̇1, ζ, e1, task force); ``s`` the μ2 sign; ``literal`` the
    commanded-torque UDE."""
    m = x.shape[0]
    eta1 = state[so[0]: so[0] + m]
    eta2 = state[so[1]: so[1] + m]
    xi = state[so[2]: so[2] + m]
    sig = np.empty(n_signals)
    zeta, e1, mu1 = np.empty(m), np.empty(m), np.empty(m)
    alpha1, alpha1_dot = np.empty(m), np.empty(m)
    for i in range(m):  # step 1 is diagonal: one axis at a time, eqs. (7)-(20)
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
        e1_dot = z_y * x2[i] + z_t - zd_y * yd_dot - zd_t   # α̇1 along ẏ = x2
        mu1_dot = z_yy * x2[i] + z_yt
        mu2_dot = s * (z_yt * x2[i] + z_tt)
        mud1_dot = zd_yy * yd_dot + zd_yt
        mud2_dot = s * (zd_yt * yd_dot + zd_tt)
        N_dot = -c1[i] * e1_dot + mud1_dot * yd_dot + mud1 * yd_ddot - mu2_dot + mud2_dot
        zeta[i], e1[i], mu1[i], alpha1[i] = z, e1_i, mu1_i, a1
        alpha1_dot[i] = (N_dot - a1 * mu1_dot) / mu1_i

    e2 = x2 - alpha1                                         # step 2, eqs. (25), (34)
    v2 = e2 - eta2
    p = Lam @ x2
    D_hat = (p - xi) * inv_T
    force = (mu + g_x + Lam @ (alpha1_dot - mu1 * e1 - c2 * e2)
             - robust * (Lam_inv @ v2) - D_hat)
    tau = joint_torque(J, force_map, force, posture)
    tau_applied = saturate(tau, limit)
    deficit = force_map @ (tau_applied - tau)                # J^{+T} Δu

    zdot = np.empty_like(state)                              # step 3, eqs. (21), (36)
    zdot[so[0]: so[0] + m] = -c1 * eta1 + mu1 * eta2
    eta2_dot = -c2 * eta2 - mu1 * eta1 + Lam_inv @ deficit
    known = lamdot_xdot - mu - g_x
    if literal:
        filtered_deficit = state[so[3]: so[3] + m]
        eta2_dot = eta2_dot - Lam_inv @ filtered_deficit
        zdot[so[3]: so[3] + m] = (deficit - filtered_deficit) * inv_T
        zdot[so[2]: so[2] + m] = known + force_map @ tau + D_hat
    else:
        zdot[so[2]: so[2] + m] = known + force_map @ tau_applied + D_hat
    zdot[so[1]: so[1] + m] = eta2_dot
    for block, value in enumerate((D_hat, eta1, eta2, alpha1, alpha1_dot, zeta, e1, force)):
        sig[go[block]: go[block] + m] = value
    return tau, zdot, sig


def adaptive_nn_law(x1, x2, J, force_map, ref, state, so, go, n_signals, centers, input_scale,
                    inv_width2, K1, K2, P1, P2, L_inv, Mx_bar, Mx_bar_inv, inv_norm4, Gamma1,
                    Gamma2, delta1, delta2, lambda_tau, lambda1, lambda2, beta, limit, posture):
    """The reconstructed adaptive NN law: τ, ż, the flat signal vector and the index of a
    broken barrier (-1 when |z1| < k on every axis)."""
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
    k, k_dot, k_ddot = np.empty(m), np.empty(m), np.empty(m)
    for i in range(m):
        if z1[i] >= 0:          # above: k_b = F_i2 - x_di
            k[i], k_dot[i], k_ddot[i] = (ref[UPPER, i] - yd[i], ref[UPPER_DOT, i] - yd_dot[i],
                                         ref[UPPER_DDOT, i] - yd_ddot[i])
        else:                   # below: k_a = F_i1 + x_di
            k[i], k_dot[i], k_ddot[i] = (ref[LOWER, i] + yd[i], ref[LOWER_DOT, i] + yd_dot[i],
                                         ref[LOWER_DDOT, i] + yd_ddot[i])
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
    phi = np.exp(-np.sum((Z[None, :] - centers) ** 2, axis=1) * inv_width2)
    nn = L_inv * (W.T @ phi)
    phi_b = z1 / (k * k - z1 * z1)                           # BLF cross term
    th2_sq = float(np.sum(th2 * th2))
    robust = z2 * th2_sq * inv_norm4 * lambda1 * Delta_hat
    force = -Mx_bar * (K2 * z2 + nn + D_hat - alpha_dot + th1 + P2 * th2 + robust + phi_b)
    tau = joint_torque(J, force_map, force, posture)
    applied = saturate(tau, limit)
    deficit = force_map @ (applied - tau)                    # Δτ_x

    zdot[so[0]: so[0] + m] = th1_dot
    zdot[so[1]: so[1] + m] = -P2 * th2 - th1 + Mx_bar_inv * deficit
    zdot[so[2]: so[2] + m] = Gamma2 * (z2 - delta2 * D_hat)
    Lz2 = L_inv * z2
    zdot[so[3]: so[3] + N * m] = (Gamma1 * (phi[:, None] * Lz2[None, :] - delta1 * W)).ravel()
    zdot[so[4]] = lambda_tau * (lambda1 * np.sum(z2 * z2) * th2_sq * inv_norm4
                                - lambda2 * Delta_hat)
    for block, value in enumerate((th1, th2, nn, D_hat, force)):
        sig[go[block]: go[block] + m] = value
    sig[go[5]] = np.sqrt(np.sum(W * W))
    return tau, zdot, sig, -1


def idcsmc_law(x, x_dot, J, J_dot_v, Lam, force_map, Cv, g, ref, d_hat, Kp, Kd, Ks, k1,
               inv_eps, posture):
    """τ = Jᵀ Λ (ÿ_d - J̇q̇ + K_s s) + C0 q̇ + G0 - d̂ (+ Nᵀ τ0), d̂̇ = -k1 Jᵀ Λ tanh(s/ε), s."""
    s = Kd * (ref[YD_DOT] - x_dot) + Kp * (ref[YD] - x)
    tau = joint_torque(J, force_map, Lam @ (ref[YD_DDOT] - J_dot_v + Ks * s), posture) + Cv \
        + g - d_hat
    return tau, -k1 * (J.T @ (Lam @ np.tanh(s * inv_eps))), s


# ------------------------------------------------------------------ controller instances
def builtin_law(controller: Any) -> str | None:
    """"ude", "adaptive_nn" or "idcsmc" for an instance of a built-in controller whose law is
    the built-in one (a subclass that overrides compute is a plugin: None)."""
    from udetask.controllers.adaptive_nn import AdaptiveNNController
    from udetask.controllers.idcsmc import IDCSMCController
    from udetask.controllers.ude import UDEController

    for name, cls in (("ude", UDEController), ("adaptive_nn", AdaptiveNNController),
                      ("idcsmc", IDCSMCController)):
        if isinstance(controller, cls):
            return name if getattr(type(controller), "compute", None) is getattr(
                cls, "compute", None) else None
    return None


def initial_state(controller: Any, terms: Any, ref: Any) -> np.ndarray:
    """z(0): zeros, with ξ = Λ ẋ for the UDE (D̂(0) = 0); a plugin's own initial_state."""
    law = builtin_law(controller)
    if law is None or type(controller).initial_state is not _base_initial_state(law):
        return controller.initial_state(terms, ref)
    z = np.zeros(controller.state_size())
    if law == "ude":
        z[controller.state_layout.slice("xi")] = terms.task_inertia @ terms.x_dot
    return z


def _base_initial_state(law: str) -> Any:
    from udetask.controllers.adaptive_nn import AdaptiveNNController
    from udetask.controllers.idcsmc import IDCSMCController
    from udetask.controllers.ude import UDEController

    return {"ude": UDEController, "adaptive_nn": AdaptiveNNController,
            "idcsmc": IDCSMCController}[law].initial_state


def compute(controller: Any, t: float, terms: Any, ref: Any, state: np.ndarray,
            want_signals: bool = False, posture_torque: np.ndarray | None = None
            ) -> ControlOutput:
    """The numpy law of a built-in ``controller`` (τ, ż, signals when asked for) with the
    null-space posture torque ``posture_torque`` τ0 (None: no posture term); a plugin
    controller's own ``compute``.  Raises BarrierBroken where the NN's BLF breaks."""
    law = builtin_law(controller)
    if law is None:
        return controller.compute(t, terms, ref, state, want_signals)
    posture = NO_POSTURE if posture_torque is None else np.asarray(posture_torque, float)
    state = np.asarray(state, float)
    limit = np.asarray(controller.setup.torque_limit, float)
    row = ref.row
    if law == "idcsmc":
        tau, zdot, s = idcsmc_law(
            terms.x, terms.x_dot, terms.J, terms.J_dot_v, terms.task_inertia, terms.force_map,
            terms.Cv, terms.g, row, state, controller.Kp, controller.Kd, controller.Ks,
            controller.params.k1, controller.inv_eps, posture)
        signals = {"d_hat": state.copy(), "sliding_surface": s} if want_signals else None
        return ControlOutput(tau, zdot, signals)
    so, go = controller.state_layout.offsets, controller.signal_layout.offsets
    size = controller.signal_layout.size
    if law == "ude":
        tau, zdot, sig = ude_law(
            terms.x, terms.x_dot, terms.task_inertia, terms.task_inertia_inv, terms.force_map,
            terms.J, terms.task_coriolis, terms.task_gravity, terms.lamdot_xdot, row, state,
            so, go, size, controller.c1, controller.c2, controller.params.K, controller.inv_T,
            controller.robust, controller.sign, controller.literal, limit, posture)
    else:
        c, p = controller, controller.params
        tau, zdot, sig, broken = adaptive_nn_law(
            terms.x, terms.x_dot, terms.J, terms.force_map, row, state, so, go, size,
            c.centers, c.input_scale, c.inv_width2, c.K1, c.K2, c.P1, c.P2, c.L_inv, c.Mx_bar,
            c.Mx_bar_inv, c.inv_norm4, p.Gamma1, p.Gamma2, p.delta1, p.delta2, p.lambda_tau,
            p.lambda1, p.lambda2, p.beta, limit, posture)
        if broken >= 0:
            z1 = terms.x - ref.yd - state[c.state_layout.slice("theta1")]
            raise BarrierBroken(type(c).barrier_reason(broken, z1[broken], t))
    return ControlOutput(tau, zdot, controller.signal_layout.split(sig) if want_signals
                         else None)
