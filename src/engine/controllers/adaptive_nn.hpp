// Baseline (a): adaptive RBF-NN backstepping with a BLF and an auxiliary system
// (reconstruction of ref. [41]; udetask/controllers/adaptive_nn.py, adaptive_nn_law).
#pragma once

#include "../law.hpp"

namespace udetask {

class AdaptiveNNLaw : public Law {
 public:
  AdaptiveNNLaw(const LawLayout& layout, const AdaptiveNNParams& p, int n, int m)
      : Law(layout, n, m) {
    p.check(m);
    K1 = p.K1; K2 = p.K2; P1 = p.P1; P2 = p.P2;
    L_inv = p.L_inv; Mx_bar = p.Mx_bar; Mx_bar_inv = p.Mx_bar_inv;
    input_scale = p.input_scale;
    nodes = static_cast<int>(p.centers.rows());
    centers = p.centers;
    inv_width2 = p.inv_width2; inv_norm4 = p.inv_norm4;
    Gamma1 = p.Gamma1; Gamma2 = p.Gamma2;
    delta1 = p.delta1; delta2 = p.delta2;
    lambda_tau = p.lambda_tau; lambda1 = p.lambda1; lambda2 = p.lambda2;
    beta = p.beta;
    for (auto* v : {&z1, &k, &k_dot, &k_ddot, &th1_dot, &alpha_dot, &z2, &nn, &force, &deficit,
                    &tmp, &Lz2})
      v->setZero(m);
    Z.setZero(2 * m);
    phi.setZero(nodes);
    dtau.setZero(n);
  }

  void compute(const Terms& t, const double* ref, const VectorXd& z, const VectorXd* posture,
               Output& out) override {
    const auto th1 = z.segment(so[0], m);
    const auto th2 = z.segment(so[1], m);
    const auto D_hat = z.segment(so[2], m);
    const double* W = z.data() + so[3];        // nodes x m, row-major
    const double Delta_hat = z[so[4]];
    out.zdot.setZero();
    out.sig.setZero();
    for (int i = 0; i < m; ++i) {
      const double yd = R(ref, YD, i);
      z1[i] = t.x[i] - yd - th1[i];
      if (z1[i] >= 0) {  // above: k_b = F_i2 - x_di
        k[i] = R(ref, UPPER, i) - yd;
        k_dot[i] = R(ref, UPPER_DOT, i) - R(ref, YD_DOT, i);
        k_ddot[i] = R(ref, UPPER_DDOT, i) - R(ref, YD_DDOT, i);
      } else {           // below: k_a = F_i1 + x_di
        k[i] = R(ref, LOWER, i) + yd;
        k_dot[i] = R(ref, LOWER_DOT, i) + R(ref, YD_DOT, i);
        k_ddot[i] = R(ref, LOWER_DDOT, i) + R(ref, YD_DDOT, i);
      }
      if (std::abs(z1[i]) >= k[i]) throw BarrierCrossed{i, z1[i]};
    }
    for (int i = 0; i < m; ++i) {
      const double r = k_dot[i] / k[i];
      const double K_bar = std::sqrt(r * r + beta);
      const double gain = K1[i] + K_bar;
      th1_dot[i] = -P1[i] * th1[i] + th2[i];
      const double z1_dot = t.x_dot[i] - R(ref, YD_DOT, i) - th1_dot[i];
      const double r_dot = (k_ddot[i] * k[i] - k_dot[i] * k_dot[i]) / (k[i] * k[i]);
      const double K_bar_dot = r * r_dot / K_bar;
      const double alpha = R(ref, YD_DOT, i) - P1[i] * th1[i] - gain * z1[i];
      alpha_dot[i] = R(ref, YD_DDOT, i) - P1[i] * th1_dot[i] - K_bar_dot * z1[i] -
                     gain * z1_dot;
      z2[i] = t.x_dot[i] - alpha - th2[i];
      Z[i] = t.x[i] * input_scale[i];
      Z[m + i] = t.x_dot[i] * input_scale[m + i];
    }
    for (int j = 0; j < nodes; ++j) {
      double d2 = 0.0;
      for (int c = 0; c < 2 * m; ++c) {
        const double d = Z[c] - centers(j, c);
        d2 += d * d;
      }
      phi[j] = std::exp(-d2 * inv_width2);
    }
    for (int c = 0; c < m; ++c) {
      double s = 0.0;
      for (int j = 0; j < nodes; ++j) s += W[j * m + c] * phi[j];
      nn[c] = L_inv[c] * s;
    }
    const double th2_sq = th2.squaredNorm();
    for (int i = 0; i < m; ++i) {
      const double phi_b = z1[i] / (k[i] * k[i] - z1[i] * z1[i]);      // BLF cross term
      const double robust = z2[i] * th2_sq * inv_norm4 * lambda1 * Delta_hat;
      force[i] = -Mx_bar[i] * (K2[i] * z2[i] + nn[i] + D_hat[i] - alpha_dot[i] + th1[i] +
                               P2[i] * th2[i] + robust + phi_b);
    }
    joint_torque(t, force, posture, out.tau, tmp);
    applied_torque(out.tau, out.applied);                          // U(τ), eq. (2)
    dtau = out.applied - out.tau;
    deficit.noalias() = t.force_map.lazyProduct(dtau);                    // Δτ_x
    out.zdot.segment(so[0], m) = th1_dot;
    out.zdot.segment(so[1], m) =
        -P2.cwiseProduct(th2) - th1 + Mx_bar_inv.cwiseProduct(deficit);
    out.zdot.segment(so[2], m) = Gamma2 * (z2 - delta2 * D_hat);
    Lz2 = L_inv.cwiseProduct(z2);
    double wsq = 0.0;
    for (int j = 0; j < nodes; ++j)
      for (int c = 0; c < m; ++c) {
        const double wjc = W[j * m + c];
        out.zdot[so[3] + j * m + c] = Gamma1 * (phi[j] * Lz2[c] - delta1 * wjc);
        wsq += wjc * wjc;
      }
    out.zdot[so[4]] = lambda_tau * (lambda1 * z2.squaredNorm() * th2_sq * inv_norm4 -
                                    lambda2 * Delta_hat);
    out.sig.segment(go[0], m) = th1;
    out.sig.segment(go[1], m) = th2;
    out.sig.segment(go[2], m) = nn;
    out.sig.segment(go[3], m) = D_hat;
    out.sig.segment(go[4], m) = force;
    out.sig[go[5]] = std::sqrt(wsq);
  }

 private:
  VectorXd K1, K2, P1, P2, L_inv, Mx_bar, Mx_bar_inv, input_scale;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> centers;
  int nodes = 0;
  double inv_width2, inv_norm4, Gamma1, Gamma2, delta1, delta2, lambda_tau, lambda1, lambda2,
      beta;
  VectorXd z1, k, k_dot, k_ddot, th1_dot, alpha_dot, z2, nn, force, deficit, tmp, Lz2, Z, phi,
      dtau;
};

}  // namespace udetask
