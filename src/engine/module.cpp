// udetask._engine: the compiled closed loop (nanobind bindings).  Built against the installed
// `pin` wheel's Pinocchio; the Python side is udetask/sim/compiled.py.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/map.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <pinocchio/serialization.hpp>

#include "closed_loop.hpp"

namespace nb = nanobind;
using namespace udetask;

using Table = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using Buffer = nb::ndarray<double, nb::c_contig, nb::device::cpu>;

namespace {

std::unique_ptr<Law> make_law(const std::string& name, const Params& p, int n, int m) {
  if (name == "ude") return std::make_unique<UDELaw>(p, n, m);
  if (name == "adaptive_nn") return std::make_unique<AdaptiveNNLaw>(p, n, m);
  if (name == "idcsmc") return std::make_unique<IDCSMCLaw>(p, n, m);
  throw std::invalid_argument("no compiled law named " + name);
}

Posture make_posture(const Params& p) {
  Posture post;
  if (p.empty()) return post;
  post.active = true;
  post.stiffness = num(p, "stiffness");
  post.damping = num(p, "damping");
  post.reference = vec(p, "reference");
  post.limit_gain = num(p, "limit_gain");
  post.has_edges = num(p, "has_edges") != 0.0;
  if (post.has_edges) {
    post.low = vec(p, "low");
    post.high = vec(p, "high");
  }
  post.hold = num(p, "hold") != 0.0;
  if (post.hold) {
    const VectorXd R = vec(p, "target");  // row-major 3 x 3
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) post.target(i, j) = R[3 * i + j];
    post.hold_stiffness = num(p, "hold_stiffness");
    post.hold_damping = num(p, "hold_damping");
  }
  return post;
}

ClosedLoop* make_loop(const std::string& model_text, int frame_id, std::vector<int> axes,
                      VectorXd origin, double damping_threshold, double damping,
                      const std::string& law_name, const Params& law_params,
                      const Params& posture_params, const std::string& plant_kind,
                      const Params& plant_params, const std::string& plant_model_text,
                      const Params& settings, VectorXd lower, VectorXd upper,
                      VectorXd velocity) {
  Arm arm(model_text, frame_id, std::move(axes), std::move(origin), damping_threshold,
          damping);
  const int n = arm.n(), m = arm.m();
  Plant plant;
  plant.limit = vec(plant_params, "torque_limit");
  if (plant_kind == "scaled") {
    plant.kind = Plant::SCALED;
    plant.s_inertia = num(plant_params, "inertia");
    plant.s_coriolis = num(plant_params, "coriolis");
    plant.s_gravity = num(plant_params, "gravity");
  } else if (plant_kind == "inertial") {
    plant.kind = Plant::INERTIAL;
    plant.model.loadFromString(plant_model_text);
    plant.data = pinocchio::Data(plant.model);
  } else {
    throw std::invalid_argument("no compiled plant named " + plant_kind);
  }
  if (plant_params.count("viscous")) {
    plant.friction = true;
    plant.viscous = vec(plant_params, "viscous");
    plant.coulomb = vec(plant_params, "coulomb");
    plant.smoothing = num(plant_params, "smoothing");
  }
  Settings opt;
  opt.dt = num(settings, "dt");
  opt.max_velocity = num(settings, "max_velocity");
  opt.max_torque = num(settings, "max_torque");
  opt.singular_threshold = num(settings, "singular_threshold");
  opt.accuracy_tolerance = num(settings, "accuracy_tolerance");
  opt.steps = static_cast<long>(num(settings, "steps"));
  opt.log_stride = static_cast<long>(num(settings, "log_stride"));
  opt.check_every = static_cast<long>(num(settings, "check_every"));
  opt.strict = num(settings, "strict") != 0.0;
  opt.on_joint_limit = static_cast<int>(num(settings, "on_joint_limit"));
  return new ClosedLoop(std::move(arm), make_law(law_name, law_params, n, m),
                        make_posture(posture_params), std::move(plant), opt, std::move(lower),
                        std::move(upper), std::move(velocity));
}

}  // namespace

NB_MODULE(_engine, mod) {
  mod.doc() = "udetask's compiled closed loop (RK4, task-space terms, built-in control laws) on "
              "Pinocchio's C++ API";
  mod.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  nb::class_<ClosedLoop>(mod, "ClosedLoop")
      .def("__init__",
           [](ClosedLoop* self, const std::string& model_text, int frame_id,
              std::vector<int> axes, VectorXd origin, double damping_threshold, double damping,
              const std::string& law_name, const Params& law_params,
              const Params& posture_params, const std::string& plant_kind,
              const Params& plant_params, const std::string& plant_model_text,
              const Params& settings, VectorXd lower, VectorXd upper, VectorXd velocity) {
             ClosedLoop* made = make_loop(model_text, frame_id, std::move(axes),
                                          std::move(origin), damping_threshold, damping,
                                          law_name, law_params, posture_params, plant_kind,
                                          plant_params, plant_model_text, settings,
                                          std::move(lower), std::move(upper),
                                          std::move(velocity));
             new (self) ClosedLoop(std::move(*made));
             delete made;
           })
      .def_ro("width", &ClosedLoop::width)
      .def("initial_state",
           [](ClosedLoop& c, const VectorXd& q0, const VectorXd& v0) {
             try {
               return c.initial_state(q0, v0);
             } catch (const SingularMatrix& e) {
               throw nb::value_error(e.what());
             }
           })
      .def("derivative",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z,
              Table ref, Table dist) {
             try {
               return c.derivative(q, v, z, ref.data(), dist.data());
             } catch (const SingularMatrix& e) {
               throw nb::value_error(e.what());
             } catch (const BarrierCrossed&) {
               throw nb::value_error("a barrier of the control law is crossed");
             }
           })
      .def("time_parts",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z,
              Table ref, Table dist, int repeats) {
             return c.time_parts(q, v, z, ref.data(), dist.data(), repeats);
           })
      .def("set_state",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z) {
             c.q = q;
             c.v = v;
             c.z = z;
           })
      .def("state", [](ClosedLoop& c) { return std::make_tuple(c.q, c.v, c.z); })
      .def("advance",
           [](ClosedLoop& c, long k_begin, long k_last, long base, Table ref_half,
              Table dist_half, Table ref_quarter, Table dist_quarter, Buffer log,
              long rows_before, long interrupt_at) {
             long rows = 0, k_end = k_begin;
             Stop s;
             {
               nb::gil_scoped_release release;
               s = c.advance(k_begin, k_last, base, ref_half.data(), dist_half.data(),
                             ref_quarter.data(), dist_quarter.data(), log.data(), rows_before,
                             interrupt_at, rows, k_end);
             }
             return std::make_tuple(s.code, s.info, rows, k_end);
           })
      .def("stats", [](ClosedLoop& c) {
        const Stats& s = c.stats;
        nb::dict d;
        d["peak_commanded"] = VectorXd(s.peak_commanded);
        d["peak_applied"] = VectorXd(s.peak_applied);
        d["saturated_steps"] = s.saturated_steps;
        d["steps"] = s.steps;
        d["limit_worst"] = std::vector<double>(s.limit_worst, s.limit_worst + 4);
        d["limit_steps"] = std::vector<long>(s.limit_steps, s.limit_steps + 2);
        d["max_local_error"] = s.max_local_error;
        d["max_local_error_time"] = s.max_local_error_time;
        d["damped"] = std::vector<double>(s.damped, s.damped + 2);
        d["position_limit"] = std::vector<double>(s.position_limit, s.position_limit + 3);
        d["velocity_limit"] = std::vector<double>(s.velocity_limit, s.velocity_limit + 3);
        d["violation"] = std::vector<double>(s.violation, s.violation + 5);
        return d;
      });
}
