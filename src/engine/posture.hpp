// The null-space posture task at the acceleration level (udetask.controllers.base.PostureTask):
//   a0 = K_p (q_ref - q) - K_d q̇ + a_limits,   τ0 = M a0 + C q̇ + G,   applied as Nᵀ τ0
// (q_ref - q wrapped to (-π, π] on continuous joints);
// with an orientation hold, a0 = (J_ω N)⁺ (K_o e_R - D_o ω) + (I - (J_ω N)⁺ J_ω N) a_posture.
#pragma once

#include <limits>

#include <pinocchio/spatial/explog.hpp>

#include "seam.hpp"
#include "terms.hpp"

namespace udetask {

struct Posture {
  bool active = false;
  double stiffness = UNSET, damping = UNSET, limit_gain = 0.0;
  VectorXd reference;
  VectorXd continuous;  // 1 for a continuous joint: its posture error is wrapped to (-π, π]
  bool has_edges = false;
  VectorXd low, high;  // the limit bands' inner edges (-inf, +inf where a joint has no limit)
  bool hold = false;
  Eigen::Matrix3d target = Eigen::Matrix3d::Identity();
  double hold_stiffness = UNSET, hold_damping = UNSET;
  // scratch
  VectorXd angles, a, tau0;
  MatrixXd N, JwN, pinv;

  // The constants Python gives (udetask.controllers.base.PostureTask.compiled_parameters):
  // sizes and finiteness, each refused naming its field.
  void check(int n) const {
    require_number(stiffness, "Posture.stiffness");
    require_number(damping, "Posture.damping");
    require_number(limit_gain, "Posture.limit_gain");
    require_size(reference, n, "Posture.reference");
    require_size(continuous, n, "Posture.continuous");
    if (has_edges) {   // -inf, +inf: a joint without a position limit (no edge)
      require(low.size() == n && high.size() == n, "Posture.low, Posture.high",
              "need " + std::to_string(n) + " entries each");
      const double inf = std::numeric_limits<double>::infinity();
      require(!low.hasNaN() && !high.hasNaN() && (low.array() < inf).all() &&
                  (high.array() > -inf).all(),
              "Posture.low, Posture.high", "are NaN, or +inf below or -inf above");
    }
    if (hold) {
      require(target.allFinite(), "Posture.target", "is not finite");
      require_number(hold_stiffness, "Posture.hold_stiffness");
      require_number(hold_damping, "Posture.hold_damping");
    }
  }

  void resize(int n) {
    angles.setZero(n);
    a.setZero(n);
    tau0.setZero(n);
    N.setZero(n, n);
    JwN.setZero(3, n);
    pinv.setZero(n, 3);
  }

  // τ0 at the state of ``t`` (the nominal model's terms).
  const VectorXd& torque(const Arm& arm, const Terms& t) {
    arm.angles(t.q, angles);
    a = reference - angles;  // the posture error, modulo 2π on continuous joints
    for (int i = 0; i < t.n; ++i)
      if (continuous[i] != 0.0) a[i] -= 2.0 * M_PI * std::ceil((a[i] - M_PI) / (2.0 * M_PI));
    a = stiffness * a - damping * t.v;
    if (has_edges) {
      for (int i = 0; i < t.n; ++i)
        a[i] += limit_gain * (std::max(low[i] - angles[i], 0.0) -
                              std::max(angles[i] - high[i], 0.0));
    }
    if (hold) {
      N.setIdentity();
      N.noalias() -= t.force_map.transpose().lazyProduct(t.J);
      JwN.noalias() = t.J6.bottomRows<3>() * N;
      const Eigen::Matrix3d E = target * t.R.transpose();
      const Eigen::Vector3d error = pinocchio::log3(E);
      const Eigen::Vector3d omega = t.J6.bottomRows<3>() * t.v;
      Eigen::Matrix3d gram = JwN * JwN.transpose();
      gram.diagonal().array() += 1e-6;
      pinv.noalias() = JwN.transpose() * gram.inverse();
      const Eigen::Vector3d w = hold_stiffness * error - hold_damping * omega;
      const Eigen::Vector3d Ja = JwN * a;
      a.noalias() += pinv.lazyProduct(w);
      a.noalias() -= pinv.lazyProduct(Ja);
    }
    tau0.noalias() = t.M.lazyProduct(a);
    tau0 += t.Cv + t.g;
    return tau0;
  }
};

}  // namespace udetask
