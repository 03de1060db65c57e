// What every compiled control law gives the loop: τ, ż and the flat signal vector, with the
// state and signal block offsets of the Python class's declared layout.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "seam.hpp"
#include "terms.hpp"

namespace udetask {

// Rows of a tabulated reference sample (udetask.references): (9, m) row-major.
enum RefRow { YD, YD_DOT, YD_DDOT, LOWER, LOWER_DOT, LOWER_DDOT, UPPER, UPPER_DOT, UPPER_DDOT };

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
  Law(const LawLayout& layout, int n_, int m_) : n(n_), m(m_) {
    layout.check(n);
    so = layout.state_offsets;
    go = layout.signal_offsets;
    state_size = layout.state_size;
    signal_size = layout.signal_size;
    limit = layout.torque_limit;
  }
  virtual ~Law() = default;
  virtual void initial_state(const Terms& t, VectorXd& z) { z.setZero(state_size); }
  virtual void compute(const Terms& t, const double* ref, const VectorXd& z,
                       const VectorXd* posture, Output& out) = 0;
  // Whether the law reads the Coriolis matrix C itself (Terms.C); the built-in laws read only
  // C q̇ and Λ̇ẋ, which the terms give without forming C.
  virtual bool reads_coriolis_matrix() const { return false; }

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
