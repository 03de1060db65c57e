// The typed seam between Python and the engine: every law's, the posture's, the plant's and
// the loop's constants as one struct each, bound to Python with one attribute per field
// (module.cpp).  Python fills them from the validated config (each controller's
// ``compiled_parameters``, udetask.sim.compiled); tests check every field against the
// controller's pydantic ``Params`` (tests/test_sim_seam.py).  Nothing crosses as a string key.
//
// A field not set keeps a value that check() refuses (NaN, or an empty vector), so a
// parameter Python forgot is an error naming it, never a silent default.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "terms.hpp"

namespace udetask {

constexpr double UNSET = std::numeric_limits<double>::quiet_NaN();

// One named field's check: refused with "<Struct>.<field> ..." (nanobind raises ValueError).
inline void require(bool ok, const std::string& where, const std::string& what) {
  if (!ok) throw std::invalid_argument(where + " " + what);
}
inline void require_number(double x, const std::string& where) {
  require(std::isfinite(x), where, "is not set (or not finite)");
}
inline void require_size(const VectorXd& v, Eigen::Index size, const std::string& where) {
  require(v.size() == size, where,
          "has " + std::to_string(v.size()) + " entries, needs " + std::to_string(size));
  require(v.allFinite(), where, "is not finite");
}

// The declared state and signal blocks of the Python class (udetask.controllers.base.Layout)
// and U_m of eq. (2).
struct LawLayout {
  std::vector<int> state_offsets, signal_offsets;
  int state_size = -1, signal_size = -1;
  VectorXd torque_limit;

  void check(int n) const {
    require(state_size >= 0, "LawLayout.state_size", "is not set");
    require(signal_size >= 0, "LawLayout.signal_size", "is not set");
    for (int o : state_offsets)
      require(o >= 0 && o <= state_size, "LawLayout.state_offsets", "point outside the state");
    for (int o : signal_offsets)
      require(o >= 0 && o <= signal_size, "LawLayout.signal_offsets",
              "point outside the signals");
    require_size(torque_limit, n, "LawLayout.torque_limit");
  }
};

// UDE-based backstepping (udetask.controllers.ude.UDEController.Params; eqs. 7-43).
struct UDEParams {
  VectorXd c1, c2, inv_T;          // per task axis; inv_T = 1 / T of the UDE filter (eq. 25)
  double K = UNSET;                // the NSDF's K (eq. 8)
  double robust = UNSET;           // the robust term's gain (eq. 34)
  double sign = UNSET;             // +1: the consistent μ2 sign, -1: the printed one
  bool literal = false;            // the commanded-torque UDE (eq. 36 as printed)

  void check(int m) const {
    require_size(c1, m, "UDEParams.c1");
    require_size(c2, m, "UDEParams.c2");
    require_size(inv_T, m, "UDEParams.inv_T");
    require_number(K, "UDEParams.K");
    require_number(robust, "UDEParams.robust");
    require(sign == 1.0 || sign == -1.0, "UDEParams.sign", "must be +1 or -1");
  }
};

// The adaptive RBF-NN baseline (udetask.controllers.adaptive_nn.AdaptiveNNController.Params).
struct AdaptiveNNParams {
  VectorXd K1, K2, P1, P2, L_inv, Mx_bar, Mx_bar_inv, input_scale;   // per task axis
  MatrixXd centers;                // nodes x 2m, the RBF centres
  double inv_width2 = UNSET, inv_norm4 = UNSET, Gamma1 = UNSET, Gamma2 = UNSET;
  double delta1 = UNSET, delta2 = UNSET, lambda_tau = UNSET, lambda1 = UNSET;
  double lambda2 = UNSET, beta = UNSET;

  void check(int m) const {
    const char* names[] = {"K1", "K2", "P1", "P2", "L_inv", "Mx_bar", "Mx_bar_inv",
                           "input_scale"};
    const VectorXd* vectors[] = {&K1, &K2, &P1, &P2, &L_inv, &Mx_bar, &Mx_bar_inv,
                                 &input_scale};
    for (int i = 0; i < 8; ++i)
      require_size(*vectors[i], i == 7 ? 2 * m : m,   // input_scale: (x, ẋ)
                   std::string("AdaptiveNNParams.") + names[i]);
    require(centers.rows() > 0 && centers.cols() == 2 * m && centers.allFinite(),
            "AdaptiveNNParams.centers", "must be a finite (nodes, 2 m) matrix");
    const double numbers[] = {inv_width2, inv_norm4, Gamma1, Gamma2, delta1, delta2,
                              lambda_tau, lambda1, lambda2, beta};
    const char* number_names[] = {"inv_width2", "inv_norm4", "Gamma1", "Gamma2", "delta1",
                                  "delta2", "lambda_tau", "lambda1", "lambda2", "beta"};
    for (int i = 0; i < 10; ++i)
      require_number(numbers[i], std::string("AdaptiveNNParams.") + number_names[i]);
  }
};

// The IDCSMC baseline (udetask.controllers.idcsmc.IDCSMCController.Params).
struct IDCSMCParams {
  VectorXd Kp, Kd, Ks;             // per task axis
  double k1 = UNSET, inv_eps = UNSET;

  void check(int m) const {
    require_size(Kp, m, "IDCSMCParams.Kp");
    require_size(Kd, m, "IDCSMCParams.Kd");
    require_size(Ks, m, "IDCSMCParams.Ks");
    require_number(k1, "IDCSMCParams.k1");
    require_number(inv_eps, "IDCSMCParams.inv_eps");
  }
};

// The true arm's kind and constants (udetask.plant): scaled terms, a perturbed model (the
// model itself crosses as a pinocchio.Model), MuJoCo through its C API, or a Python plant.
enum class PlantKind { SCALED, INERTIAL, MUJOCO, PYTHON };

// A MuJoCo plant (udetask.plant.mujoco.MujocoPlant) as the engine drives it: the addresses
// of mj_forward in the `mujoco` wheel's libmujoco, of the plant's mjModel and mjData and of
// the mjData arrays it writes and reads (the Python plant object owns them and is kept alive
// by the loop), and per joint of the arm: its configuration index in q, whether it is
// continuous ((cos, sin) in q), its qpos address and its dof address in MuJoCo's model.
struct MujocoHandles {
  std::uintptr_t forward = 0, model = 0, data = 0;
  std::uintptr_t qpos = 0, qvel = 0, qacc = 0, qfrc_applied = 0;
  std::vector<int> angle_q, continuous, qposadr, dofadr;
  int mujoco_nq = -1, mujoco_nv = -1;   // the sizes of MuJoCo's qpos and qvel
  int config_nq = -1;                   // the size of the arm's configuration q

  void check(int n) const {
    require(forward && model && data && qpos && qvel && qacc && qfrc_applied,
            "PlantParams.mujoco", "needs every address (mj_forward, mjModel, mjData, arrays)");
    const auto sized = [n](const std::vector<int>& v) { return static_cast<int>(v.size()) == n; };
    require(sized(angle_q) && sized(continuous) && sized(qposadr) && sized(dofadr),
            "PlantParams.mujoco", "needs one index of each kind per joint");
    for (int j = 0; j < n; ++j) {   // every index inside the arrays it addresses
      require(qposadr[j] >= 0 && qposadr[j] < mujoco_nq, "PlantParams.mujoco.qposadr",
              "points outside MuJoCo's qpos");
      require(dofadr[j] >= 0 && dofadr[j] < mujoco_nv, "PlantParams.mujoco.dofadr",
              "points outside MuJoCo's qvel");
      require(angle_q[j] >= 0 && angle_q[j] + (continuous[j] ? 1 : 0) < config_nq,
              "PlantParams.mujoco.angle_q", "points outside the arm's configuration");
    }
  }
};

struct PlantParams {
  PlantKind kind = PlantKind::SCALED;
  VectorXd torque_limit;                              // U_m of eq. (2)
  double inertia = 1.0, coriolis = 1.0, gravity = 1.0;   // SCALED: the paper's factors
  // joint friction τ_f = b q̇ + f_c tanh(q̇ / v_s) (udetask.plant.base.Friction)
  bool friction = false;
  VectorXd viscous, coulomb, smoothing;
  // first-order actuators τ̇_a = clip((U(τ) - τ_a) / T_a, -R, R)
  bool actuator = false;
  double time_constant = UNSET;
  bool rate_limited = false;
  VectorXd rate_limit;
  MujocoHandles mujoco;                               // MUJOCO

  void check(int n) const {
    require_size(torque_limit, n, "PlantParams.torque_limit");
    if (kind == PlantKind::MUJOCO) mujoco.check(n);
    if (kind == PlantKind::SCALED) {
      require_number(inertia, "PlantParams.inertia");
      require_number(coriolis, "PlantParams.coriolis");
      require_number(gravity, "PlantParams.gravity");
    }
    if (friction) {
      require_size(viscous, n, "PlantParams.viscous");
      require_size(coulomb, n, "PlantParams.coulomb");
      require_size(smoothing, n, "PlantParams.smoothing");
    }
    if (actuator) {
      require(std::isfinite(time_constant) && time_constant > 0,
              "PlantParams.time_constant", "must be a positive number");
      if (rate_limited) require_size(rate_limit, n, "PlantParams.rate_limit");
    }
  }
};

}  // namespace udetask
