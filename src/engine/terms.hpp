// Nominal dynamics and task-space terms at one state, from Pinocchio's C++ API.
// M, C (or only C q̇: world_dynamics.hpp), G, the frame's Jacobian and its time variation,
// then the operational-space terms  Λ = (J M⁻¹ Jᵀ)⁻¹, J̄ᵀ = Λ J M⁻¹, μ = J̄ᵀ C q̇ - Λ J̇ q̇,
// g_x = J̄ᵀ G and Λ̇ ẋ (eq. 5 of the paper when J is square).
#pragma once

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include "one_dof_kinematics.hpp"
#include "world_dynamics.hpp"

namespace udetask {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using Matrix6Xd = Eigen::Matrix<double, 6, Eigen::Dynamic>;

// The joint-space inertia M or the task-space inertia's inverse J M⁻¹ Jᵀ is not positive
// definite: the loop ends "singular"; the message says which.
struct SingularMatrix : std::runtime_error {
  explicit SingularMatrix(bool joint_space)
      : std::runtime_error(joint_space
                               ? "the joint-space inertia M is not positive definite (a joint "
                                 "that moves no mass or inertia)"
                               : "the task-space inertia J M⁻¹ Jᵀ is not positive definite "
                                 "(singular Jacobian)") {}
};

// The body of spd_inverse over column-major storage (a: A, o: A⁻¹, l: L, w: W = L⁻¹), for
// N = n known at compile time (the loops unroll; N <= 8 covers every arm and task) or N = 0
// for any n at run time; the same operations in the same order either way (no -march, no FP
// contraction: the results agree bit for bit, tests/test_engine_terms.py).
template <int N>
inline bool cholesky_inverse(const double* a, double* o, double* l, double* w, int n_runtime) {
  const int n = N > 0 ? N : n_runtime;
  auto L = [&](int i, int j) -> double& { return l[i + j * n]; };
  auto W = [&](int i, int j) -> double& { return w[i + j * n]; };
  for (int j = 0; j < n; ++j) {
    double d = a[j + j * n];
    for (int k = 0; k < j; ++k) d -= L(j, k) * L(j, k);
    if (!(d > 0.0)) return false;
    const double ljj = std::sqrt(d);
    L(j, j) = ljj;
    W(j, j) = 1.0 / ljj;
    for (int i = j + 1; i < n; ++i) {
      double s = a[i + j * n];
      for (int k = 0; k < j; ++k) s -= L(i, k) * L(j, k);
      L(i, j) = s * W(j, j);
    }
  }
  for (int j = 0; j < n; ++j)           // W = L⁻¹ (lower), column by column
    for (int i = j + 1; i < n; ++i) {
      double s = 0.0;
      for (int k = j; k < i; ++k) s += L(i, k) * W(k, j);
      W(i, j) = -s * W(i, i);
    }
  for (int i = 0; i < n; ++i)           // A⁻¹ = Wᵀ W (symmetric)
    for (int j = i; j < n; ++j) {
      double s = 0.0;
      for (int k = j; k < n; ++k) s += W(k, i) * W(k, j);
      o[i + j * n] = s;
      o[j + i * n] = s;
    }
  return true;
}

// out = A⁻¹ of a small SPD A (the arm's M, the task's Λ⁻¹): Cholesky A = L Lᵀ, W = L⁻¹,
// A⁻¹ = Wᵀ W, in plain loops (for these sizes Eigen's LLT and triangular solves spent most of
// their time in dispatch: benchmarks/run.py), unrolled for n <= 8 with L and W on the stack,
// else over the preallocated scratch ``factor``, ``inverse_factor``; false when A is not
// numerically positive definite, a pivot <= 0 or NaN or inf anywhere
// (tests/oracles/linalg.py's spd_inverse refuses the same matrices).  ``unrolled = false``
// takes the any-size loops whatever n is (the binding's check that the two agree).
inline bool spd_inverse(const MatrixXd& A, MatrixXd& out, MatrixXd& factor,
                        MatrixXd& inverse_factor, bool unrolled = true) {
  const int n = static_cast<int>(A.rows());
  if (!A.allFinite()) return false;
  out.resize(n, n);
  double l[64], w[64];
  switch (unrolled ? n : 0) {
    case 1: return cholesky_inverse<1>(A.data(), out.data(), l, w, n);
    case 2: return cholesky_inverse<2>(A.data(), out.data(), l, w, n);
    case 3: return cholesky_inverse<3>(A.data(), out.data(), l, w, n);
    case 4: return cholesky_inverse<4>(A.data(), out.data(), l, w, n);
    case 5: return cholesky_inverse<5>(A.data(), out.data(), l, w, n);
    case 6: return cholesky_inverse<6>(A.data(), out.data(), l, w, n);
    case 7: return cholesky_inverse<7>(A.data(), out.data(), l, w, n);
    case 8: return cholesky_inverse<8>(A.data(), out.data(), l, w, n);
    default:
      factor.resize(n, n);
      inverse_factor.resize(n, n);
      return cholesky_inverse<0>(A.data(), out.data(), factor.data(), inverse_factor.data(), n);
  }
}

// σ_min(J), m <= 3, from the eigenvalues of J Jᵀ in closed form (udetask.linalg).
inline double smallest_singular_value(const MatrixXd& J) {
  const int m = static_cast<int>(J.rows());
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 3, 3> A = J * J.transpose();
  double lam;
  if (m == 1) {
    lam = A(0, 0);
  } else if (m == 2) {
    const double half_tr = 0.5 * (A(0, 0) + A(1, 1));
    const double d = 0.5 * (A(0, 0) - A(1, 1));
    lam = half_tr - std::sqrt(d * d + A(0, 1) * A(0, 1));
  } else {
    const double p1 = A(0, 1) * A(0, 1) + A(0, 2) * A(0, 2) + A(1, 2) * A(1, 2);
    const double q = (A(0, 0) + A(1, 1) + A(2, 2)) / 3.0;
    if (p1 < 1e-300) {
      lam = std::min(A(0, 0), std::min(A(1, 1), A(2, 2)));
    } else {
      const double p2 = (A(0, 0) - q) * (A(0, 0) - q) + (A(1, 1) - q) * (A(1, 1) - q) +
                        (A(2, 2) - q) * (A(2, 2) - q) + 2.0 * p1;
      const double p = std::sqrt(p2 / 6.0);
      Eigen::Matrix3d B = (A - q * Eigen::Matrix3d::Identity()) / p;
      double r = 0.5 * B.determinant();
      r = std::min(1.0, std::max(-1.0, r));
      const double phi = std::acos(r) / 3.0;
      lam = q + 2.0 * p * std::cos(phi + 2.0 * M_PI / 3.0);
    }
  }
  return std::sqrt(std::max(lam, 0.0));
}

struct Terms {
  int n = 0, m = 0;
  VectorXd q, v;
  MatrixXd M, M_inv, C, J, J_dot, JMinv, Lam, Lam_inv, force_map;
  Matrix6Xd J6, dJ6;
  VectorXd Cv, g, x, J_dot_v, x_dot, mu, g_x, lamdot_xdot;
  Eigen::Matrix3d R;
  double sigma = 0.0;
  bool damped = false;
  VectorXd p;   // the task momentum Λ ẋ (the UDE filters it)
  // scratch
  MatrixXd factor_n, inverse_factor_n, factor_m, inverse_factor_m;   // spd_inverse's scratch
  VectorXd u, tn, tn2, tm;

  void resize(int n_, int m_) {
    n = n_;
    m = m_;
    v.setZero(n);
    M.setZero(n, n); M_inv.setZero(n, n); C.setZero(n, n);
    J.setZero(m, n); J_dot.setZero(m, n); JMinv.setZero(m, n);
    Lam.setZero(m, m); Lam_inv.setZero(m, m); force_map.setZero(m, n);
    J6.setZero(6, n); dJ6.setZero(6, n);
    Cv.setZero(n); g.setZero(n); x.setZero(m); J_dot_v.setZero(m); x_dot.setZero(m);
    mu.setZero(m); g_x.setZero(m); lamdot_xdot.setZero(m);
    p.setZero(m); u.setZero(n); tn.setZero(n); tn2.setZero(n); tm.setZero(m);
    factor_n.setZero(n, n); inverse_factor_n.setZero(n, n);
    factor_m.setZero(m, m); inverse_factor_m.setZero(m, m);
  }
};

// The controller's nominal model: Pinocchio model and data, end-effector frame, task rows.
struct Arm {
  pinocchio::Model model;
  pinocchio::Data data;
  pinocchio::FrameIndex frame = 0;
  std::vector<int> axes;
  VectorXd origin, q_neutral;
  double damping_threshold = 1e-2, damping = 1e-3;

  Arm() = default;
  // ``model_``: the Robot's own pinocchio.Model (it crosses the binding as that object and is
  // copied here); ``frame_id``: the end-effector's frame; ``axes``: the task's rows of the
  // frame's position (0 x, 1 y, 2 z) and ``origin`` their zero.
  Arm(const pinocchio::Model& model_, int frame_id, std::vector<int> axes_, VectorXd origin_,
      double threshold, double damping_)
      : model(model_), axes(std::move(axes_)), origin(std::move(origin_)),
        damping_threshold(threshold), damping(damping_) {
    if (frame_id < 0 || frame_id >= static_cast<int>(model.nframes))
      throw std::invalid_argument("Arm: frame " + std::to_string(frame_id) +
                                  " is not a frame of the model");
    if (axes.empty() || axes.size() > 3 || origin.size() != static_cast<Eigen::Index>(axes.size()))
      throw std::invalid_argument("Arm: 1 to 3 task axes, with one origin entry each");
    for (int a : axes)
      if (a < 0 || a > 2) throw std::invalid_argument("Arm: a task axis is 0, 1 or 2");
    data = pinocchio::Data(model);
    frame = static_cast<pinocchio::FrameIndex>(frame_id);
    q_neutral = pinocchio::neutral(model);
    sweep_applies = WorldDynamics::applies(model);
    one_dof = OneDofKinematics::applies(model);
    if (one_dof) kinematics = OneDofKinematics(model);
  }

  int n() const { return model.nv; }
  int m() const { return static_cast<int>(axes.size()); }

  // Whether evaluate() forms the Coriolis matrix C (Terms.C): a Python plugin reads it
  // (TaskTerms.C); the built-in laws need only C q̇ and Ṁ u, which the lighter passes below
  // give without it.
  bool coriolis_matrix = true;
  // Whether the model's joints allow the one-sweep dynamics (world_dynamics.hpp); a model
  // with other joints forms the Coriolis matrix whatever coriolis_matrix says.
  bool sweep_applies = false;
  bool light() const { return !coriolis_matrix && sweep_applies; }
  // Whether the lighter passes' kinematics are udetask's one-degree-of-freedom pass
  // (one_dof_kinematics.hpp) rather than Pinocchio's computeJointJacobiansTimeVariation.
  bool one_dof = false;
  OneDofKinematics kinematics;

  // The dynamics' part: M (upper triangle), G, C q̇ (or C itself), the frame's placement,
  // Jacobian and J̇.  With the Coriolis matrix: Pinocchio's CRBA, gravity and
  // computeCoriolisMatrix (C last: its joint Jacobians, J̇ and placements are the ones read).
  // Without (light()): one pass for the joint Jacobians and their time variation (oMi, ov,
  // J, dJ in the world frame: one_dof_kinematics.hpp where every joint has one degree of
  // freedom, else Pinocchio's), then M, G and C q̇ from them in one sweep
  // (world_dynamics.hpp), C q̇ into t.Cv.
  void dynamics(const VectorXd& q, const VectorXd& v, Terms& t) {
    using namespace pinocchio;
    if (light()) {
      if (one_dof) kinematics.compute(data, q, v);
      else computeJointJacobiansTimeVariation(model, data, q, v);
      sweep.compute(model, data, v, t.Cv);
    } else {
      crba(model, data, q, Convention::LOCAL);
      computeGeneralizedGravity(model, data, q);
      computeCoriolisMatrix(model, data, q, v);
    }
    updateFramePlacement(model, data, frame);   // the end-effector's frame alone
    t.J6.setZero();
    getFrameJacobian(model, data, frame, LOCAL_WORLD_ALIGNED, t.J6);
    t.dJ6.setZero();
    getFrameJacobianTimeVariation(model, data, frame, LOCAL_WORLD_ALIGNED, t.dJ6);
  }

  // out = Ṁ(q, q̇) u = (C + Cᵀ) u (Property 2) without forming C, in O(n), from the joint
  // Jacobians of dynamics() (world frame, their time variation, the joints' velocities) and
  // the bodies' world inertias of its sweep (data.oinertias):
  // M = Σ_i J_iᵀ I_i J_i over the bodies, so
  //   Ṁ u = Σ_i J̇_iᵀ I_i w_i + J_iᵀ (İ_i w_i + I_i ẇ_i),  w_i = J_i u,  ẇ_i = J̇_i u,
  //   İ_i w = v_i ×* (I_i w) - I_i (v_i × w);
  // w and ẇ accumulate from the root, the two forces from the leaves.
  void mdot_times(const VectorXd& u, VectorXd& out) {
    using Eigen::Vector3d;
    const auto nj = static_cast<size_t>(model.njoints);
    w.resize(nj); wd.resize(nj); fa.resize(nj); fb.resize(nj);
    w[0].setZero(); wd[0].setZero();
    for (size_t i = 1; i < nj; ++i) {
      const size_t parent = model.parents[i];
      const int iv = model.idx_vs[i], nv = model.nvs[i];
      Vector6 wi = w[parent], wdi = wd[parent];
      for (int k = 0; k < nv; ++k) {
        wi.noalias() += data.J.col(iv + k) * u[iv + k];
        wdi.noalias() += data.dJ.col(iv + k) * u[iv + k];
      }
      w[i] = wi;
      wd[i] = wdi;
      // Pinocchio's Inertia * Motion and cross products, written out on 3-vectors (the
      // same operations: 2x faster than through its Motion and Force types here)
      const pinocchio::Inertia& I = data.oinertias[i];
      const double mass = I.mass();
      const Vector3d& c = I.lever();
      const Vector3d& vl = data.ov[i].linear();
      const Vector3d& va = data.ov[i].angular();
      const Vector3d wl = wi.head<3>(), wa = wi.tail<3>();
      const Vector3d f_lin = mass * (wl - c.cross(wa));                  // I w
      const Vector3d f_ang = I.inertia() * wa + c.cross(f_lin);
      const Vector3d e_lin = wdi.head<3>() - (va.cross(wl) + vl.cross(wa));   // ẇ - v × w
      const Vector3d e_ang = wdi.tail<3>() - va.cross(wa);
      Vector3d g_lin = mass * (e_lin - c.cross(e_ang));                  // I (ẇ - v × w)
      Vector3d g_ang = I.inertia() * e_ang + c.cross(g_lin);
      g_lin += va.cross(f_lin);                                          // + v ×* (I w)
      g_ang += va.cross(f_ang) + vl.cross(f_lin);
      fa[i] << f_lin, f_ang;
      fb[i] << g_lin, g_ang;
    }
    out.setZero(model.nv);
    for (size_t i = nj - 1; i > 0; --i) {
      const int iv = model.idx_vs[i], nv = model.nvs[i];
      for (int k = 0; k < nv; ++k)
        out[iv + k] = data.dJ.col(iv + k).dot(fa[i]) + data.J.col(iv + k).dot(fb[i]);
      const size_t parent = model.parents[i];
      if (parent > 0) {
        fa[parent] += fa[i];
        fb[parent] += fb[i];
      }
    }
  }

  void evaluate(const VectorXd& q, const VectorXd& v, Terms& t) {
    const int n = t.n, m = t.m;
    dynamics(q, v, t);
    const auto& placement = data.oMf[frame];
    t.R = placement.rotation();
    t.q = q;
    t.v = v;
    for (int i = 0; i < n; ++i) {
      t.g[i] = data.g[i];
      for (int j = i; j < n; ++j) {
        t.M(i, j) = data.M(i, j);
        t.M(j, i) = data.M(i, j);
      }
    }
    if (!light()) {
      t.C = data.C;
      t.Cv.noalias() = t.C * v;
    } else {
      t.C.setZero();                     // not formed (no Python plugin reads it)
    }
    for (int r = 0; r < m; ++r) {
      t.x[r] = placement.translation()[axes[r]] - origin[r];
      for (int j = 0; j < n; ++j) {
        t.J(r, j) = t.J6(axes[r], j);
        t.J_dot(r, j) = t.dJ6(axes[r], j);
      }
    }
    t.sigma = 0.0;
    t.damped = false;
    if (!spd_inverse(t.M, t.M_inv, t.factor_n, t.inverse_factor_n))
      throw SingularMatrix(true);
    // (summed in this order, the pinned metrics' rounding: tests/test_golden_metrics.py)
    for (int r = 0; r < m; ++r)
      for (int j = 0; j < n; ++j) {
        double s = 0.0;
        for (int k = 0; k < n; ++k) s += t.J(r, k) * t.M_inv(k, j);
        t.JMinv(r, j) = s;
      }
    for (int r = 0; r < m; ++r)
      for (int c = r; c < m; ++c) {
        double s = 0.0;
        for (int k = 0; k < n; ++k) s += t.JMinv(r, k) * t.J(c, k);
        t.Lam_inv(r, c) = s;
        t.Lam_inv(c, r) = s;
      }
    t.sigma = smallest_singular_value(t.J);
    t.damped = t.sigma < damping_threshold;
    if (t.damped) {  // variable damping: zero at the threshold, full at σ = 0
      double tr = 0.0;
      for (int i = 0; i < m; ++i) tr += t.Lam_inv(i, i);
      const double ratio = t.sigma / damping_threshold;
      const double rho2 = (1.0 - ratio * ratio) * damping * tr;
      for (int i = 0; i < m; ++i) t.Lam_inv(i, i) += rho2;
    }
    if (!spd_inverse(t.Lam_inv, t.Lam, t.factor_m, t.inverse_factor_m))
      throw SingularMatrix(false);
    t.force_map.noalias() = t.Lam.lazyProduct(t.JMinv);
    t.J_dot_v.noalias() = t.J_dot.lazyProduct(v);
    t.x_dot.noalias() = t.J.lazyProduct(v);
    t.mu.noalias() = t.force_map.lazyProduct(t.Cv);
    t.mu.noalias() -= t.Lam.lazyProduct(t.J_dot_v);
    t.g_x.noalias() = t.force_map.lazyProduct(t.g);
    // Λ̇ẋ = -Λ (J̇ u + J M⁻¹ (J̇ᵀ p - (C + Cᵀ) u)),  p = Λẋ,  u = M⁻¹ Jᵀ p
    t.p.noalias() = t.Lam.lazyProduct(t.x_dot);
    t.tn.noalias() = t.J.transpose().lazyProduct(t.p);
    t.u.noalias() = t.M_inv.lazyProduct(t.tn);
    t.tn2.noalias() = t.J_dot.transpose().lazyProduct(t.p);
    if (!light()) {
      t.tn2.noalias() -= t.C.lazyProduct(t.u);
      t.tn2.noalias() -= t.C.transpose().lazyProduct(t.u);
    } else {
      mdot_times(t.u, t.tn);             // Ṁ u = (C + Cᵀ) u, without C
      t.tn2 -= t.tn;
    }
    t.tm.noalias() = t.J_dot.lazyProduct(t.u);
    t.tm.noalias() += t.JMinv.lazyProduct(t.tn2);
    t.lamdot_xdot.noalias() = t.Lam.lazyProduct(t.tm);
    t.lamdot_xdot = -t.lamdot_xdot;
  }

  WorldDynamics sweep;
  // scratch of mdot_times (per joint)
  using Vector6 = Eigen::Matrix<double, 6, 1>;   // a motion or force (linear, angular)
  std::vector<Vector6, Eigen::aligned_allocator<Vector6>> w, wd, fa, fb;

  // q as n joint angles: the tangent vector from the neutral configuration.
  void angles(const VectorXd& q, VectorXd& out) const {
    pinocchio::difference(model, q_neutral, q, out);
  }
};

// τ = Jᵀ F + Nᵀ τ0, Nᵀ = I - Jᵀ J̄ᵀ (no posture when ``posture`` is null).
inline void joint_torque(const Terms& t, const VectorXd& force, const VectorXd* posture,
                         VectorXd& tau, VectorXd& scratch_m) {
  tau.noalias() = t.J.transpose().lazyProduct(force);
  if (posture != nullptr) {
    tau += *posture;
    scratch_m.noalias() = t.force_map.lazyProduct((*posture));
    tau.noalias() -= t.J.transpose().lazyProduct(scratch_m);
  }
}

// U(τ) of eq. (2).
inline void saturate(const VectorXd& tau, const VectorXd& limit, VectorXd& out) {
  out = tau.cwiseMax(-limit).cwiseMin(limit);
}

}  // namespace udetask
