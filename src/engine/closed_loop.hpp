// The fixed-step RK4 loop of udetask/sim/loop.py, step for step: the per-step checks, the
// joint-limit counts, the accuracy monitor (one step against two half steps every
// ``check_every`` steps) and the log rows, over one block of steps per call.  The reference
// and τ_d come tabulated from Python on the half-step grid (and at the quarter steps of the
// accuracy checks); the messages of a stop are composed in Python from what is returned.
#pragma once

#include <chrono>
#include <limits>
#include <memory>

#include "controllers/adaptive_nn.hpp"
#include "controllers/idcsmc.hpp"
#include "controllers/ude.hpp"
#include "plants.hpp"
#include "posture.hpp"

namespace udetask {

enum Code {
  CONTINUE = 0, FINISHED, NON_FINITE, TOO_FAST, TOO_MUCH_TORQUE, SINGULAR, OUTSIDE_BOX,
  JOINT_LIMIT, INACCURATE, BARRIER, LINALG, INTERRUPTED
};

struct Settings {
  double dt = 1e-3, max_velocity = 1e3, max_torque = 1e7, singular_threshold = 1e-4;
  double accuracy_tolerance = 1e-5;
  long steps = 0, log_stride = 1, check_every = 100;
  bool strict = true;
  int on_joint_limit = 1;  // 0 ignore, 1 warn, 2 stop
};

struct Stats {
  VectorXd peak_commanded, peak_applied;
  std::vector<long> saturated_steps;
  long steps = 0;
  double limit_worst[4] = {0, 0, 0, 0};
  long limit_steps[2] = {0, 0};
  double max_local_error = 0.0, max_local_error_time = 0.0;
  // first occurrences (time < 0: none): damped inverse (t, σ); position and velocity limit
  // (t, joint, value); a non-stopping box violation (t, axis, y, -lower, upper)
  double damped[2] = {-1, 0};
  double position_limit[3] = {-1, 0, 0};
  double velocity_limit[3] = {-1, 0, 0};
  double violation[5] = {-1, 0, 0, 0, 0};
};

struct Stop {
  int code;
  std::vector<double> info;
};

class ClosedLoop {
 public:
  ClosedLoop(Arm arm_, std::unique_ptr<Law> law_, Posture posture_, Plant plant_,
             Settings settings_, VectorXd lower_, VectorXd upper_, VectorXd velocity_)
      : arm(std::move(arm_)), law(std::move(law_)), posture(std::move(posture_)),
        plant(std::move(plant_)), opt(settings_), lower(std::move(lower_)),
        upper(std::move(upper_)), vlimit(std::move(velocity_)) {
    n = arm.n();
    m = arm.m();
    terms.resize(n, m);
    posture.resize(n);
    law->resize(out);
    law->resize(stage_out);
    position_limited = (lower.array().isFinite()).any();
    limited = position_limited || (vlimit.array().isFinite()).any();
    angles.setZero(n);
    stats.peak_commanded.setZero(n);
    stats.peak_applied.setZero(n);
    stats.saturated_steps.assign(n, 0);
    a1.setZero(n); a.setZero(n); applied.setZero(n); lumped.setZero(n); Dx.setZero(m);
    const int nq = arm.model.nq;
    q.setZero(nq); qs.setZero(nq); q_new.setZero(nq); q_mid.setZero(nq); q_half.setZero(nq);
    dq.setZero(n); dv.setZero(n); v_mid.setZero(n);
    v.setZero(n); vs.setZero(n); v_new.setZero(n); v_half.setZero(n);
    const int nz = law->state_size;
    z.setZero(nz); zs.setZero(nz); z_new.setZero(nz); z_mid.setZero(nz); z_half.setZero(nz);
    for (auto& k : kv) k.setZero(n);
    for (auto& k : ka) k.setZero(n);
    for (auto& k : kz) k.setZero(nz);
    width = 1 + 2 * n + 4 * m + 2 * n + m + 1 + law->signal_size;
  }

  int n, m, width;
  Stats stats;
  VectorXd q, v, z;

  // z(0) given the arm's state and the reference at t = 0.
  VectorXd initial_state(const VectorXd& q0, const VectorXd& v0) {
    arm.evaluate(q0, v0, terms);
    VectorXd z0;
    law->initial_state(terms, z0);
    return z0;
  }

  // (q̈, ż) of the closed loop at one state (the step-size check's derivative).
  std::pair<VectorXd, VectorXd> derivative(const VectorXd& q_, const VectorXd& v_,
                                           const VectorXd& z_, const double* ref,
                                           const double* dist) {
    VectorXd acc(n);
    stage(q_, v_, z_, ref, dist, 0.0, acc, stage_out);
    return {acc, stage_out.zdot};
  }

  // Where a stage's time goes, in µs per call, each part repeated at one state: Pinocchio's
  // calls alone, the whole task-space evaluation (Pinocchio included), the control law, the
  // plant, and one whole stage (for benchmarks/run.py).
  std::vector<double> time_parts(const VectorXd& q_, const VectorXd& v_, const VectorXd& z_,
                                 const double* ref, const double* dist, int repeats) {
    using clock = std::chrono::steady_clock;
    auto us = [&](auto&& body) {
      const auto t0 = clock::now();
      for (int r = 0; r < repeats; ++r) body();
      return std::chrono::duration<double, std::micro>(clock::now() - t0).count() / repeats;
    };
    VectorXd acc(n);
    arm.evaluate(q_, v_, terms);
    std::vector<double> out;
    out.push_back(us([&] { arm.dynamics(q_, v_, terms); }));
    out.push_back(us([&] { arm.evaluate(q_, v_, terms); }));
    out.push_back(us([&] { law->compute(terms, ref, z_, posture_torque(), stage_out); }));
    out.push_back(us([&] { plant.respond(terms, stage_out.tau, dist, acc, applied); }));
    out.push_back(us([&] { stage(q_, v_, z_, ref, dist, 0.0, acc, stage_out); }));
    return out;
  }

  // Steps k_begin..k_last (inclusive) of the run; ``base`` is the step of the half-step
  // table's first row; ``quarter`` holds 5 rows per accuracy check in the range.  Log rows go
  // to ``log`` (width columns).  Returns the stop code and its details; ``rows`` the rows
  // written and ``k_end`` the last step handled.
  Stop advance(long k_begin, long k_last, long base, const double* ref_half,
               const double* dist_half, const double* ref_quarter, const double* dist_quarter,
               double* log, long rows_before, long interrupt_at, long& rows, long& k_end) {
    const double h = opt.dt, half = 0.5 * h;
    const int rs = 9 * m;
    rows = 0;
    long check = 0;
    long k = k_begin;
    try {
      for (; k <= k_last; ++k) {
        k_end = k;
        const bool logged = k % opt.log_stride == 0;
        const long i0 = 2 * (k - base);
        const double t = static_cast<double>(2 * k) * half;
        const double* ref0 = ref_half + i0 * rs;
        const double* d0 = dist_half + i0 * n;
        stage_time = t;
        arm.evaluate(q, v, terms);
        law->compute(terms, ref0, z, posture_torque(), out);
        plant.respond(terms, out.tau, d0, a1, applied);
        int idx = 0;
        const int code = step_checks(ref0, idx);
        if (code == NON_FINITE) {
          if (rows_before + rows == 0 && terms.x.allFinite())
            record(t, ref0, log, rows);
          k_end = k;
          return {NON_FINITE, {t, double(idx), 0.0}};
        }
        if (code == TOO_FAST || code == TOO_MUCH_TORQUE) {
          record(t, ref0, log, rows);
          return {code, {t, double(idx), code == TOO_FAST ? terms.v[idx] : out.tau[idx]}};
        }
        stats.steps += 1;
        if (terms.damped && stats.damped[0] < 0) {
          stats.damped[0] = t;
          stats.damped[1] = terms.sigma;
        }
        Stop stop{CONTINUE, {}};
        if (limited) stop = joint_limits(t);
        if (stop.code == CONTINUE) {
          if (terms.sigma < opt.singular_threshold) {
            stop = {SINGULAR, {t, terms.sigma}};
          } else if (code == OUTSIDE_BOX) {
            std::vector<double> info{t, double(idx), terms.x[idx], -ref0[LOWER * m + idx],
                                     ref0[UPPER * m + idx]};
            if (opt.strict) stop = {OUTSIDE_BOX, info};
            if (stats.violation[0] < 0)
              for (int j = 0; j < 5; ++j) stats.violation[j] = info[j];
          }
        }
        if (stop.code == CONTINUE && k == interrupt_at) stop = {INTERRUPTED, {t}};
        if (logged || stop.code != CONTINUE) record(t, ref0, log, rows);
        if (stop.code != CONTINUE) return stop;
        if (k == opt.steps) return {FINISHED, {t}};
        // k1 = (q̇, q̈, ż) at the step's start
        kv[0] = v;
        ka[0] = a1;
        kz[0] = out.zdot;
        const bool checked = k % opt.check_every == 0;
        if (checked) {  // two half steps from the same state (Richardson estimate)
          const double* rq = ref_quarter + 5 * check * rs;
          const double* dq_ = dist_quarter + 5 * check * n;
          const double hq = 0.25 * h;
          rk4(q, v, z, 0.5 * h, true, [&](int c) {
            return std::tuple<const double*, const double*, double>{
                rq + c * rs, dq_ + c * n, t + double(c) * hq};
          }, q_mid, v_mid, z_mid);
          rk4(q_mid, v_mid, z_mid, 0.5 * h, false, [&](int c) {
            return std::tuple<const double*, const double*, double>{
                rq + (2 + c) * rs, dq_ + (2 + c) * n, t + double(2 + c) * hq};
          }, q_half, v_half, z_half);
          ++check;
          kv[0] = v;  // restore k1 (the half steps used the buffers)
          ka[0] = a1;
          kz[0] = out.zdot;
        }
        rk4(q, v, z, h, true, [&](int c) {
          return std::tuple<const double*, const double*, double>{
              ref_half + (i0 + c) * rs, dist_half + (i0 + c) * n,
              static_cast<double>(2 * k + c) * half};
        }, q_new, v_new, z_new);
        if (checked) {
          pinocchio::difference(arm.model, q_half, q_new, dq);
          // NaN propagates, as numpy's max does in the Python loop
          const double err =
              std::max(dq.cwiseAbs().maxCoeff<Eigen::PropagateNaN>(),
                       h * (v_half - v_new).cwiseAbs().maxCoeff<Eigen::PropagateNaN>());
          const bool finite = std::isfinite(err);
          if (!finite || err > stats.max_local_error) {
            stats.max_local_error = finite ? err : std::numeric_limits<double>::infinity();
            stats.max_local_error_time = t;
          }
          if (!(err <= opt.accuracy_tolerance)) {
            int j = 0;
            if (dq.allFinite()) dq.cwiseAbs().maxCoeff(&j);
            return {INACCURATE, {t, err, double(j)}};
          }
        }
        q.swap(q_new);
        v.swap(v_new);
        z.swap(z_new);
      }
    } catch (const BarrierCrossed& b) {
      return {BARRIER, {stage_time, double(b.axis), b.value}};
    } catch (const SingularMatrix&) {
      return {LINALG, {static_cast<double>(k) * h}};
    }
    k_end = k_last;
    return {CONTINUE, {}};
  }

 private:
  Arm arm;
  std::unique_ptr<Law> law;
  Posture posture;
  Plant plant;
  Settings opt;
  VectorXd lower, upper, vlimit;
  bool position_limited = false, limited = false;
  Terms terms;
  Output out, stage_out;
  VectorXd angles, a1, a, applied, lumped, Dx;
  VectorXd qs, q_new, q_mid, q_half, dq, vs, v_new, v_mid, v_half, zs, z_new, z_mid, z_half, dv;
  VectorXd kv[4], ka[4], kz[4];
  double stage_time = 0.0;

  const VectorXd* posture_torque() {
    if (!posture.active || n == m) return nullptr;
    return &posture.torque(arm, terms);
  }

  // One evaluation of the closed loop's derivative at a stage state.
  void stage(const VectorXd& q_, const VectorXd& v_, const VectorXd& z_, const double* ref,
             const double* dist, double t, VectorXd& acc, Output& o) {
    stage_time = t;
    arm.evaluate(q_, v_, terms);
    law->compute(terms, ref, z_, posture_torque(), o);
    plant.respond(terms, o.tau, dist, acc, applied);
  }

  // x⁺ of one RK4 step of size hh from (q0, v0, z0); with ``have_k1`` the first stage is
  // kv[0], ka[0], kz[0], else it is evaluated.  at(c) gives the stage's reference row, τ_d
  // row and time for c = 0, 1, 2 half steps of hh.
  template <class At>
  void rk4(const VectorXd& q0, const VectorXd& v0, const VectorXd& z0, double hh, bool have_k1,
           At at, VectorXd& qo, VectorXd& vo, VectorXd& zo) {
    auto derivative_at = [&](int c, int slot) {   // stage c's (q̇, q̈, ż) into slot
      auto [r, d, ts] = at(c);
      stage(qs, vs, zs, r, d, ts, ka[slot], stage_out);
      kv[slot] = vs;
      kz[slot] = stage_out.zdot;
    };
    if (!have_k1) {
      qs = q0; vs = v0; zs = z0;
      derivative_at(0, 0);
    }
    const double hh2 = 0.5 * hh;
    dv = kv[0] * hh2;
    pinocchio::integrate(arm.model, q0, dv, qs);
    vs = v0 + hh2 * ka[0];
    zs = z0 + hh2 * kz[0];
    derivative_at(1, 1);
    dv = kv[1] * hh2;
    pinocchio::integrate(arm.model, q0, dv, qs);
    vs = v0 + hh2 * ka[1];
    zs = z0 + hh2 * kz[1];
    derivative_at(1, 2);
    dv = kv[2] * hh;
    pinocchio::integrate(arm.model, q0, dv, qs);
    vs = v0 + hh * ka[2];
    zs = z0 + hh * kz[2];
    derivative_at(2, 3);
    const double h6 = hh / 6.0;
    dv = (kv[0] + 2.0 * (kv[1] + kv[2]) + kv[3]) * h6;
    pinocchio::integrate(arm.model, q0, dv, qo);
    vo = v0 + h6 * (ka[0] + 2.0 * (ka[1] + ka[2]) + ka[3]);
    zo = z0 + h6 * (kz[0] + 2.0 * (kz[1] + kz[2]) + kz[3]);
  }

  // udetask.sim.stops.step_checks: codes and the exact per-step peaks.
  int step_checks(const double* ref, int& idx) {
    for (int i = 0; i < q.size(); ++i)
      if (!std::isfinite(terms.q[i])) { idx = i; return NON_FINITE; }
    for (int i = 0; i < n; ++i) {
      if (!std::isfinite(terms.v[i])) { idx = i; return NON_FINITE; }
      if (std::abs(terms.v[i]) > opt.max_velocity) { idx = i; return TOO_FAST; }
    }
    for (int i = 0; i < n; ++i) {
      if (!std::isfinite(out.tau[i])) { idx = i; return NON_FINITE; }
      if (std::abs(out.tau[i]) > opt.max_torque) { idx = i; return TOO_MUCH_TORQUE; }
    }
    for (int i = 0; i < n; ++i) {
      const double c = std::abs(out.tau[i]), p = std::abs(applied[i]);
      if (c > stats.peak_commanded[i]) stats.peak_commanded[i] = c;
      if (p > stats.peak_applied[i]) stats.peak_applied[i] = p;
      if (c >= plant.limit[i]) stats.saturated_steps[i] += 1;
    }
    for (int i = 0; i < m; ++i)
      if (terms.x[i] < -ref[LOWER * m + i] || terms.x[i] > ref[UPPER * m + i]) {
        idx = i;
        return OUTSIDE_BOX;
      }
    idx = 0;
    return CONTINUE;
  }

  // Count, and report the first of, the steps beyond the URDF's joint limits.
  Stop joint_limits(double t) {
    if (position_limited) arm.angles(terms.q, angles);
    else angles.setZero();
    int pj = -1, vj = -1;
    double pw = 0.0, vw = 0.0;
    for (int i = 0; i < n; ++i) {
      const double excess = std::max(lower[i] - angles[i], angles[i] - upper[i]);
      if (excess > pw) { pw = excess; pj = i; }
      const double speed = std::abs(terms.v[i]) - vlimit[i];
      if (speed > vw) { vw = speed; vj = i; }
    }
    if (pw > stats.limit_worst[0]) { stats.limit_worst[0] = pw; stats.limit_worst[1] = pj; }
    if (vw > stats.limit_worst[2]) { stats.limit_worst[2] = vw; stats.limit_worst[3] = vj; }
    if (pj < 0 && vj < 0) return {CONTINUE, {}};
    stats.limit_steps[0] += pj >= 0;
    stats.limit_steps[1] += vj >= 0;
    const bool pos = pj >= 0;
    const int j = pos ? pj : vj;
    const double value = pos ? angles[j] : terms.v[j];
    std::vector<double> info{t, double(j), value, pos ? 1.0 : 0.0};
    if (opt.on_joint_limit == 2) return {JOINT_LIMIT, info};
    if (opt.on_joint_limit == 1) {
      double* first = pos ? stats.position_limit : stats.velocity_limit;
      if (first[0] < 0) { first[0] = t; first[1] = j; first[2] = value; }
    }
    return {CONTINUE, {}};
  }

  // One log row at the step's start (udetask.sim.recorder.Recorder.record, raw angles).
  void record(double t, const double* ref, double* log, long& rows) {
    double* r = log + rows * width;
    int c = 0;
    r[c++] = t;
    arm.angles(terms.q, angles);
    for (int i = 0; i < n; ++i) r[c++] = angles[i];
    for (int i = 0; i < n; ++i) r[c++] = terms.v[i];
    for (int i = 0; i < m; ++i) r[c++] = terms.x[i];
    for (int i = 0; i < m; ++i) r[c++] = ref[YD * m + i];
    for (int i = 0; i < m; ++i) r[c++] = -ref[LOWER * m + i];
    for (int i = 0; i < m; ++i) r[c++] = ref[UPPER * m + i];
    for (int i = 0; i < n; ++i) r[c++] = out.tau[i];
    for (int i = 0; i < n; ++i) r[c++] = applied[i];
    lumped.noalias() = terms.M * a1;                      // D of eq. (3)
    lumped += terms.Cv + terms.g - applied;
    Dx.noalias() = terms.force_map * lumped;              // D_x of eq. (5)
    for (int i = 0; i < m; ++i) r[c++] = Dx[i];
    r[c++] = terms.sigma;
    for (int i = 0; i < out.sig.size(); ++i) r[c++] = out.sig[i];
    rows += 1;
  }
};

}  // namespace udetask
