// The fixed-step RK4 loop of udetask/sim/loop.py, step for step: the per-step checks, the
// joint-limit counts, the accuracy monitor (one step against two half steps every
// ``check_every`` steps) and the log rows, over one block of steps per call.  The reference
// and τ_d come tabulated from Python on the half-step grid (and at the quarter steps of the
// accuracy checks), and so does the measurement noise of sampled-data control (one row per
// control instant); the messages of a stop are composed in Python from what is returned.
// The state is (q, q̇, z) and, with actuator dynamics, the actuators' torque τ_a.
// Sampled-data control (udetask.sim.sampled): the law runs every ``period`` steps on the
// state ``delay`` steps old, with noise and encoder quantisation; its torque is held and its
// states advance by forward Euler over the period.
#pragma once

#include <chrono>
#include <deque>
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
  JOINT_LIMIT, INACCURATE, BARRIER, LINALG, INTERRUPTED, PLUGIN_BARRIER, PLUGIN_LINALG,
  PLUGIN_FAILED
};

// A stage reached a non-finite state (q, q̇ or z: a plant's NaN q̈, a law's NaN ż): the run
// diverged there (thrown before the terms are evaluated at it, where a NaN state would read
// as a singular matrix).
struct NonFiniteState {
  int index;
};

// The Python plugins' answers for a stop (udetask.sim.plugins: STOP_*), PluginStopped::code
enum PluginStop { PLUGIN_STOP_BARRIER = 1, PLUGIN_STOP_SINGULAR, PLUGIN_STOP_FAILED,
                  PLUGIN_STOP_INTERRUPTED };

struct Settings {
  double dt = 1e-3, max_velocity = 1e3, max_torque = 1e7, singular_threshold = 1e-4;
  double accuracy_tolerance = 1e-5;
  long steps = 0, log_stride = 1, check_every = 100;
  bool strict = true;
  int on_joint_limit = 1;  // 0 ignore, 1 warn, 2 stop
  // sampled-data control (udetask.sim.settings.ControlSettings), in plant steps
  bool sampled = false;
  long period = 1, delay = 0;
  bool noise_q = false, noise_dq = false;
  double quantization = 0.0;  // encoder resolution (0: none)
  // form the Coriolis matrix at every stage even without a Python plugin (the benchmark's
  // baseline of the lighter passes; the answers are the same to rounding)
  bool coriolis_matrix = false;
};

struct Stats {
  VectorXd peak_commanded, peak_applied;
  std::vector<long> saturated_steps;
  long steps = 0;
  // the worst excess beyond a position, then a velocity limit: (excess, joint, value, time)
  // each (udetask.sim.stops.WORST_*)
  double limit_worst[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  long limit_steps[2] = {0, 0};
  double max_local_error = 0.0, max_local_error_time = 0.0;
  // the smallest margin to the box over the steps: (margin, time, axis)
  double margin[3] = {std::numeric_limits<double>::infinity(), 0, 0};
  // first occurrences (time < 0: none): damped inverse (t, σ); a non-stopping box violation
  // (t, axis, y, -lower, upper)
  double damped[2] = {-1, 0};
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
    // the Coriolis matrix itself where a Python plugin reads TaskTerms.C (or the benchmark's
    // baseline asks for it); else the one-sweep dynamics (terms.hpp, world_dynamics.hpp)
    arm.coriolis_matrix = runs_python() || opt.coriolis_matrix;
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
    command.setZero(n);
    measured.resize(n, m);
    law->resize(held);
    const int np = plant.actuator ? n : 0;
    p.setZero(np); ps.setZero(np); p_new.setZero(np); p_mid.setZero(np); p_half.setZero(np);
    prate.setZero(np);
    for (auto& k : kp) k.setZero(np);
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

  bool busy = false;   // advance() is running (set by the binding, with the GIL held)
  int nq() const { return arm.model.nq; }
  int nz() const { return law->state_size; }

  // True when a Python plugin (law or plant) is called at every stage.
  bool runs_python() const {
    return dynamic_cast<const PythonLaw*>(law.get()) != nullptr || plant.kind == Plant::PYTHON;
  }
  Stats stats;
  VectorXd q, v, z, p;   // p: the actuators' torque τ_a (empty without actuator dynamics)

  // z(0) given the arm's state and the reference at t = 0.
  VectorXd initial_state(const VectorXd& q0, const VectorXd& v0) {
    arm.evaluate(q0, v0, terms);
    VectorXd z0;
    law->initial_state(terms, z0);
    return z0;
  }

  // (q̈, ż, τ̇_a) of the continuous closed loop at one state (the step-size check's
  // derivative; τ̇_a empty without actuators).
  std::tuple<VectorXd, VectorXd, VectorXd> derivative(const VectorXd& q_, const VectorXd& v_,
                                                      const VectorXd& z_, const VectorXd& p_,
                                                      const double* ref, const double* dist) {
    VectorXd acc(n), rate(p_.size());
    arm.evaluate(q_, v_, terms);
    law->time = 0.0;
    law->want_signals = false;
    law->compute(terms, ref, z_, posture_torque(terms), stage_out);
    plant.respond_with(terms, stage_out.tau, dist, p_, acc, applied, rate);
    return {acc, stage_out.zdot, rate};
  }

  // τ_a(0) = U(τ(0)): the law at the initial state (empty without actuator dynamics).
  VectorXd initial_actuator(const VectorXd& q0, const VectorXd& v0, const VectorXd& z0,
                            const double* ref) {
    if (!plant.actuator) return VectorXd();
    arm.evaluate(q0, v0, terms);
    law->time = 0.0;
    law->want_signals = false;
    law->compute(terms, ref, z0, posture_torque(terms), stage_out);
    VectorXd tau_a(n);
    saturate(stage_out.tau, plant.limit, tau_a);
    return tau_a;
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
    out.push_back(us([&] { law->compute(terms, ref, z_, posture_torque(terms), stage_out); }));
    out.push_back(us([&] { plant.respond(terms, stage_out.tau, dist, acc, applied); }));
    out.push_back(us([&] { stage(q_, v_, z_, p, ref, dist, 0.0, acc, stage_out, prate); }));
    return out;
  }

  // Steps k_begin..k_last (inclusive) of the run; ``base`` is the step of the half-step
  // table's first row; ``quarter`` holds 5 rows per accuracy check in the range; ``noise``
  // holds one row of 2n numbers (q then q̇) per control instant in the range (sampled-data
  // control with noise).  Log rows go to ``log`` (width columns).  Returns the stop code and
  // its details; ``rows`` the rows written and ``k_end`` the last step handled.
  Stop advance(long k_begin, long k_last, long base, const double* ref_half,
               const double* dist_half, const double* ref_quarter, const double* dist_quarter,
               const double* noise, double* log, long rows_before, long interrupt_at,
               long& rows, long& k_end) {
    const double h = opt.dt, half = 0.5 * h;
    const int rs = 9 * m;
    rows = 0;
    long check = 0, instant = 0;
    long k = k_begin;
    try {
      if (plant.actuator && !p_ready) {   // τ_a(0) = U(τ(0)), on the true state
        p = initial_actuator(q, v, z, ref_half + 2 * (k - base) * rs);
        p_ready = true;
      }
      for (; k <= k_last; ++k) {
        k_end = k;
        const bool logged = k % opt.log_stride == 0;
        const long i0 = 2 * (k - base);
        const double t = static_cast<double>(2 * k) * half;
        const double* ref0 = ref_half + i0 * rs;
        const double* d0 = dist_half + i0 * n;
        stage_time = t;
        arm.evaluate(q, v, terms);
        if (opt.sampled) {             // a control instant, or the held output
          history.emplace_back(q, v);
          while (static_cast<long>(history.size()) > opt.delay + 1) history.pop_front();
          if (k % opt.period == 0) {
            measure(noise + 2 * n * instant);
            ++instant;
            arm.evaluate(qm, vm, measured);
            law->time = t;
            law->want_signals = true;
            law->compute(measured, ref0, z, posture_torque(measured), held);
            z_next = z + (static_cast<double>(opt.period) * h) * held.zdot;
            have_held = true;
          }
        } else {
          law->time = t;
          law->want_signals = true;
          law->compute(terms, ref0, z, posture_torque(terms), out);
        }
        const Output& cur = opt.sampled ? held : out;
        plant.respond_with(terms, cur.tau, d0, p, a1, applied, prate);
        int idx = 0;
        const int code = step_checks(cur, ref0, t, idx);
        if (code == NON_FINITE) {
          if (rows_before + rows == 0 && terms.x.allFinite())
            record(cur, t, ref0, log, rows);
          k_end = k;
          return {NON_FINITE, {t, double(idx), 0.0}};
        }
        if (code == TOO_FAST || code == TOO_MUCH_TORQUE) {
          record(cur, t, ref0, log, rows);
          return {code, {t, double(idx), code == TOO_FAST ? terms.v[idx] : cur.tau[idx]}};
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
        if (logged || stop.code != CONTINUE) record(cur, t, ref0, log, rows);
        if (stop.code != CONTINUE) return stop;
        if (k == opt.steps) return {FINISHED, {t}};
        // k1 = (q̇, q̈, ż, τ̇_a) at the step's start (ż = 0 under a held torque)
        set_k1(cur);
        const bool checked = k % opt.check_every == 0;
        if (checked) {  // two half steps from the same state (Richardson estimate)
          const double* rq = ref_quarter + 5 * check * rs;
          const double* dq_ = dist_quarter + 5 * check * n;
          const double hq = 0.25 * h;
          rk4(q, v, z, p, 0.5 * h, true, [&](int c) {
            return std::tuple<const double*, const double*, double>{
                rq + c * rs, dq_ + c * n, t + double(c) * hq};
          }, q_mid, v_mid, z_mid, p_mid);
          rk4(q_mid, v_mid, z_mid, p_mid, 0.5 * h, false, [&](int c) {
            return std::tuple<const double*, const double*, double>{
                rq + (2 + c) * rs, dq_ + (2 + c) * n, t + double(2 + c) * hq};
          }, q_half, v_half, z_half, p_half);
          ++check;
          set_k1(cur);  // restore k1 (the half steps used the buffers)
        }
        rk4(q, v, z, p, h, true, [&](int c) {
          return std::tuple<const double*, const double*, double>{
              ref_half + (i0 + c) * rs, dist_half + (i0 + c) * n,
              static_cast<double>(2 * k + c) * half};
        }, q_new, v_new, z_new, p_new);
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
        if (opt.sampled) z = z_next;
        else z.swap(z_new);
        p.swap(p_new);
      }
    } catch (const BarrierCrossed& b) {
      return {BARRIER, {stage_time, double(b.axis), b.value}};
    } catch (const SingularMatrix&) {
      return {LINALG, {static_cast<double>(k) * h}};
    } catch (const NonFiniteState& bad) {
      return {NON_FINITE, {static_cast<double>(k) * h, double(bad.index), 0.0}};
    } catch (const PluginStopped& s) {   // the Python plugin's bridge holds the message
      const double t = static_cast<double>(k) * h;
      switch (s.code) {
        case PLUGIN_STOP_BARRIER: return {PLUGIN_BARRIER, {t}};
        case PLUGIN_STOP_SINGULAR: return {PLUGIN_LINALG, {t}};
        case PLUGIN_STOP_INTERRUPTED: return {INTERRUPTED, {t}};   // Ctrl-C in a slow plugin
        default: return {PLUGIN_FAILED, {t}};                       // its exception, kept
      }
    } catch (const PluginFailed&) {   // refused by the bridge in C++: the Python error is set
      return {PLUGIN_FAILED, {static_cast<double>(k) * h}};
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
  Terms terms, measured;   // the true state's terms; the sampled controller's measurement
  Output out, stage_out, held;
  VectorXd angles, a1, a, applied, lumped, Dx, command;
  VectorXd qs, q_new, q_mid, q_half, dq, vs, v_new, v_mid, v_half, zs, z_new, z_mid, z_half, dv;
  VectorXd ps, p_new, p_mid, p_half, prate;
  VectorXd kv[4], ka[4], kz[4], kp[4];
  double stage_time = 0.0;
  bool p_ready = false;
  // sampled-data control: the true states of the last delay + 1 steps, the measurement, the
  // controller's state after this instant
  std::deque<std::pair<VectorXd, VectorXd>> history;
  VectorXd qm, vm, z_next;
  bool have_held = false;

  const VectorXd* posture_torque(const Terms& t) {
    if (!posture.active || n == m) return nullptr;
    return &posture.torque(arm, t);
  }

  // The sampled controller's measurement (udetask.sim.sampled.Measurement.measure): the
  // state ``delay`` steps old, plus noise (``row``: n for q, in the tangent space, n for q̇),
  // rounded to the encoder resolution.
  void measure(const double* row) {
    qm = history.front().first;
    vm = history.front().second;
    if (opt.noise_q) {
      dv = Eigen::Map<const VectorXd>(row, n);
      const VectorXd q_true = qm;
      pinocchio::integrate(arm.model, q_true, dv, qm);
    }
    if (opt.noise_dq) vm += Eigen::Map<const VectorXd>(row + n, n);
    if (opt.quantization > 0.0) {
      arm.angles(qm, angles);
      for (int i = 0; i < n; ++i)
        angles[i] = std::nearbyint(angles[i] / opt.quantization) * opt.quantization;
      pinocchio::integrate(arm.model, arm.q_neutral, angles, qm);
    }
  }

  // k1 at the step's start, from the step's evaluation.
  void set_k1(const Output& cur) {
    kv[0] = v;
    ka[0] = a1;
    if (opt.sampled) kz[0].setZero();
    else kz[0] = cur.zdot;
    kp[0] = prate;
  }

  // One evaluation of the closed loop's derivative at a stage state (under sampled-data
  // control the held torque drives the plant and z does not move).
  void stage(const VectorXd& q_, const VectorXd& v_, const VectorXd& z_, const VectorXd& p_,
             const double* ref, const double* dist, double t, VectorXd& acc, Output& o,
             VectorXd& rate) {
    stage_time = t;
    finite_or_throw(q_);
    finite_or_throw(v_);
    finite_or_throw(z_);
    arm.evaluate(q_, v_, terms);
    if (opt.sampled && have_held) {
      plant.respond_with(terms, held.tau, dist, p_, acc, applied, rate);
      o.zdot.setZero();
      return;
    }
    law->time = t;
    law->want_signals = false;
    law->compute(terms, ref, z_, posture_torque(terms), o);
    plant.respond_with(terms, o.tau, dist, p_, acc, applied, rate);
  }

  // x⁺ of one RK4 step of size hh from (q0, v0, z0, p0); with ``have_k1`` the first stage is
  // kv[0], ka[0], kz[0], kp[0], else it is evaluated.  at(c) gives the stage's reference row,
  // τ_d row and time for c = 0, 1, 2 half steps of hh.
  template <class At>
  void rk4(const VectorXd& q0, const VectorXd& v0, const VectorXd& z0, const VectorXd& p0,
           double hh, bool have_k1, At at, VectorXd& qo, VectorXd& vo, VectorXd& zo,
           VectorXd& po) {
    auto derivative_at = [&](int c, int slot) {   // stage c's (q̇, q̈, ż, τ̇_a) into slot
      auto [r, d, ts] = at(c);
      stage(qs, vs, zs, ps, r, d, ts, ka[slot], stage_out, kp[slot]);
      kv[slot] = vs;
      kz[slot] = stage_out.zdot;
    };
    if (!have_k1) {
      qs = q0; vs = v0; zs = z0; ps = p0;
      derivative_at(0, 0);
    }
    const double hh2 = 0.5 * hh;
    dv = kv[0] * hh2;
    pinocchio::integrate(arm.model, q0, dv, qs);
    vs = v0 + hh2 * ka[0];
    zs = z0 + hh2 * kz[0];
    ps = p0 + hh2 * kp[0];
    derivative_at(1, 1);
    dv = kv[1] * hh2;
    pinocchio::integrate(arm.model, q0, dv, qs);
    vs = v0 + hh2 * ka[1];
    zs = z0 + hh2 * kz[1];
    ps = p0 + hh2 * kp[1];
    derivative_at(1, 2);
    dv = kv[2] * hh;
    pinocchio::integrate(arm.model, q0, dv, qs);
    vs = v0 + hh * ka[2];
    zs = z0 + hh * kz[2];
    ps = p0 + hh * kp[2];
    derivative_at(2, 3);
    const double h6 = hh / 6.0;
    dv = (kv[0] + 2.0 * (kv[1] + kv[2]) + kv[3]) * h6;
    pinocchio::integrate(arm.model, q0, dv, qo);
    vo = v0 + h6 * (ka[0] + 2.0 * (ka[1] + ka[2]) + ka[3]);
    zo = z0 + h6 * (kz[0] + 2.0 * (kz[1] + kz[2]) + kz[3]);
    po = p0 + h6 * (kp[0] + 2.0 * (kp[1] + kp[2]) + kp[3]);
  }

  static void finite_or_throw(const VectorXd& x) {
    for (Eigen::Index i = 0; i < x.size(); ++i)
      if (!std::isfinite(x[i])) throw NonFiniteState{static_cast<int>(i)};
  }

  // udetask.sim.stops.step_checks: codes and the exact per-step peaks and margin (taken
  // before a divergence stop too).  Non-finite: the state (q, q̇, the controller's z), the
  // commanded torque or the applied one (a Python plant's U(τ)).
  int step_checks(const Output& out, const double* ref, double t, int& idx) {
    for (int i = 0; i < q.size(); ++i)
      if (!std::isfinite(terms.q[i])) { idx = i; return NON_FINITE; }
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(terms.v[i])) { idx = i; return NON_FINITE; }
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(out.tau[i])) { idx = i; return NON_FINITE; }
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(applied[i])) { idx = i; return NON_FINITE; }
    for (int i = 0; i < z.size(); ++i)
      if (!std::isfinite(z[i])) { idx = i; return NON_FINITE; }
    for (int i = 0; i < n; ++i) {
      const double c = std::abs(out.tau[i]), p = std::abs(applied[i]);
      if (c > stats.peak_commanded[i]) stats.peak_commanded[i] = c;
      if (p > stats.peak_applied[i]) stats.peak_applied[i] = p;
    }
    for (int i = 0; i < m; ++i) {
      const double d = std::min(terms.x[i] + ref[LOWER * m + i], ref[UPPER * m + i] - terms.x[i]);
      if (d < stats.margin[0]) {
        stats.margin[0] = d;
        stats.margin[1] = t;
        stats.margin[2] = i;
      }
    }
    for (int i = 0; i < n; ++i)
      if (std::abs(terms.v[i]) > opt.max_velocity) { idx = i; return TOO_FAST; }
    for (int i = 0; i < n; ++i)
      if (std::abs(out.tau[i]) > opt.max_torque) { idx = i; return TOO_MUCH_TORQUE; }
    for (int i = 0; i < n; ++i)
      if (std::abs(out.tau[i]) >= plant.limit[i]) stats.saturated_steps[i] += 1;
    for (int i = 0; i < m; ++i)
      if (terms.x[i] < -ref[LOWER * m + i] || terms.x[i] > ref[UPPER * m + i]) {
        idx = i;
        return OUTSIDE_BOX;
      }
    idx = 0;
    return CONTINUE;
  }

  // Count the steps beyond the URDF's joint limits and keep the worst excess of each kind
  // (udetask.sim.loop.Simulation._joint_limits); stop at the first with on_joint_limit=stop.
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
    double* w = stats.limit_worst;
    if (pw > w[0]) { w[0] = pw; w[1] = pj; w[2] = angles[pj]; w[3] = t; }
    if (vw > w[4]) { w[4] = vw; w[5] = vj; w[6] = terms.v[vj]; w[7] = t; }
    if (pj < 0 && vj < 0) return {CONTINUE, {}};
    stats.limit_steps[0] += pj >= 0;
    stats.limit_steps[1] += vj >= 0;
    if (opt.on_joint_limit != 2) return {CONTINUE, {}};
    const bool pos = pj >= 0;
    const int j = pos ? pj : vj;
    const double value = pos ? angles[j] : terms.v[j];
    return {JOINT_LIMIT, {t, double(j), value, pos ? 1.0 : 0.0}};
  }

  // One log row at the step's start (udetask.sim.recorder.Recorder.record, raw angles).
  void record(const Output& out, double t, const double* ref, double* log, long& rows) {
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
    // D of eq. (3) from U(τ), the input the UDE works from (udetask.sim.recorder)
    saturate(out.tau, plant.limit, command);
    lumped.noalias() = terms.M * a1;
    lumped += terms.Cv + terms.g - command;
    Dx.noalias() = terms.force_map * lumped;              // D_x of eq. (5)
    for (int i = 0; i < m; ++i) r[c++] = Dx[i];
    r[c++] = terms.sigma;
    for (int i = 0; i < out.sig.size(); ++i) r[c++] = out.sig[i];
    rows += 1;
  }
};

}  // namespace udetask
