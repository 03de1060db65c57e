// M₀, G₀ and C₀ q̇ of the nominal model (eq. (1) of the paper without its Δ terms) from one
// kinematic pass: Pinocchio's joint Jacobians and their time variation
// (computeJointJacobiansTimeVariation: oMi, ov, J, dJ in the world frame), then one sweep of
// udetask's own over the joints that reuses them, instead of three more Pinocchio passes that
// each recompute the kinematics (CRBA, gravity, RNEA).  In the world frame, with body i's
// spatial inertia I_i = oMi.act(model.inertias[i]), velocity v_i = Σ_{k ⪯ i} J_k q̇_k and
// velocity-product acceleration a_i = Σ_{k ⪯ i} J̇_k q̇_k (q̈ = 0):
//   M_kj = J_kᵀ (Σ_{i ⪰ j} I_i) J_j   for j in the subtree of k (composite-rigid-body, as
//          Pinocchio's crba with Convention::WORLD),
//   (C q̇)_k = J_kᵀ Σ_{i ⪰ k} (I_i a_i + v_i ×* I_i v_i)   (Newton-Euler, no gravity),
//   G_k = J_kᵀ Σ_{i ⪰ k} I_i (-g)                            (the gravity wrenches).
// Exact for joints whose motion subspace is constant in their own frame (Ṡ = 0: revolute,
// continuous, prismatic, fixed, free-flyer, planar, spherical, translation, helical: every
// joint a URDF can describe), where Pinocchio's J̇ = v_i × J is the whole time derivative;
// WorldDynamics::applies() says whether a model has only such joints (other models take
// Pinocchio's own passes, terms.hpp).  Checked against CRBA, computeGeneralizedGravity and
// RNEA at random states in tests/test_engine_terms.py.
#pragma once

#include <string>
#include <vector>

#include <pinocchio/multibody.hpp>

namespace udetask {

struct WorldDynamics {
  using Motion = pinocchio::Motion;
  using Force = pinocchio::Force;
  using Inertia = pinocchio::Inertia;

  // True when every joint of ``model`` has a constant motion subspace in its own frame and
  // none mimics another (the sweep's premise above).
  static bool applies(const pinocchio::Model& model) {
    if (model.nv == 0) return false;
    for (pinocchio::JointIndex i = 1; i < static_cast<pinocchio::JointIndex>(model.njoints);
         ++i) {
      const std::string name = model.joints[i].shortname();
      static const char* constant_subspace[] = {
          "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
          "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
          "JointModelRevoluteUnboundedUnaligned", "JointModelPX", "JointModelPY",
          "JointModelPZ", "JointModelPrismaticUnaligned", "JointModelFreeFlyer",
          "JointModelPlanar", "JointModelSpherical", "JointModelTranslation",
          "JointModelHX", "JointModelHY", "JointModelHZ", "JointModelHelicalUnaligned"};
      bool known = false;
      for (const char* k : constant_subspace) known = known || name == k;
      if (!known) return false;
    }
    return true;
  }

  // From data.oMi, data.ov, data.J, data.dJ of computeJointJacobiansTimeVariation(q, v):
  // the upper triangle of data.M, data.g (G) and ``coriolis`` (C q̇); data.oinertias[i] holds
  // I_i afterwards (Arm::mdot_times reads it).  Uses data.oa, data.oYcrb, data.Ag as scratch.
  void compute(const pinocchio::Model& model, pinocchio::Data& data, const Eigen::VectorXd& v,
               Eigen::VectorXd& coriolis) {
    using pinocchio::JointIndex;
    const auto nj = static_cast<JointIndex>(model.njoints);
    fc.resize(nj);
    fg.resize(nj);
    coriolis.resize(model.nv);
    const Vector3 g_lin = -model.gravity.linear(), g_ang = -model.gravity.angular();
    data.oa[0].setZero();
    for (JointIndex i = 1; i < nj; ++i) {        // root to leaves: a_i, I_i and body wrenches
      const JointIndex parent = model.parents[i];
      const int iv = model.idx_vs[i], nv = model.nvs[i];
      Vector6 a = data.oa[parent].toVector();
      for (int k = 0; k < nv; ++k) a.noalias() += data.dJ.col(iv + k) * v[iv + k];
      data.oa[i] = Motion(a);
      const Inertia I = data.oMi[i].act(model.inertias[i]);
      data.oinertias[i] = I;
      data.oYcrb[i] = I;
      const Vector3& vl = data.ov[i].linear();
      const Vector3& va = data.ov[i].angular();
      Vector3 ia_lin, ia_ang, iv_lin, iv_ang;
      times(I, a.head<3>(), a.tail<3>(), ia_lin, ia_ang);     // I a
      times(I, vl, va, iv_lin, iv_ang);                      // I v
      fc[i] << ia_lin + va.cross(iv_lin), ia_ang + (va.cross(iv_ang) + vl.cross(iv_lin));
      Vector3 weight_lin, weight_ang;
      times(I, g_lin, g_ang, weight_lin, weight_ang);        // I (-g)
      fg[i] << weight_lin, weight_ang;
    }
    for (JointIndex i = nj - 1; i > 0; --i) {    // leaves to root: composites and projections
      const JointIndex parent = model.parents[i];
      const int iv = model.idx_vs[i], nv = model.nvs[i], sub = data.nvSubtree[i];
      const Inertia& composite = data.oYcrb[i];
      for (int k = 0; k < nv; ++k) {
        const auto s = data.J.col(iv + k);
        Vector3 f_lin, f_ang;
        times(composite, s.head<3>(), s.tail<3>(), f_lin, f_ang);
        data.Ag.col(iv + k) << f_lin, f_ang;
        coriolis[iv + k] = s.dot(fc[i]);
        data.g[iv + k] = s.dot(fg[i]);
      }
      if (nv == 1) {   // one row of M: 6-vector dot products (most joints)
        const Vector6 s = data.J.col(iv);
        for (int c = iv; c < iv + sub; ++c) data.M(iv, c) = s.dot(data.Ag.col(c));
      } else {
        data.M.block(iv, iv, nv, sub).noalias() =
            data.J.middleCols(iv, nv).transpose() * data.Ag.middleCols(iv, sub);
      }
      if (parent > 0) {
        data.oYcrb[parent] += data.oYcrb[i];
        fc[parent] += fc[i];
        fg[parent] += fg[i];
      }
    }
  }

 private:
  using Vector3 = Eigen::Vector3d;
  using Vector6 = Eigen::Matrix<double, 6, 1>;   // a motion or force (linear, angular)
  std::vector<Vector6, Eigen::aligned_allocator<Vector6>> fc, fg;   // subtree wrenches

  // f = I m for a spatial inertia and a motion (linear, angular), Pinocchio's formula on
  // 3-vectors (its Motion and Force types cost twice as much here):
  //   f_lin = mass (m_lin - c × m_ang),  f_ang = I_c m_ang + c × f_lin
  template <class Lin, class Ang>
  static void times(const Inertia& I, const Lin& m_lin, const Ang& m_ang, Vector3& f_lin,
                    Vector3& f_ang) {
    f_lin = I.mass() * (m_lin - I.lever().cross(m_ang));
    f_ang = I.inertia() * m_ang + I.lever().cross(f_lin);
  }
};

}  // namespace udetask
