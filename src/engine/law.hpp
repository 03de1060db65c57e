// What every compiled control law gives the loop: τ, ż and the flat signal vector, with the
// state and signal block offsets of the Python class's declared layout.
#pragma once

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "terms.hpp"

namespace udetask {

using Params = std::map<std::string, std::vector<double>>;

// Rows of a tabulated reference sample (udetask.references): (9, m) row-major.
enum RefRow { YD, YD_DOT, YD_DDOT, LOWER, LOWER_DOT, LOWER_DDOT, UPPER, UPPER_DOT, UPPER_DDOT };

inline const std::vector<double>& entry(const Params& p, const std::string& key) {
  auto it = p.find(key);
  if (it == p.end()) throw std::invalid_argument("missing engine parameter " + key);
  return it->second;
}
inline VectorXd vec(const Params& p, const std::string& key) {
  const auto& v = entry(p, key);
  return Eigen::Map<const VectorXd>(v.data(), static_cast<Eigen::Index>(v.size()));
}
inline double num(const Params& p, const std::string& key) { return entry(p, key).at(0); }
inline std::vector<int> ints(const Params& p, const std::string& key) {
  const auto& v = entry(p, key);
  return std::vector<int>(v.begin(), v.end());
}

// A barrier of the law was crossed (the Python law raises BarrierBroken).
struct BarrierCrossed {
  int axis;
  double value;
};

struct Output {
  VectorXd tau, applied, zdot, sig;
};

class Law {
 public:
  Law(const Params& p, int n_, int m_) : n(n_), m(m_) {
    so = ints(p, "state_offsets");
    go = ints(p, "signal_offsets");
    state_size = static_cast<int>(num(p, "state_size"));
    signal_size = static_cast<int>(num(p, "signal_size"));
    limit = vec(p, "torque_limit");
  }
  virtual ~Law() = default;
  virtual void initial_state(const Terms& t, VectorXd& z) { z.setZero(state_size); }
  virtual void compute(const Terms& t, const double* ref, const VectorXd& z,
                       const VectorXd* posture, Output& out) = 0;

  void resize(Output& out) const {
    out.tau.setZero(n);
    out.applied.setZero(n);
    out.zdot.setZero(state_size);
    out.sig.setZero(signal_size);
  }

  int n, m, state_size = 0, signal_size = 0;
  // set by the loop before each compute(): the stage's time, and whether the signals are
  // wanted (at a step's start; Python laws compute them only then)
  double time = 0.0;
  bool want_signals = true;
  // what the drive really applied over the interval a control instant's forward-Euler step
  // covers (udetask.controller, tau_applied), or null: U(τ) of eq. (2).  Only the laws that
  // read the applied torque (the auxiliary systems' Δu, the UDE's input) use it.
  const VectorXd* applied_override = nullptr;

 protected:
  double R(const double* ref, int row, int i) const { return ref[row * m + i]; }
  // U(τ) of eq. (2), or the applied torque the caller gave (applied_override)
  void applied_torque(const VectorXd& tau, VectorXd& applied) const {
    if (applied_override != nullptr) applied = *applied_override;
    else saturate(tau, limit, applied);
  }
  std::vector<int> so, go;
  VectorXd limit;
};

}  // namespace udetask
