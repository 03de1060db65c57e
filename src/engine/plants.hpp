// The true arm (udetask/plant): the paper's scaled terms (section 4.1) or a copy of the model
// with perturbed inertias integrated by Pinocchio's ABA; both saturate by eq. (2) and add τ_d.
#pragma once

#include <pinocchio/algorithm/aba.hpp>

#include "terms.hpp"

namespace udetask {

struct Plant {
  enum Kind { SCALED, INERTIAL } kind = SCALED;
  VectorXd limit;
  double s_inertia = 1.0, s_coriolis = 1.0, s_gravity = 1.0;
  pinocchio::Model model;  // INERTIAL: the perturbed copy
  pinocchio::Data data;
  // joint friction τ_f = b q̇ + f_c tanh(q̇ / v_s) (udetask.plant.base.Friction)
  bool friction = false;
  VectorXd viscous, coulomb;
  double smoothing = 0.01;
  VectorXd rhs, ext;

  // τ_d - τ_f(q̇)
  const double* external(const VectorXd& v, const double* tau_d) {
    if (!friction) return tau_d;
    ext.resize(v.size());
    for (int i = 0; i < v.size(); ++i)
      ext[i] = tau_d[i] - (viscous[i] * v[i] + coulomb[i] * std::tanh(v[i] / smoothing));
    return ext.data();
  }

  // q̈ and U(τ) for the state of ``t``: eq. (1) with τ saturated by eq. (2) plus τ_d.
  void respond(const Terms& t, const VectorXd& tau, const double* tau_d, VectorXd& a,
               VectorXd& applied) {
    const int n = t.n;
    saturate(tau, limit, applied);
    rhs.resize(n);
    tau_d = external(t.v, tau_d);
    if (kind == SCALED) {  // q̈ = (s_M M0)⁻¹ (U(τ) + τ_d - s_C C0 q̇ - s_G G0)
      for (int i = 0; i < n; ++i)
        rhs[i] = applied[i] + tau_d[i] - s_coriolis * t.Cv[i] - s_gravity * t.g[i];
      a.noalias() = t.M_inv * rhs;
      a /= s_inertia;
    } else {              // q̈ = ABA(q, q̇, U(τ) + τ_d) on the true model
      for (int i = 0; i < n; ++i) rhs[i] = applied[i] + tau_d[i];
      a = pinocchio::aba(model, data, t.q, t.v, rhs, pinocchio::Convention::LOCAL);
    }
  }
};

}  // namespace udetask
