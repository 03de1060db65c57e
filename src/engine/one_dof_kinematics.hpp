// The joints' placements, velocities, Jacobians and their time variation in the world frame
// (what Pinocchio's computeJointJacobiansTimeVariation leaves in data.oMi, data.ov, data.J,
// data.dJ and world_dynamics.hpp's sweep reads), for a model whose every joint has one degree
// of freedom: revolute (bounded or continuous, about any axis) or prismatic (along any axis),
// in a chain or a tree: every arm a URDF of revolute, continuous and prismatic joints gives.
// One pass from the root, with each joint's kind and axis resolved once at construction
// instead of Pinocchio's per-joint dispatch and its local-frame velocities (data.v, data.liMi,
// which nothing downstream reads): for joint i with parent λ, placement (R_p, p_p) in its
// parent and axis a in its own frame,
//   A = R_λ R_p,  oMi = (A R_a(θ), p_λ + R_λ p_p [+ A a d for a prismatic joint]),
//   S_i = (p_i × A a, A a) revolute, (A a, 0) prismatic   (a motion at the world origin),
//   v_i = v_λ + S_i q̇_i,  J_i = S_i,  J̇_i = v_i × S_i,
// with R_a(θ) the rotation of θ about a (cos θ, sin θ read from q for a continuous joint).
// Checked against Pinocchio's pass through the terms it feeds (tests/test_engine_terms.py).
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>

namespace udetask {

class OneDofKinematics {
 public:
  // Whether every joint of ``model`` is one this pass computes (any other joint, a mimic
  // joint included, leaves the model to Pinocchio's pass).
  static bool applies(const pinocchio::Model& model) {
    if (model.nv == 0) return false;
    for (pinocchio::JointIndex i = 1; i < static_cast<pinocchio::JointIndex>(model.njoints);
         ++i)
      if (kind_of(model.joints[i].shortname()) < 0) return false;
    return true;
  }

  OneDofKinematics() = default;
  // Each joint's kind, axis, parent and placement, the axis read from Pinocchio's own motion
  // subspace at the neutral configuration (so an axis means what Pinocchio means by it).
  explicit OneDofKinematics(const pinocchio::Model& model) {
    pinocchio::Data data(model);
    pinocchio::computeJointJacobians(model, data, pinocchio::neutral(model));
    for (pinocchio::JointIndex i = 1; i < static_cast<pinocchio::JointIndex>(model.njoints);
         ++i) {
      Joint j;
      j.kind = kind_of(model.joints[i].shortname());
      j.iq = model.idx_qs[i];
      j.iv = model.idx_vs[i];
      j.parent = model.parents[i];
      j.R = model.jointPlacements[i].rotation();
      j.p = model.jointPlacements[i].translation();
      const pinocchio::Motion S =
          data.oMi[i].actInv(pinocchio::Motion(data.J.col(j.iv)));   // the local subspace
      j.dir = j.kind == PRISMATIC ? S.linear() : S.angular();
      for (int a = 0; a < 3; ++a)
        if (j.dir[a] == 1.0 && j.dir[(a + 1) % 3] == 0.0 && j.dir[(a + 2) % 3] == 0.0)
          j.axis = a;
      joints.push_back(j);
    }
  }

  void compute(pinocchio::Data& data, const Eigen::VectorXd& q, const Eigen::VectorXd& v) const {
    using pinocchio::Motion;
    data.ov[0].setZero();
    for (size_t k = 0; k < joints.size(); ++k) {
      const Joint& j = joints[k];
      const size_t i = k + 1;
      Eigen::Matrix3d A;
      Eigen::Vector3d p;
      if (j.parent > 0) {
        const pinocchio::SE3& parent = data.oMi[j.parent];
        A.noalias() = parent.rotation() * j.R;
        p = parent.translation();
        p.noalias() += parent.rotation() * j.p;
      } else {
        A = j.R;
        p = j.p;
      }
      Eigen::Matrix3d& R = data.oMi[i].rotation();
      Eigen::Vector3d axis;   // the joint's axis in the world frame
      if (j.kind == PRISMATIC) {
        R = A;
        axis.noalias() = A * j.dir;
        p += q[j.iq] * axis;
      } else {
        const double c = j.kind == CONTINUOUS ? q[j.iq] : std::cos(q[j.iq]);
        const double s = j.kind == CONTINUOUS ? q[j.iq + 1] : std::sin(q[j.iq]);
        if (j.axis >= 0) {   // about x, y or z of the joint frame: two columns turn
          const int a = j.axis, b = (a + 1) % 3, e = (a + 2) % 3;
          R.col(a) = A.col(a);
          R.col(b) = c * A.col(b) + s * A.col(e);
          R.col(e) = c * A.col(e) - s * A.col(b);
          axis = A.col(a);
        } else {             // Rodrigues: c I + s [a]x + (1 - c) a aᵀ
          const Eigen::Vector3d& d = j.dir;
          Eigen::Matrix3d turn = (1.0 - c) * d * d.transpose();
          turn.diagonal().array() += c;
          turn(0, 1) -= s * d[2]; turn(1, 0) += s * d[2];
          turn(0, 2) += s * d[1]; turn(2, 0) -= s * d[1];
          turn(1, 2) -= s * d[0]; turn(2, 1) += s * d[0];
          R.noalias() = A * turn;
          axis.noalias() = A * d;
        }
      }
      data.oMi[i].translation() = p;
      Motion S;
      if (j.kind == PRISMATIC) {
        S.linear() = axis;
        S.angular().setZero();
      } else {
        S.angular() = axis;
        S.linear() = p.cross(axis);
      }
      Motion& vi = data.ov[i];
      vi = data.ov[j.parent];
      vi += S * v[j.iv];
      data.J.col(j.iv) = S.toVector();
      data.dJ.col(j.iv) = vi.cross(S).toVector();
    }
  }

 private:
  enum Kind { REVOLUTE = 0, CONTINUOUS = 1, PRISMATIC = 2 };
  struct Joint {
    int kind = REVOLUTE;
    int axis = -1;          // 0, 1, 2 when along x, y, z of the joint frame, else -1
    Eigen::Vector3d dir;    // the axis in the joint frame
    int iq = 0, iv = 0;
    pinocchio::JointIndex parent = 0;
    Eigen::Matrix3d R;      // the joint's placement in its parent
    Eigen::Vector3d p;
    EIGEN_MAKE_ALIGNED_OPERATOR_NEW
  };
  std::vector<Joint, Eigen::aligned_allocator<Joint>> joints;

  static int kind_of(const std::string& name) {
    for (const char* r : {"JointModelRX", "JointModelRY", "JointModelRZ",
                          "JointModelRevoluteUnaligned"})
      if (name == r) return REVOLUTE;
    for (const char* r : {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
                          "JointModelRevoluteUnboundedUnaligned"})
      if (name == r) return CONTINUOUS;
    for (const char* r : {"JointModelPX", "JointModelPY", "JointModelPZ",
                          "JointModelPrismaticUnaligned"})
      if (name == r) return PRISMATIC;
    return -1;
  }
};

}  // namespace udetask
