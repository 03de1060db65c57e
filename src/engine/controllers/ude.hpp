// The proposed controller: UDE-based backstepping with NSDF output constraints and an
// auxiliary system for input saturation (Wu, Wan, Xu, Fang, Robotica 2022, eqs. 7-43).
// The same law as udetask/controllers/ude.py (ude_law); tests pin the two to each other.
#pragma once

#include "../law.hpp"
#include "nsdf.hpp"

namespace udetask {

class UDELaw : public Law {
 public:
  UDELaw(const LawLayout& layout, const UDEParams& p, int n, int m) : Law(layout, n, m) {
    p.check(m);
    c1 = p.c1; c2 = p.c2; inv_T = p.inv_T;
    K = p.K; robust = p.robust; sign = p.sign;
    literal = p.literal;
    zeta.setZero(m); e1.setZero(m); mu1.setZero(m); alpha1.setZero(m); alpha1_dot.setZero(m);
    e2.setZero(m); v2.setZero(m); D_hat.setZero(m); force.setZero(m);
    deficit.setZero(m); tmp.setZero(m); tmp2.setZero(m); dtau.setZero(n);
  }

  // η1 = η2 = 0 (section 4.1) and ξ = p(0) = Λ ẋ, so D̂(0) = 0.
  void initial_state(const Terms& t, VectorXd& z) override {
    z.setZero(state_size);
    z.segment(so[2], m) = t.p;                   // p = Λ ẋ, from the task-space terms
  }

  void compute(const Terms& t, const double* ref, const VectorXd& z, const VectorXd* posture,
               Output& out) override {
    const auto eta1 = z.segment(so[0], m);
    const auto eta2 = z.segment(so[1], m);
    const auto xi = z.segment(so[2], m);
    for (int i = 0; i < m; ++i) {  // Step 1, one axis at a time, eqs. (7)-(20)
      const double yd = R(ref, YD, i), yd_dot = R(ref, YD_DOT, i), yd_ddot = R(ref, YD_DDOT, i);
      const double lo = R(ref, LOWER, i), lo_d = R(ref, LOWER_DOT, i),
                   lo_dd = R(ref, LOWER_DDOT, i);
      const double up = R(ref, UPPER, i), up_d = R(ref, UPPER_DOT, i),
                   up_dd = R(ref, UPPER_DDOT, i);
      const NSDF a = nsdf_scalar(K, t.x[i], lo, lo_d, lo_dd, up, up_d, up_dd);
      const NSDF d = nsdf_scalar(K, yd, lo, lo_d, lo_dd, up, up_d, up_dd);
      const double mu1_i = a.zeta_y, mu2 = sign * a.zeta_t;       // eqs. (12), (13)
      const double mud1 = d.zeta_y, mud2 = sign * d.zeta_t;       // eqs. (14), (15)
      const double e1_i = a.zeta - d.zeta;
      const double Nn = -c1[i] * e1_i + mud1 * yd_dot - mu2 + mud2;
      const double a1 = Nn / mu1_i;                                // eq. (20)
      const double x2 = t.x_dot[i];
      const double e1_dot = a.zeta_y * x2 + a.zeta_t - d.zeta_y * yd_dot - d.zeta_t;
      const double mu1_dot = a.zeta_yy * x2 + a.zeta_yt;
      const double mu2_dot = sign * (a.zeta_yt * x2 + a.zeta_tt);
      const double mud1_dot = d.zeta_yy * yd_dot + d.zeta_yt;
      const double mud2_dot = sign * (d.zeta_yt * yd_dot + d.zeta_tt);
      const double N_dot = -c1[i] * e1_dot + mud1_dot * yd_dot + mud1 * yd_ddot - mu2_dot +
                           mud2_dot;
      zeta[i] = a.zeta; e1[i] = e1_i; mu1[i] = mu1_i; alpha1[i] = a1;
      alpha1_dot[i] = (N_dot - a1 * mu1_dot) / mu1_i;
    }
    // Step 2: UDE and control law, eqs. (25), (34)
    e2 = t.x_dot - alpha1;
    v2 = e2 - eta2;
    D_hat = (t.p - xi).cwiseProduct(inv_T);      // t.p = Λ ẋ (Terms computes it once)
    tmp = alpha1_dot - mu1.cwiseProduct(e1) - c2.cwiseProduct(e2);
    force = t.mu + t.g_x;
    force.noalias() += t.Lam.lazyProduct(tmp);
    tmp2.noalias() = t.Lam_inv.lazyProduct(v2);
    force -= robust * tmp2;
    force -= D_hat;                                                 // eq. (34)
    joint_torque(t, force, posture, out.tau, tmp2);
    applied_torque(out.tau, out.applied);                          // U(τ), eq. (2)
    dtau = out.applied - out.tau;
    deficit.noalias() = t.force_map.lazyProduct(dtau);                         // J^{+T} Δu
    // Step 3: auxiliary system, eqs. (21), (36), and the UDE filter state
    out.zdot.segment(so[0], m) = -c1.cwiseProduct(eta1) + mu1.cwiseProduct(eta2);  // eq. (21)
    tmp = -c2.cwiseProduct(eta2) - mu1.cwiseProduct(eta1);
    tmp.noalias() += t.Lam_inv.lazyProduct(deficit);
    tmp2 = t.lamdot_xdot - t.mu - t.g_x;               // Ṁ_x x2 - C_x x2 - G_x
    if (literal) {
      const auto filtered = z.segment(so[3], m);
      tmp.noalias() -= t.Lam_inv.lazyProduct(filtered);                        // eq. (36)
      out.zdot.segment(so[3], m) = (deficit - filtered).cwiseProduct(inv_T);
      out.zdot.segment(so[2], m) = tmp2 + D_hat;
      out.zdot.segment(so[2], m).noalias() += t.force_map.lazyProduct(out.tau);
    } else {
      out.zdot.segment(so[2], m) = tmp2 + D_hat;
      out.zdot.segment(so[2], m).noalias() += t.force_map.lazyProduct(out.applied);
    }
    out.zdot.segment(so[1], m) = tmp;
    out.sig.segment(go[0], m) = D_hat;
    out.sig.segment(go[1], m) = eta1;
    out.sig.segment(go[2], m) = eta2;
    out.sig.segment(go[3], m) = alpha1;
    out.sig.segment(go[4], m) = alpha1_dot;
    out.sig.segment(go[5], m) = zeta;
    out.sig.segment(go[6], m) = e1;
    out.sig.segment(go[7], m) = force;
  }

 private:
  VectorXd c1, c2, inv_T;
  double K, robust, sign;
  bool literal;
  VectorXd zeta, e1, mu1, alpha1, alpha1_dot, e2, v2, D_hat, force, deficit, tmp, tmp2, dtau;
};

}  // namespace udetask
