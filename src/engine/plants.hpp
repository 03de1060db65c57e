// The true arm (udetask/plant): the paper's scaled terms (section 4.1) or a copy of the model
// with perturbed inertias integrated by Pinocchio's ABA; both saturate by eq. (2) and add τ_d,
// with optional joint friction and first-order actuators (their torque τ_a is a state).
#pragma once

#include <pinocchio/algorithm/aba.hpp>

#include "python_plugins.hpp"
#include "seam.hpp"
#include "terms.hpp"

namespace udetask {

struct Plant {
  enum Kind { SCALED, INERTIAL, MUJOCO, PYTHON } kind = SCALED;

  Plant() = default;
  // From the typed constants (seam.hpp); ``true_model``: the perturbed copy of an INERTIAL
  // plant; ``bridge``: a PYTHON plant's udetask.sim.plugins.PlantBridge.
  Plant(const PlantParams& p, int n, const pinocchio::Model* true_model, nb::object bridge_) {
    p.check(n);
    limit = p.torque_limit;
    if (p.kind == PlantKind::SCALED) {
      kind = SCALED;
      s_inertia = p.inertia;
      s_coriolis = p.coriolis;
      s_gravity = p.gravity;
    } else if (p.kind == PlantKind::INERTIAL) {
      if (true_model == nullptr || true_model->nv != n)
        throw std::invalid_argument("PlantParams: an inertial plant needs its model, with " +
                                    std::to_string(n) + " velocities");
      kind = INERTIAL;
      model = *true_model;
      data = pinocchio::Data(model);
    } else if (p.kind == PlantKind::MUJOCO) {
      if (!bridge_.is_valid() || bridge_.is_none())
        throw std::invalid_argument("PlantParams: a MuJoCo plant needs the owner of its "
                                    "mjModel and mjData");
      kind = MUJOCO;
      mujoco = p.mujoco;
      owner = std::move(bridge_);   // the Python plant, which owns mjModel and mjData
    } else {
      if (!bridge_.is_valid() || bridge_.is_none())
        throw std::invalid_argument("PlantParams: a Python plant needs its bridge");
      attach(std::move(bridge_));
    }
    friction = p.friction;
    if (friction) {
      viscous = p.viscous;
      coulomb = p.coulomb;
      smoothing = p.smoothing;
    }
    actuator = p.actuator;
    if (actuator) {
      time_constant = p.time_constant;
      rate_limited = p.rate_limited;
      if (rate_limited) rate_limit = p.rate_limit;
    }
  }
  // PYTHON: a Python plant (udetask.sim.plugins.PlantBridge; a user's), which saturates,
  // adds τ_d and its own friction itself
  nb::object bridge, call;
  TermsMirror mirror;
  double *tau_in = nullptr, *tau_d_in = nullptr;

  void attach(nb::object plant_bridge) {
    nb::gil_scoped_acquire gil;
    kind = PYTHON;
    bridge = std::move(plant_bridge);
    mirror = TermsMirror(bridge.attr("terms"));
    tau_in = nb::cast<PyArray>(bridge.attr("torque")).data();
    tau_d_in = nb::cast<PyArray>(bridge.attr("disturbance")).data();
    call = bridge.attr("respond");
  }
  VectorXd limit;
  double s_inertia = 1.0, s_coriolis = 1.0, s_gravity = 1.0;
  pinocchio::Model model;  // INERTIAL: the perturbed copy
  pinocchio::Data data;
  // joint friction τ_f = b q̇ + f_c tanh(q̇ / v_s) (udetask.plant.base.Friction)
  bool friction = false;
  VectorXd viscous, coulomb, smoothing;  // v_s per joint
  // first-order actuators (udetask.plant.base.Actuator):
  //   τ̇_a = clip((U(τ) - τ_a) / T_a, -R, R),  τ_a(0) = U(τ(0))
  bool actuator = false;
  double time_constant = 0.0;
  bool rate_limited = false;
  VectorXd rate_limit;
  VectorXd rhs, ext, command;
  // MUJOCO: MuJoCo's own forward dynamics, called through its C API
  MujocoHandles mujoco;
  nb::object owner;

  // τ_d - τ_f(q̇)
  const double* external(const VectorXd& v, const double* tau_d) {
    if (!friction) return tau_d;
    ext.resize(v.size());
    for (int i = 0; i < v.size(); ++i)
      ext[i] = tau_d[i] - (viscous[i] * v[i] + coulomb[i] * std::tanh(v[i] / smoothing[i]));
    return ext.data();
  }

  // (q̈, the torque on the joints, τ̇_a) (udetask.plant.base.Plant.respond_with): without
  // actuators, respond() (``rate`` untouched); with them the arm is driven by τ_a =
  // ``torque``, which follows U(τ).
  void respond_with(const Terms& t, const VectorXd& tau, const double* tau_d,
                    const VectorXd& torque, VectorXd& a, VectorXd& applied, VectorXd& rate) {
    if (!actuator) {
      respond(t, tau, tau_d, a, applied);
      return;
    }
    saturate(tau, limit, command);
    respond(t, torque, tau_d, a, applied);
    rate = (command - torque) / time_constant;
    if (rate_limited) rate = rate.cwiseMax(-rate_limit).cwiseMin(rate_limit);
  }

  // q̈ and U(τ) for the state of ``t``: eq. (1) with τ saturated by eq. (2) plus τ_d.
  void respond(const Terms& t, const VectorXd& tau, const double* tau_d, VectorXd& a,
               VectorXd& applied) {
    const int n = t.n;
    if (kind == PYTHON) {
      nb::gil_scoped_acquire gil;
      mirror.fill(t);
      std::copy(tau.data(), tau.data() + n, tau_in);
      std::copy(tau_d, tau_d + n, tau_d_in);
      nb::tuple answer = nb::cast<nb::tuple>(call_plugin(call));
      copy_out(answer[0], a, "an acceleration");
      copy_out(answer[1], applied, "an applied torque");
      return;
    }
    saturate(tau, limit, applied);
    rhs.resize(n);
    tau_d = external(t.v, tau_d);
    if (kind == MUJOCO) {  // q̈ = MuJoCo's mj_forward at (q, q̇) with U(τ) + τ_d - τ_f applied
      using Forward = void (*)(const void*, void*);
      auto* qpos = reinterpret_cast<double*>(mujoco.qpos);
      auto* qvel = reinterpret_cast<double*>(mujoco.qvel);
      auto* qfrc = reinterpret_cast<double*>(mujoco.qfrc_applied);
      const auto* qacc = reinterpret_cast<const double*>(mujoco.qacc);
      for (int j = 0; j < n; ++j) {
        const int iq = mujoco.angle_q[j];
        qpos[mujoco.qposadr[j]] = mujoco.continuous[j] ? std::atan2(t.q[iq + 1], t.q[iq])
                                                       : t.q[iq];
        qvel[mujoco.dofadr[j]] = t.v[j];
        qfrc[mujoco.dofadr[j]] = applied[j] + tau_d[j];
      }
      reinterpret_cast<Forward>(mujoco.forward)(reinterpret_cast<const void*>(mujoco.model),
                                                reinterpret_cast<void*>(mujoco.data));
      for (int j = 0; j < n; ++j) a[j] = qacc[mujoco.dofadr[j]];
      return;
    }
    if (kind == SCALED) {  // q̈ = (s_M M0)⁻¹ (U(τ) + τ_d - s_C C0 q̇ - s_G G0)
      for (int i = 0; i < n; ++i)
        rhs[i] = applied[i] + tau_d[i] - s_coriolis * t.Cv[i] - s_gravity * t.g[i];
      a.noalias() = t.M_inv.lazyProduct(rhs);
      a /= s_inertia;
    } else {              // q̈ = ABA(q, q̇, U(τ) + τ_d) on the true model
      for (int i = 0; i < n; ++i) rhs[i] = applied[i] + tau_d[i];
      a = pinocchio::aba(model, data, t.q, t.v, rhs, pinocchio::Convention::LOCAL);
    }
  }
};

}  // namespace udetask
