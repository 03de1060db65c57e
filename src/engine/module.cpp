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

#include <optional>
#include <stdexcept>

#include <pinocchio/serialization.hpp>

#include "closed_loop.hpp"
#include "control_instant.hpp"

namespace nb = nanobind;
using namespace udetask;

using Table = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using Buffer = nb::ndarray<double, nb::c_contig, nb::device::cpu>;
using Vec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

namespace {

// Marks an object busy for a scope (a second thread calling into it while the first has
// released the GIL is refused; the flag is read and set with the GIL held, so a plain bool).
struct Busy {
  explicit Busy(bool& flag_) : flag(flag_) { flag = true; }
  ~Busy() { flag = false; }
  bool& flag;
};

std::unique_ptr<Law> make_law(const std::string& name, const Params& p, int n, int m,
                              nb::object plugin) {
  if (name == "python") return std::make_unique<PythonLaw>(p, n, m, std::move(plugin));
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
  post.continuous = vec(p, "continuous");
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
                      VectorXd velocity, nb::object law_plugin, nb::object plant_plugin) {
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
  } else if (plant_kind == "python") {
    plant.attach(std::move(plant_plugin));
  } else {
    throw std::invalid_argument("no compiled plant named " + plant_kind);
  }
  if (plant_params.count("viscous")) {
    plant.friction = true;
    plant.viscous = vec(plant_params, "viscous");
    plant.coulomb = vec(plant_params, "coulomb");
    plant.smoothing = vec(plant_params, "smoothing");
    if (plant.smoothing.size() == 1) plant.smoothing = VectorXd::Constant(n, plant.smoothing[0]);
  }
  if (plant_params.count("time_constant")) {
    plant.actuator = true;
    plant.time_constant = num(plant_params, "time_constant");
    if (plant_params.count("rate_limit")) {
      plant.rate_limited = true;
      plant.rate_limit = vec(plant_params, "rate_limit");
    }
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
  if (settings.count("period")) {  // sampled-data control
    opt.sampled = true;
    opt.period = static_cast<long>(num(settings, "period"));
    opt.delay = static_cast<long>(num(settings, "delay"));
    opt.noise_q = num(settings, "noise_q") != 0.0;
    opt.noise_dq = num(settings, "noise_dq") != 0.0;
    opt.quantization = num(settings, "quantization");
  }
  return new ClosedLoop(std::move(arm), make_law(law_name, law_params, n, m,
                                                std::move(law_plugin)),
                        make_posture(posture_params), std::move(plant), opt, std::move(lower),
                        std::move(upper), std::move(velocity));
}

}  // namespace

NB_MODULE(_engine, mod) {
  mod.doc() = "udetask's compiled closed loop (RK4, task-space terms, built-in control laws) on "
              "Pinocchio's C++ API";
  mod.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  // how an advance() ends (udetask.sim.compiled composes the words): one enum for both sides
  nb::enum_<Code>(mod, "Stop")
      .value("CONTINUE", CONTINUE)
      .value("FINISHED", FINISHED)
      .value("NON_FINITE", NON_FINITE)
      .value("TOO_FAST", TOO_FAST)
      .value("TOO_MUCH_TORQUE", TOO_MUCH_TORQUE)
      .value("SINGULAR", SINGULAR)
      .value("OUTSIDE_BOX", OUTSIDE_BOX)
      .value("JOINT_LIMIT", JOINT_LIMIT)
      .value("INACCURATE", INACCURATE)
      .value("BARRIER", BARRIER)
      .value("LINALG", LINALG)
      .value("INTERRUPTED", INTERRUPTED)
      .value("PLUGIN_BARRIER", PLUGIN_BARRIER)
      .value("PLUGIN_LINALG", PLUGIN_LINALG);
  nb::class_<ClosedLoop>(mod, "ClosedLoop")
      .def("__init__",
           [](ClosedLoop* self, const std::string& model_text, int frame_id,
              std::vector<int> axes, VectorXd origin, double damping_threshold, double damping,
              const std::string& law_name, const Params& law_params,
              const Params& posture_params, const std::string& plant_kind,
              const Params& plant_params, const std::string& plant_model_text,
              const Params& settings, VectorXd lower, VectorXd upper, VectorXd velocity,
              nb::object law_plugin, nb::object plant_plugin) {
             ClosedLoop* made = make_loop(model_text, frame_id, std::move(axes),
                                          std::move(origin), damping_threshold, damping,
                                          law_name, law_params, posture_params, plant_kind,
                                          plant_params, plant_model_text, settings,
                                          std::move(lower), std::move(upper),
                                          std::move(velocity), std::move(law_plugin),
                                          std::move(plant_plugin));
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
              const VectorXd& p, Table ref, Table dist) {
             try {
               return c.derivative(q, v, z, p, ref.data(), dist.data());
             } catch (const SingularMatrix& e) {
               throw nb::value_error(e.what());
             } catch (const BarrierCrossed&) {
               throw nb::value_error("a barrier of the control law is crossed");
             } catch (const PluginStopped&) {
               throw nb::value_error("the Python plugin stopped the run here");
             } catch (const PluginFailed&) {
               throw nb::python_error();
             }
           })
      .def("initial_actuator",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z,
              Table ref) {
             try {
               return c.initial_actuator(q, v, z, ref.data());
             } catch (const SingularMatrix& e) {
               throw nb::value_error(e.what());
             } catch (const BarrierCrossed&) {
               throw nb::value_error("a barrier of the control law is crossed");
             } catch (const PluginStopped&) {
               throw nb::value_error("the Python plugin stopped the run here");
             } catch (const PluginFailed&) {
               throw nb::python_error();
             }
           })
      .def("time_parts",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z,
              Table ref, Table dist, int repeats) {
             try {
               return c.time_parts(q, v, z, ref.data(), dist.data(), repeats);
             } catch (const PluginStopped&) {
               throw nb::value_error("the Python plugin stopped the run here");
             } catch (const PluginFailed&) {
               throw nb::python_error();
             }
           })
      .def("set_state",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z) {
             if (c.busy) throw std::runtime_error("the closed loop is advancing in another thread");
             if (q.size() != c.nq() || v.size() != c.n || z.size() != c.nz())
               throw nb::value_error(("set_state needs q, q̇ and z of sizes " +
                                      std::to_string(c.nq()) + ", " + std::to_string(c.n) +
                                      ", " + std::to_string(c.nz())).c_str());
             c.q = q;
             c.v = v;
             c.z = z;
           })
      .def("state", [](ClosedLoop& c) { return std::make_tuple(c.q, c.v, c.z); })
      .def("advance",
           [](ClosedLoop& c, long k_begin, long k_last, long base, Table ref_half,
              Table dist_half, Table ref_quarter, Table dist_quarter, Table noise, Buffer log,
              long rows_before, long interrupt_at) {
             long rows = 0, k_end = k_begin;
             Stop s;
             if (c.busy) throw std::runtime_error("the closed loop is advancing in another thread");
             Busy guard(c.busy);
             try {
               // the GIL is released for the block unless a Python plugin runs in it (which
               // would take it back at every stage)
               std::optional<nb::gil_scoped_release> release;
               if (!c.runs_python()) release.emplace();
               s = c.advance(k_begin, k_last, base, ref_half.data(), dist_half.data(),
                             ref_quarter.data(), dist_quarter.data(), noise.data(), log.data(),
                             rows_before, interrupt_at, rows, k_end);
             } catch (const PluginFailed&) {   // a plugin's exception: raised here, GIL held
               throw nb::python_error();
             }
             return std::make_tuple(static_cast<Code>(s.code), s.info, rows, k_end);
           })
      .def("stats", [](ClosedLoop& c) {
        const Stats& s = c.stats;
        nb::dict d;
        d["peak_commanded"] = VectorXd(s.peak_commanded);
        d["peak_applied"] = VectorXd(s.peak_applied);
        d["saturated_steps"] = s.saturated_steps;
        d["steps"] = s.steps;
        d["limit_worst"] = std::vector<double>(s.limit_worst, s.limit_worst + 8);
        d["margin"] = std::vector<double>(s.margin, s.margin + 3);
        d["limit_steps"] = std::vector<long>(s.limit_steps, s.limit_steps + 2);
        d["max_local_error"] = s.max_local_error;
        d["max_local_error_time"] = s.max_local_error_time;
        d["damped"] = std::vector<double>(s.damped, s.damped + 2);
        d["violation"] = std::vector<double>(s.violation, s.violation + 5);
        return d;
      });
  // One control instant for a user's own loop (udetask.controller; control_instant.hpp).
  // step() and reset() answer a StepCode (0: ok); the laws' stops are codes too:
  // STEP_SINGULAR, STEP_BARRIER (bad_index: the axis), STEP_PLUGIN_* (the bridge's message).
  nb::enum_<StepCode>(mod, "StepCode")
      .value("OK", STEP_OK)
      .value("NOT_RESET", STEP_NOT_RESET)
      .value("TIME_NOT_FINITE", STEP_TIME_NOT_FINITE)
      .value("TIME_BACKWARDS", STEP_TIME_BACKWARDS)
      .value("Q_NOT_FINITE", STEP_Q_NOT_FINITE)
      .value("DQ_NOT_FINITE", STEP_DQ_NOT_FINITE)
      .value("APPLIED_NOT_FINITE", STEP_APPLIED_NOT_FINITE)
      .value("Q_SIZE", STEP_Q_SIZE)
      .value("DQ_SIZE", STEP_DQ_SIZE)
      .value("APPLIED_SIZE", STEP_APPLIED_SIZE)
      .value("OUT_SIZE", STEP_OUT_SIZE)
      .value("SINGULAR", STEP_SINGULAR)
      .value("BARRIER", STEP_BARRIER)
      .value("PLUGIN_BARRIER", STEP_PLUGIN_BARRIER)
      .value("PLUGIN_LINALG", STEP_PLUGIN_LINALG);
  nb::class_<ControlInstant>(mod, "ControlInstant")
      .def("__init__",
           [](ControlInstant* self, const std::string& model_text, int frame_id,
              std::vector<int> axes, VectorXd origin, double damping_threshold, double damping,
              const std::string& law_name, const Params& law_params,
              const Params& posture_params, double period, nb::object law_plugin) {
             Arm arm(model_text, frame_id, std::move(axes), std::move(origin),
                     damping_threshold, damping);
             const int n = arm.n(), m = arm.m();
             new (self) ControlInstant(std::move(arm),
                                       make_law(law_name, law_params, n, m,
                                                std::move(law_plugin)),
                                       make_posture(posture_params), period);
           })
      .def_ro("n", &ControlInstant::n)
      .def_ro("m", &ControlInstant::m)
      .def_ro("state_size", &ControlInstant::nz)
      .def_ro("signal_size", &ControlInstant::ns)
      .def_ro("period", &ControlInstant::period)
      .def_ro("bad_index", &ControlInstant::bad_index)
      .def_ro("bad_value", &ControlInstant::bad_value)
      .def("reset",
           [](ControlInstant& c, double t0, Vec q, Vec v) -> int {
             if (q.shape(0) != static_cast<size_t>(c.n)) return STEP_Q_SIZE;
             if (v.shape(0) != static_cast<size_t>(c.n)) return STEP_DQ_SIZE;
             if (!std::isfinite(t0)) return STEP_TIME_NOT_FINITE;
             for (int i = 0; i < c.n; ++i)
               if (!std::isfinite(q.data()[i])) { c.bad_index = i; return STEP_Q_NOT_FINITE; }
             for (int i = 0; i < c.n; ++i)
               if (!std::isfinite(v.data()[i])) { c.bad_index = i; return STEP_DQ_NOT_FINITE; }
             try {
               c.reset(t0, q.data(), v.data());
             } catch (const SingularMatrix&) {
               return STEP_SINGULAR;
             }
             return STEP_OK;
           })
      .def("reset_with",
           [](ControlInstant& c, double t0, const VectorXd& z0) {
             if (z0.size() != c.nz)
               throw nb::value_error(("the controller state needs " + std::to_string(c.nz) +
                                      " numbers").c_str());
             c.reset_with(t0, z0);
           })
      .def("step",
           [](ControlInstant& c, double t, Vec q, Vec v, Table ref, long row, Vec tau_applied,
              bool has_applied, Buffer tau) -> int {
             const size_t n = static_cast<size_t>(c.n);
             if (q.shape(0) != n) return STEP_Q_SIZE;
             if (v.shape(0) != n) return STEP_DQ_SIZE;
             if (has_applied && tau_applied.shape(0) != n) return STEP_APPLIED_SIZE;
             if (tau.ndim() != 1 || tau.shape(0) != n) return STEP_OUT_SIZE;
             if (row < 0 || static_cast<size_t>(row + 1) * 9 * c.m > ref.size())
               throw nb::index_error("reference row outside the table");
             if (c.busy) throw std::runtime_error("the controller is stepping in another thread");
             Busy guard(c.busy);
             int code = STEP_OK;
             try {
               nb::gil_scoped_release release;
               try {
                 code = c.step(t, q.data(), v.data(), ref.data() + row * 9 * c.m,
                               has_applied ? tau_applied.data() : nullptr, tau.data());
               } catch (const SingularMatrix&) {
                 code = STEP_SINGULAR;
               } catch (const BarrierCrossed& b) {
                 c.bad_index = b.axis;
                 c.bad_value = b.value;
                 code = STEP_BARRIER;
               } catch (const PluginStopped& s) {
                 code = s.code == 1 ? STEP_PLUGIN_BARRIER : STEP_PLUGIN_LINALG;
               }
             } catch (const PluginFailed&) {   // a plugin's exception: raised here, GIL held
               throw nb::python_error();
             }
             return code;
           })
      .def("signals", [](ControlInstant& c) { return VectorXd(c.output().sig); })
      .def("applied", [](ControlInstant& c) { return VectorXd(c.output().applied); })
      .def("get_state",
           [](ControlInstant& c) {
             nb::dict d;
             d["z"] = VectorXd(c.z);
             d["z_last"] = VectorXd(c.z_last);
             d["q_last"] = VectorXd(c.q_last);
             d["v_last"] = VectorXd(c.v_last);
             d["ref_last"] = c.ref_last;
             d["t_last"] = c.t_last;
             d["started"] = c.started;
             d["have_last"] = c.have_last;
             return d;
           })
      .def("set_state",
           [](ControlInstant& c, const VectorXd& z, const VectorXd& z_last,
              const VectorXd& q_last, const VectorXd& v_last, std::vector<double> ref_last,
              double t_last, bool started, bool have_last) {
             if (z.size() != c.nz || z_last.size() != c.nz || q_last.size() != c.n ||
                 v_last.size() != c.n || ref_last.size() != 9 * static_cast<size_t>(c.m))
               throw nb::value_error("a controller state of other sizes");
             c.z = z;
             c.z_last = z_last;
             c.q_last = q_last;
             c.v_last = v_last;
             c.ref_last = std::move(ref_last);
             c.t_last = t_last;
             c.started = started;
             c.have_last = have_last;
             c.restored();
           });
}
