// Baseline (b): inverse dynamics + continuous sliding-mode estimate (reconstruction of ref.
// [42]; udetask/controllers/idcsmc.py, idcsmc_law):
//   τ = Jᵀ Λ (ÿ_d - J̇q̇ + K_s s) + C0 q̇ + G0 - d̂ (+ Nᵀ τ0),  d̂̇ = -k1 Jᵀ Λ tanh(s/ε),
//   s = K_d (ẏ_d - ẏ) + K_p (y_d - y).
#pragma once

#include "../law.hpp"

namespace udetask {

class IDCSMCLaw : public Law {
 public:
  IDCSMCLaw(const LawLayout& layout, const IDCSMCParams& p, int n, int m)
      : Law(layout, n, m) {
    p.check(m);
    Kp = p.Kp; Kd = p.Kd; Ks = p.Ks;
    k1 = p.k1; inv_eps = p.inv_eps;
    s.setZero(m); w.setZero(m); F.setZero(m); tmp.setZero(m);
  }

  void compute(const Terms& t, const double* ref, const VectorXd& z, const VectorXd* posture,
               Output& out) override {
    for (int i = 0; i < m; ++i) {
      s[i] = Kd[i] * (R(ref, YD_DOT, i) - t.x_dot[i]) + Kp[i] * (R(ref, YD, i) - t.x[i]);
      w[i] = R(ref, YD_DDOT, i) - t.J_dot_v[i] + Ks[i] * s[i];
    }
    F.noalias() = t.Lam.lazyProduct(w);              // Jᵀ Λ is M0 J⁻¹ when J is square
    joint_torque(t, F, posture, out.tau, tmp);
    out.tau += t.Cv + t.g - z;
    for (int i = 0; i < m; ++i) w[i] = std::tanh(s[i] * inv_eps);
    F.noalias() = t.Lam.lazyProduct(w);
    out.zdot.noalias() = t.J.transpose().lazyProduct(F);
    out.zdot *= -k1;
    out.sig.segment(go[0], n) = z;
    out.sig.segment(go[1], m) = s;
    saturate(out.tau, limit, out.applied);   // U(τ) of eq. (2) (the law itself does not use it)
  }

 private:
  VectorXd Kp, Kd, Ks, s, w, F, tmp;
  double k1, inv_eps;
};

}  // namespace udetask
