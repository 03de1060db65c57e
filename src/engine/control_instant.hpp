// One control instant of sampled-data control, as an object a user's loop calls at its own
// rate (udetask.controller; the sampled-data mode of closed_loop.hpp, step for step):
//
//   at t_k, from the measured (q_k, q̇_k):   terms at (q_k, q̇_k), the law on them with the
//   reference row at t_k (and the posture τ0 on the same terms):  τ_k, ż_k = h(z_k, x_k, U_k)
//   z_{k+1} = z_k + period · ż_k                                      (forward Euler)
//
// U_k is the applied torque the laws read (the auxiliary systems' Δu = U_k - τ_k of eqs. 21,
// 36, the UDE's input J^{+T} U_k of eq. 25): U(τ_k) of eq. (2) by default, as the simulation
// assumes.  When the next call gives ``applied`` (what the drive really applied over
// [t_k, t_{k+1})), z_{k+1} is recomputed first with U_k = applied, from the last instant's
// terms, reference row and z_k (kept for that), so the correction costs one law evaluation.
//
// Free of Python: the law is any udetask::Law (a Python plugin law comes in through the
// binding's PythonLaw).  Every buffer is sized in the constructor; step() does not allocate.
#pragma once

#include <cmath>
#include <limits>
#include <memory>
#include <utility>
#include <vector>

#include "law.hpp"
#include "posture.hpp"
#include "terms.hpp"

namespace udetask {

// What step() and reset() answer; ``bad_index`` names the entry of a bad input (the axis of
// a crossed barrier).  The sizes, the law's stops (a singular matrix, a barrier, a Python
// plugin's stop) are the binding's codes (module.cpp), which catches them.
enum StepCode {
  STEP_OK = 0, STEP_NOT_RESET, STEP_TIME_NOT_FINITE, STEP_TIME_BACKWARDS, STEP_Q_NOT_FINITE,
  STEP_DQ_NOT_FINITE, STEP_APPLIED_NOT_FINITE, STEP_Q_SIZE, STEP_DQ_SIZE, STEP_APPLIED_SIZE,
  STEP_OUT_SIZE, STEP_SINGULAR, STEP_BARRIER, STEP_PLUGIN_BARRIER, STEP_PLUGIN_LINALG,
  // the stops a simulated run makes at a step, made at the measured state (the state is then
  // unchanged): σ_min(J) below singular_threshold, the output outside its box for a law that
  // needs it inside (bad_index the axis, bad_value y), a non-finite torque or next state z
  // from the law (bad_index the entry)
  STEP_SINGULAR_JACOBIAN, STEP_OUTSIDE_BOX, STEP_TAU_NOT_FINITE, STEP_STATE_NOT_FINITE,
  // a measured |q̇_i| beyond max_velocity, a commanded |τ_i| beyond max_torque (the run's
  // divergence bounds; bad_index the joint, bad_value the number)
  STEP_TOO_FAST, STEP_TAU_TOO_LARGE
};

class ControlInstant {
 public:
  bool busy = false;   // step() is running (set by the binding, with the GIL held)
  ControlInstant(Arm arm_, std::unique_ptr<Law> law_, Posture posture_, double period_)
      : period(period_), arm(std::move(arm_)), law(std::move(law_)),
        posture(std::move(posture_)) {
    n = arm.n();
    m = arm.m();
    nq = arm.model.nq;
    // the Coriolis matrix itself for a law that reads it (a Python law: TaskTerms.C)
    arm.coriolis_matrix = law->reads_coriolis_matrix();
    nz = law->state_size;
    ns = law->signal_size;
    for (auto& t : terms) {
      t.resize(n, m);
      t.q.setZero(nq);
    }
    posture.resize(n);
    law->resize(out);
    law->resize(scratch);
    config.setZero(nq);
    angles.setZero(n);
    velocity.setZero(n);
    applied.setZero(n);
    z.setZero(nz); z_last.setZero(nz); z_work.setZero(nz); z_next.setZero(nz);
    q_last.setZero(n); v_last.setZero(n);
    ref_last.assign(9 * static_cast<size_t>(m), 0.0);
  }

  int n = 0, m = 0, nq = 0, nz = 0, ns = 0;
  double period;
  int bad_index = 0;           // the entry of the input a step code names
  double bad_value = 0.0;      // a crossed barrier's value (the binding sets both)
  // the run's step checks (udetask.sim.loop): σ_min(J) below it is singular; with
  // ``feasible_output`` (the law's needs_feasible_output) the output must be inside its box
  double singular_threshold = 0.0;
  bool feasible_output = false;
  double max_velocity = std::numeric_limits<double>::infinity();
  double max_torque = std::numeric_limits<double>::infinity();
  // the first instant whose terms used the damped inverse (t < 0: none yet) and its σ_min
  double damped_t = -1.0, damped_sigma = 0.0;
  // the controller's state: z for the next instant, and the last instant's measurement,
  // reference row and z (for a tau_applied correction); t_last: the last instant (t0 after
  // reset)
  VectorXd z, z_last, q_last, v_last;
  std::vector<double> ref_last;
  double t_last = 0.0;
  bool started = false, have_last = false;

  const Output& output() const { return out; }   // τ, U(τ), ż and the signals of the last step

  // z(t0) from the first measurement: the law's initial state at the terms of (q0, q̇0),
  // q0 as n joint angles (rad; m for prismatic joints).  Throws SingularMatrix.
  void reset(double t0, const double* q0, const double* v0) {
    evaluate(q0, v0, terms[current]);
    law->initial_state(terms[current], z);
    start(t0);
  }

  // reset() with a z0 given (a Python law's own initial state).
  void reset_with(double t0, const VectorXd& z0) {
    z = z0;
    start(t0);
  }

  // After a checkpoint is restored: the last instant's terms are evaluated again if needed.
  void restored() { last_terms_valid = false; }

  // The checks of one call: a code and bad_index (STEP_OK when the inputs can be used).
  int check(double t, const double* q, const double* v, const double* tau_applied) {
    if (!started) return STEP_NOT_RESET;
    if (!std::isfinite(t)) return STEP_TIME_NOT_FINITE;
    if (have_last ? !(t > t_last) : !(t >= t_last)) return STEP_TIME_BACKWARDS;
    if (!finite(q, n)) return STEP_Q_NOT_FINITE;
    if (!finite(v, n)) return STEP_DQ_NOT_FINITE;
    if (tau_applied != nullptr && !finite(tau_applied, n)) return STEP_APPLIED_NOT_FINITE;
    return STEP_OK;
  }

  // One control instant at t from the measured joint angles q and velocities v (n each)
  // with the reference row ``ref`` (9 x m, row-major) at t; ``tau_applied`` (n, or null):
  // what was applied since the last instant.  Writes τ into ``tau`` (n) and returns a
  // StepCode; throws SingularMatrix and BarrierCrossed (the state is then unchanged).
  int step(double t, const double* q, const double* v, const double* ref,
           const double* tau_applied, double* tau) {
    const int code = check(t, q, v, tau_applied);
    if (code != STEP_OK) return code;
    z_work = z;
    if (tau_applied != nullptr && have_last) {   // z_{k+1} = z_k + period h(z_k, x_k, U_k)
      Terms& last = terms[1 - current];
      if (!last_terms_valid) {
        evaluate(q_last.data(), v_last.data(), last);
        last_terms_valid = true;
      }
      applied = Eigen::Map<const VectorXd>(tau_applied, n);
      struct Reset {   // the override never outlives this block, even when the law throws
        Law& l;
        ~Reset() { l.applied_override = nullptr; }
      } reset_override{*law};
      law->applied_override = &applied;
      law->time = t_last;
      law->want_signals = false;
      law->compute(last, ref_last.data(), z_last, posture_torque(last), scratch);
      z_work = z_last + period * scratch.zdot;
    }
    for (int i = 0; i < n; ++i)
      if (std::abs(v[i]) > max_velocity) {
        bad_index = i;
        bad_value = v[i];
        return STEP_TOO_FAST;
      }
    Terms& now = terms[current];
    evaluate(q, v, now);
    if (now.sigma < singular_threshold) {
      bad_value = now.sigma;
      return STEP_SINGULAR_JACOBIAN;
    }
    if (feasible_output)
      for (int i = 0; i < m; ++i)
        if (now.x[i] < -ref[LOWER * m + i] || now.x[i] > ref[UPPER * m + i]) {
          bad_index = i;
          bad_value = now.x[i];
          return STEP_OUTSIDE_BOX;
        }
    law->time = t;
    law->want_signals = true;
    law->compute(now, ref, z_work, posture_torque(now), out);
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(out.tau[i])) {
        bad_index = i;
        return STEP_TAU_NOT_FINITE;
      }
    for (int i = 0; i < n; ++i)
      if (std::abs(out.tau[i]) > max_torque) {
        bad_index = i;
        bad_value = out.tau[i];
        return STEP_TAU_TOO_LARGE;
      }
    z_next = z_work + period * out.zdot;
    for (int i = 0; i < nz; ++i)
      if (!std::isfinite(z_next[i])) {
        bad_index = i;
        return STEP_STATE_NOT_FINITE;
      }
    if (now.damped && damped_t < 0) {
      damped_t = t;
      damped_sigma = now.sigma;
    }
    // commit: nothing above changed the state
    z_last = z_work;
    z = z_next;
    q_last = Eigen::Map<const VectorXd>(q, n);
    v_last = Eigen::Map<const VectorXd>(v, n);
    std::copy(ref, ref + 9 * m, ref_last.begin());
    t_last = t;
    have_last = true;
    current = 1 - current;
    last_terms_valid = true;
    std::copy(out.tau.data(), out.tau.data() + n, tau);
    return STEP_OK;
  }

 private:
  Arm arm;
  std::unique_ptr<Law> law;
  Posture posture;
  Terms terms[2];          // this instant's and the last instant's terms, alternating
  int current = 0;
  bool last_terms_valid = false;
  Output out, scratch;
  VectorXd config, angles, velocity, applied, z_work, z_next;

  void start(double t0) {
    damped_t = -1.0;
    t_last = t0;
    started = true;
    have_last = false;
    last_terms_valid = false;
  }

  bool finite(const double* x, int size) {   // else bad_index is the first non-finite entry
    for (int i = 0; i < size; ++i)
      if (!std::isfinite(x[i])) {
        bad_index = i;
        return false;
      }
    return true;
  }

  // the terms at joint angles q (n) and velocities v: q → configuration (Robot.configuration)
  void evaluate(const double* q, const double* v, Terms& t) {
    angles = Eigen::Map<const VectorXd>(q, n);
    pinocchio::integrate(arm.model, arm.q_neutral, angles, config);
    velocity = Eigen::Map<const VectorXd>(v, n);
    arm.evaluate(config, velocity, t);
  }

  const VectorXd* posture_torque(const Terms& t) {
    if (!posture.active || n == m) return nullptr;
    return &posture.torque(arm, t);
  }
};

}  // namespace udetask
