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
    const Motion minus_gravity = -model.gravity;
    data.oa[0].setZero();
    for (JointIndex i = 1; i < nj; ++i) {        // root to leaves: a_i, I_i and body wrenches
      const JointIndex parent = model.parents[i];
      const int iv = model.idx_vs[i], nv = model.nvs[i];
      Motion a = data.oa[parent];
      for (int k = 0; k < nv; ++k) a += Motion(data.dJ.col(iv + k)) * v[iv + k];
      data.oa[i] = a;
      const Inertia I = data.oMi[i].act(model.inertias[i]);
      data.oinertias[i] = I;
      data.oYcrb[i] = I;
      const Motion& vi = data.ov[i];
      fc[i] = I * a + vi.cross(I * vi);
      fg[i] = I * minus_gravity;
    }
    for (JointIndex i = nj - 1; i > 0; --i) {    // leaves to root: composites and projections
      const JointIndex parent = model.parents[i];
      const int iv = model.idx_vs[i], nv = model.nvs[i], sub = data.nvSubtree[i];
      for (int k = 0; k < nv; ++k) {
        const Motion s(data.J.col(iv + k));
        data.Ag.col(iv + k) = (data.oYcrb[i] * s).toVector();
        coriolis[iv + k] = s.dot(fc[i]);
        data.g[iv + k] = s.dot(fg[i]);
      }
      if (nv == 1) {   // one row of M: 6-vector dot products (most joints)
        const Eigen::Matrix<double, 6, 1> s = data.J.col(iv);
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
  std::vector<Force, Eigen::aligned_allocator<Force>> fc, fg;   // subtree wrenches
};

}  // namespace udetask
