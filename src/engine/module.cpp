// udetask._engine: the compiled closed loop (nanobind bindings).  Built against the installed
// `pin` wheel's Pinocchio; the Python side is udetask/sim/compiled.py.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <optional>
#include <stdexcept>

#include <boost/python.hpp>

#include "closed_loop.hpp"
#include "control_instant.hpp"

namespace nb = nanobind;
namespace bp = boost::python;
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

// The pinocchio.Model behind a Python object (Pinocchio's own bindings, Boost.Python): the
// model crosses the seam as itself, never as text.
const pinocchio::Model& pinocchio_model(nb::handle obj, const char* what) {
  bp::object held{bp::handle<>(bp::borrowed(obj.ptr()))};
  bp::extract<const pinocchio::Model&> model(held);
  if (!model.check())
    throw nb::type_error((std::string(what) + " must be a pinocchio.Model").c_str());
  return model();
}

// A robot's nominal model as the engine holds it (udetask.robot.model.Robot.arm): the
// Pinocchio model with the task's frame and axes, and one set of terms for evaluate().
struct BoundArm {
  Arm arm;
  Terms terms;
  BoundArm(const pinocchio::Model& model, int frame_id, std::vector<int> axes, VectorXd origin,
           double threshold, double damping)
      : arm(model, frame_id, std::move(axes), std::move(origin), threshold, damping) {
    terms.resize(arm.n(), arm.m());
    terms.q.setZero(arm.model.nq);
  }
};

// The compiled law of a typed parameter struct (seam.hpp), or a Python law's bridge when
// ``params`` is None.
std::unique_ptr<Law> make_law(nb::handle params, const LawLayout& layout, int n, int m,
                              nb::object plugin) {
  if (params.is_none()) {
    if (!plugin.is_valid() || plugin.is_none())
      throw std::invalid_argument("a Python law needs its bridge");
    return std::make_unique<PythonLaw>(layout, n, m, std::move(plugin));
  }
  UDEParams* ude = nullptr;
  AdaptiveNNParams* nn = nullptr;
  IDCSMCParams* idcsmc = nullptr;
  if (nb::try_cast(params, ude)) return std::make_unique<UDELaw>(layout, *ude, n, m);
  if (nb::try_cast(params, nn)) return std::make_unique<AdaptiveNNLaw>(layout, *nn, n, m);
  if (nb::try_cast(params, idcsmc)) return std::make_unique<IDCSMCLaw>(layout, *idcsmc, n, m);
  throw nb::type_error("a law's parameters are UDEParams, AdaptiveNNParams or IDCSMCParams");
}

Posture checked_posture(const std::optional<Posture>& given, int n) {
  Posture posture;
  if (given) {
    posture = *given;
    posture.active = true;
    posture.check(n);
  }
  return posture;
}

// A compiled law on terms a Python caller gives (the oracle tests' one law step, a Python
// subclass's super().compute()): τ, U(τ), ż, the signals and a crossed barrier (axis < 0:
// none).
struct BoundLaw {
  BoundArm arm;
  std::unique_ptr<Law> law;
  Posture posture;
  Output out;
  BoundLaw(const BoundArm& arm_, nb::handle params, const LawLayout& layout,
           const std::optional<Posture>& posture_)
      : arm(arm_), law(make_law(params, layout, arm_.arm.n(), arm_.arm.m(), nb::object())),
        posture(checked_posture(posture_, arm_.arm.n())) {
    posture.resize(arm.arm.n());
    law->resize(out);
  }
  void read(nb::handle terms) { TermsMirror(nb::borrow(terms), false).read(arm.terms); }
};

// ``fn()``, with the law's and the plugins' stops as a ValueError saying which (a singular
// matrix stays a SingularMatrixError; a plugin's own exception is raised as itself).
template <class Fn>
auto stopped_as_value_error(Fn&& fn) -> decltype(fn()) {
  try {
    return fn();
  } catch (const BarrierCrossed&) {
    throw nb::value_error("a barrier of the control law is crossed");
  } catch (const PluginStopped&) {
    throw nb::value_error("the Python plugin stopped the run here");
  } catch (const PluginFailed&) {
    throw nb::python_error();
  }
}

Settings checked(const Settings& s) {
  require(std::isfinite(s.dt) && s.dt > 0, "Settings.dt", "must be a positive number");
  require(s.steps >= 0 && s.log_stride >= 1 && s.check_every >= 1, "Settings",
          "steps >= 0, log_stride >= 1 and check_every >= 1");
  require(s.on_joint_limit >= 0 && s.on_joint_limit <= 2, "Settings.on_joint_limit",
          "is 0 (ignore), 1 (warn) or 2 (stop)");
  if (s.sampled)
    require(s.period >= 1 && s.delay >= 0, "Settings", "period >= 1 and delay >= 0 steps");
  return s;
}

std::tuple<VectorXd, VectorXd, VectorXd, VectorXd, int, double> law_answer(
    BoundLaw& b, double t, nb::handle terms, Table ref, const VectorXd& z, bool want_signals) {
  const int m = b.arm.arm.m();
  if (ref.size() != 9 * static_cast<size_t>(m))
    throw nb::value_error(("the reference row needs 9 x " + std::to_string(m) + " numbers")
                              .c_str());
  if (z.size() != b.law->state_size)
    throw nb::value_error(("the law's state needs " + std::to_string(b.law->state_size) +
                           " numbers").c_str());
  b.read(terms);
  b.law->time = t;
  b.law->want_signals = want_signals;
  const VectorXd* tau0 = nullptr;
  if (b.posture.active && b.arm.arm.n() > m) tau0 = &b.posture.torque(b.arm.arm, b.arm.terms);
  try {
    b.law->compute(b.arm.terms, ref.data(), z, tau0, b.out);
  } catch (const BarrierCrossed& crossed) {
    return {VectorXd(), VectorXd(), VectorXd(), VectorXd(), crossed.axis, crossed.value};
  }
  return {b.out.tau, b.out.applied, b.out.zdot, b.out.sig, -1, 0.0};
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
      .value("PLUGIN_LINALG", PLUGIN_LINALG)
      .value("PLUGIN_FAILED", PLUGIN_FAILED);

  // M or the task-space inertia is not positive definite: a numpy LinAlgError, as numpy's
  // own inverse would raise (udetask's Python catches that type, never a message)
  nb::exception<SingularMatrix>(mod, "SingularMatrixError",
                                nb::module_::import_("numpy.linalg").attr("LinAlgError"));
  // the NSDF of eqs. (8)-(15) and its partial derivatives at one (K, y, a(t), b(t)) and the
  // boundaries' time derivatives: (ζ, ζ_y, ζ_t, ζ_yy, ζ_yt, ζ_tt)
  mod.def("nsdf", [](double K, double y, double a, double a_dot, double a_ddot, double b,
                     double b_dot, double b_ddot) {
    const NSDF r = nsdf_scalar(K, y, a, a_dot, a_ddot, b, b_dot, b_ddot);
    return std::make_tuple(r.zeta, r.zeta_y, r.zeta_t, r.zeta_yy, r.zeta_yt, r.zeta_tt);
  });

  // ---- the typed seam (seam.hpp): one struct per law, the posture, the plant, the loop
  nb::class_<LawLayout>(mod, "LawLayout")
      .def(nb::init<>())
      .def_rw("state_offsets", &LawLayout::state_offsets)
      .def_rw("signal_offsets", &LawLayout::signal_offsets)
      .def_rw("state_size", &LawLayout::state_size)
      .def_rw("signal_size", &LawLayout::signal_size)
      .def_rw("torque_limit", &LawLayout::torque_limit);
  nb::class_<UDEParams>(mod, "UDEParams")
      .def(nb::init<>())
      .def_rw("c1", &UDEParams::c1)
      .def_rw("c2", &UDEParams::c2)
      .def_rw("inv_T", &UDEParams::inv_T)
      .def_rw("K", &UDEParams::K)
      .def_rw("robust", &UDEParams::robust)
      .def_rw("sign", &UDEParams::sign)
      .def_rw("literal", &UDEParams::literal);
  nb::class_<AdaptiveNNParams>(mod, "AdaptiveNNParams")
      .def(nb::init<>())
      .def_rw("K1", &AdaptiveNNParams::K1)
      .def_rw("K2", &AdaptiveNNParams::K2)
      .def_rw("P1", &AdaptiveNNParams::P1)
      .def_rw("P2", &AdaptiveNNParams::P2)
      .def_rw("L_inv", &AdaptiveNNParams::L_inv)
      .def_rw("Mx_bar", &AdaptiveNNParams::Mx_bar)
      .def_rw("Mx_bar_inv", &AdaptiveNNParams::Mx_bar_inv)
      .def_rw("input_scale", &AdaptiveNNParams::input_scale)
      .def_rw("centers", &AdaptiveNNParams::centers)
      .def_rw("inv_width2", &AdaptiveNNParams::inv_width2)
      .def_rw("inv_norm4", &AdaptiveNNParams::inv_norm4)
      .def_rw("Gamma1", &AdaptiveNNParams::Gamma1)
      .def_rw("Gamma2", &AdaptiveNNParams::Gamma2)
      .def_rw("delta1", &AdaptiveNNParams::delta1)
      .def_rw("delta2", &AdaptiveNNParams::delta2)
      .def_rw("lambda_tau", &AdaptiveNNParams::lambda_tau)
      .def_rw("lambda1", &AdaptiveNNParams::lambda1)
      .def_rw("lambda2", &AdaptiveNNParams::lambda2)
      .def_rw("beta", &AdaptiveNNParams::beta);
  nb::class_<IDCSMCParams>(mod, "IDCSMCParams")
      .def(nb::init<>())
      .def_rw("Kp", &IDCSMCParams::Kp)
      .def_rw("Kd", &IDCSMCParams::Kd)
      .def_rw("Ks", &IDCSMCParams::Ks)
      .def_rw("k1", &IDCSMCParams::k1)
      .def_rw("inv_eps", &IDCSMCParams::inv_eps);
  nb::class_<Posture>(mod, "Posture")
      .def(nb::init<>())
      .def_rw("stiffness", &Posture::stiffness)
      .def_rw("damping", &Posture::damping)
      .def_rw("reference", &Posture::reference)
      .def_rw("continuous", &Posture::continuous)
      .def_rw("limit_gain", &Posture::limit_gain)
      .def_rw("has_edges", &Posture::has_edges)
      .def_rw("low", &Posture::low)
      .def_rw("high", &Posture::high)
      .def_rw("hold", &Posture::hold)
      .def_rw("target", &Posture::target)
      .def_rw("hold_stiffness", &Posture::hold_stiffness)
      .def_rw("hold_damping", &Posture::hold_damping);
  nb::enum_<PlantKind>(mod, "PlantKind")
      .value("SCALED", PlantKind::SCALED)
      .value("INERTIAL", PlantKind::INERTIAL)
      .value("MUJOCO", PlantKind::MUJOCO)
      .value("PYTHON", PlantKind::PYTHON);
  nb::class_<MujocoHandles>(mod, "MujocoHandles")
      .def(nb::init<>())
      .def_rw("forward", &MujocoHandles::forward)
      .def_rw("model", &MujocoHandles::model)
      .def_rw("data", &MujocoHandles::data)
      .def_rw("qpos", &MujocoHandles::qpos)
      .def_rw("qvel", &MujocoHandles::qvel)
      .def_rw("qacc", &MujocoHandles::qacc)
      .def_rw("qfrc_applied", &MujocoHandles::qfrc_applied)
      .def_rw("angle_q", &MujocoHandles::angle_q)
      .def_rw("continuous", &MujocoHandles::continuous)
      .def_rw("qposadr", &MujocoHandles::qposadr)
      .def_rw("dofadr", &MujocoHandles::dofadr)
      .def_rw("mujoco_nq", &MujocoHandles::mujoco_nq)
      .def_rw("mujoco_nv", &MujocoHandles::mujoco_nv)
      .def_rw("config_nq", &MujocoHandles::config_nq);
  nb::class_<PlantParams>(mod, "PlantParams")
      .def(nb::init<>())
      .def_rw("kind", &PlantParams::kind)
      .def_rw("torque_limit", &PlantParams::torque_limit)
      .def_rw("inertia", &PlantParams::inertia)
      .def_rw("coriolis", &PlantParams::coriolis)
      .def_rw("gravity", &PlantParams::gravity)
      .def_rw("friction", &PlantParams::friction)
      .def_rw("viscous", &PlantParams::viscous)
      .def_rw("coulomb", &PlantParams::coulomb)
      .def_rw("smoothing", &PlantParams::smoothing)
      .def_rw("actuator", &PlantParams::actuator)
      .def_rw("time_constant", &PlantParams::time_constant)
      .def_rw("rate_limited", &PlantParams::rate_limited)
      .def_rw("rate_limit", &PlantParams::rate_limit)
      .def_rw("mujoco", &PlantParams::mujoco);
  nb::class_<Settings>(mod, "Settings")
      .def(nb::init<>())
      .def_rw("dt", &Settings::dt)
      .def_rw("max_velocity", &Settings::max_velocity)
      .def_rw("max_torque", &Settings::max_torque)
      .def_rw("singular_threshold", &Settings::singular_threshold)
      .def_rw("accuracy_tolerance", &Settings::accuracy_tolerance)
      .def_rw("steps", &Settings::steps)
      .def_rw("log_stride", &Settings::log_stride)
      .def_rw("check_every", &Settings::check_every)
      .def_rw("strict", &Settings::strict)
      .def_rw("on_joint_limit", &Settings::on_joint_limit)
      .def_rw("sampled", &Settings::sampled)
      .def_rw("period", &Settings::period)
      .def_rw("delay", &Settings::delay)
      .def_rw("noise_q", &Settings::noise_q)
      .def_rw("noise_dq", &Settings::noise_dq)
      .def_rw("quantization", &Settings::quantization)
      .def_rw("coriolis_matrix", &Settings::coriolis_matrix);
  // a run's exact per-step figures (read-only)
  nb::class_<Stats>(mod, "Stats")
      .def_ro("peak_commanded", &Stats::peak_commanded)
      .def_ro("peak_applied", &Stats::peak_applied)
      .def_ro("saturated_steps", &Stats::saturated_steps)
      .def_ro("steps", &Stats::steps)
      .def_prop_ro("limit_worst", [](const Stats& s) {
        return std::vector<double>(s.limit_worst, s.limit_worst + 8); })
      .def_prop_ro("limit_steps", [](const Stats& s) {
        return std::vector<long>(s.limit_steps, s.limit_steps + 2); })
      .def_ro("max_local_error", &Stats::max_local_error)
      .def_ro("max_local_error_time", &Stats::max_local_error_time)
      .def_prop_ro("margin", [](const Stats& s) {
        return std::vector<double>(s.margin, s.margin + 3); })
      .def_prop_ro("damped", [](const Stats& s) {
        return std::vector<double>(s.damped, s.damped + 2); })
      .def_prop_ro("violation", [](const Stats& s) {
        return std::vector<double>(s.violation, s.violation + 5); });

  // ---- the parts, one function each (what the product's Python calls, and what the numpy
  // oracles of tests/oracles are checked against)
  // A⁻¹ of a small SPD A as the terms compute it (terms.hpp), None where it refuses A;
  // ``unrolled=False`` takes the any-size loops whatever n is (the two agree bit for bit)
  mod.def("spd_inverse", [](const MatrixXd& A, bool unrolled) -> std::optional<MatrixXd> {
        if (A.rows() != A.cols()) throw nb::value_error("spd_inverse needs a square matrix");
        MatrixXd out, factor, inverse_factor;
        if (!spd_inverse(A, out, factor, inverse_factor, unrolled)) return std::nullopt;
        return out;
      }, nb::arg("A"), nb::arg("unrolled") = true);
  nb::class_<BoundArm>(mod, "Arm")
      .def(nb::new_([](nb::handle model, int frame_id, std::vector<int> axes, VectorXd origin,
                       double threshold, double damping) {
             return new BoundArm(pinocchio_model(model, "Arm's model"), frame_id,
                                 std::move(axes), std::move(origin), threshold, damping);
           }),
           nb::arg("model"), nb::arg("frame_id"), nb::arg("axes"), nb::arg("origin"),
           nb::arg("damping_threshold"), nb::arg("damping"))
      .def_prop_ro("n", [](const BoundArm& a) { return a.arm.n(); })
      .def_prop_ro("m", [](const BoundArm& a) { return a.arm.m(); })
      .def_prop_ro("nq", [](const BoundArm& a) { return static_cast<int>(a.arm.model.nq); })
      // whether the lighter passes take udetask's kinematics for one-degree-of-freedom joints
      // (one_dof_kinematics.hpp) instead of Pinocchio's (the tests check which one ran)
      .def_prop_ro("one_dof_kinematics", [](const BoundArm& a) { return a.arm.one_dof; })
      // the terms at (q, q̇) into a Python TaskTerms (udetask.robot.task_space); ValueError
      // where M or J M⁻¹ Jᵀ is not positive definite
      // (coriolis_matrix=False: the closed loop's lighter passes, C left zero: what the
      // built-in laws are computed from, checked against the full terms in the tests)
      .def("evaluate",
           [](BoundArm& a, const VectorXd& q, const VectorXd& v, nb::handle out,
              bool coriolis_matrix) {
             if (q.size() != a.arm.model.nq || v.size() != a.arm.n())
               throw nb::value_error(("evaluate needs q of size " +
                                      std::to_string(a.arm.model.nq) + " and q̇ of size " +
                                      std::to_string(a.arm.n())).c_str());
             TermsMirror mirror(nb::borrow(out));
             a.arm.coriolis_matrix = coriolis_matrix;
             a.arm.evaluate(q, v, a.terms);   // SingularMatrix: SingularMatrixError
             mirror.fill(a.terms);
           },
           nb::arg("q"), nb::arg("v"), nb::arg("out"), nb::arg("coriolis_matrix") = true)
      .def("angles", [](const BoundArm& a, const VectorXd& q) {
        VectorXd out(a.arm.n());
        a.arm.angles(q, out);
        return out;
      });
  nb::class_<BoundLaw>(mod, "Law")
      .def(nb::new_([](const BoundArm& arm, nb::handle params, const LawLayout& layout,
                       std::optional<Posture> posture) {
             if (params.is_none()) throw nb::type_error("Law takes a compiled law's parameters");
             return new BoundLaw(arm, params, layout, posture);
           }),
           nb::arg("arm"), nb::arg("params"), nb::arg("layout"), nb::arg("posture").none())
      .def_prop_ro("state_size", [](const BoundLaw& b) { return b.law->state_size; })
      .def("initial_state",
           [](BoundLaw& b, nb::handle terms) {
             b.read(terms);
             VectorXd z;
             b.law->initial_state(b.arm.terms, z);
             return z;
           })
      // (τ, U(τ), ż, signals, barrier axis, barrier value) at the Python terms ``terms``
      .def("compute", &law_answer, nb::arg("t"), nb::arg("terms"), nb::arg("ref"),
           nb::arg("z"), nb::arg("want_signals"));
  // τ0 of the null-space posture at the Python terms (a Python law's posture term)
  mod.def("posture_torque", [](const BoundArm& arm, Posture posture, nb::handle terms) {
    posture.active = true;
    posture.check(arm.arm.n());
    posture.resize(arm.arm.n());
    Terms t;
    t.resize(arm.arm.n(), arm.arm.m());
    t.q.setZero(arm.arm.model.nq);
    TermsMirror(nb::borrow(terms), false).read(t);
    return VectorXd(posture.torque(arm.arm, t));
  });
  // one plant evaluation: (q̈, the torque on the joints, τ̇_a) at the Python terms
  nb::class_<Plant>(mod, "Plant")
      .def(nb::new_([](const PlantParams& params, int n, nb::handle model, nb::object owner) {
             const pinocchio::Model* true_model =
                 model.is_none() ? nullptr : &pinocchio_model(model, "the plant's model");
             if (params.kind == PlantKind::PYTHON)
               throw nb::type_error("Plant is a compiled plant (SCALED, INERTIAL or MUJOCO)");
             if (params.kind == PlantKind::MUJOCO && owner.is_none())
               throw nb::value_error("a MuJoCo plant needs the owner of its mjModel and mjData "
                                     "(kept alive while it is used)");
             return new Plant(params, n, true_model, std::move(owner));
           }),
           nb::arg("params"), nb::arg("n"), nb::arg("model").none(),
           nb::arg("owner").none() = nb::none())
      .def("respond_with",
           [](Plant& plant, nb::handle terms, const VectorXd& tau, const VectorXd& tau_d,
              const VectorXd& torque) {
             const int n = static_cast<int>(plant.limit.size());
             if (tau.size() != n || tau_d.size() != n ||
                 torque.size() != (plant.actuator ? n : 0))
               throw nb::value_error("respond_with needs τ, τ_d (and τ_a with actuators) of "
                                     "the arm's size");
             nb::object obj = nb::borrow(terms);
             Terms t;
             t.resize(n, static_cast<int>(nb::len(nb::object(obj.attr("x")))));
             t.q.setZero(static_cast<Eigen::Index>(nb::len(nb::object(obj.attr("q")))));
             TermsMirror(obj, false).read(t);
             VectorXd a(n), applied(n), rate = VectorXd::Zero(plant.actuator ? n : 0);
             plant.respond_with(t, tau, tau_d.data(), torque, a, applied, rate);
             return std::make_tuple(a, applied, rate);
           });
  nb::class_<ClosedLoop>(mod, "ClosedLoop")
      .def(nb::new_([](const BoundArm& arm, nb::handle law_params, const LawLayout& layout,
                       std::optional<Posture> posture, const PlantParams& plant_params,
                       nb::handle plant_model, const Settings& settings, VectorXd lower,
                       VectorXd upper, VectorXd velocity, nb::object law_plugin,
                       nb::object plant_plugin) {
             const int n = arm.arm.n(), m = arm.arm.m();
             const pinocchio::Model* true_model =
                 plant_model.is_none() ? nullptr
                                       : &pinocchio_model(plant_model, "the plant's model");
             if (lower.size() != n || upper.size() != n || velocity.size() != n)
               throw nb::value_error("the joint limits need one entry per joint");
             return new ClosedLoop(arm.arm, make_law(law_params, layout, n, m,
                                                     std::move(law_plugin)),
                                   checked_posture(posture, n),
                                   Plant(plant_params, n, true_model, std::move(plant_plugin)),
                                   checked(settings), std::move(lower), std::move(upper),
                                   std::move(velocity));
           }),
           nb::arg("arm"), nb::arg("law_params").none(), nb::arg("layout"),
           nb::arg("posture").none(), nb::arg("plant_params"), nb::arg("plant_model").none(),
           nb::arg("settings"), nb::arg("lower"), nb::arg("upper"), nb::arg("velocity"),
           nb::arg("law_plugin").none(), nb::arg("plant_plugin").none())
      .def_ro("width", &ClosedLoop::width)
      .def("initial_state",   // SingularMatrix: SingularMatrixError
           [](ClosedLoop& c, const VectorXd& q0, const VectorXd& v0) {
             return c.initial_state(q0, v0);
           })
      .def("derivative",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z,
              const VectorXd& p, Table ref, Table dist) {
             return stopped_as_value_error(
                 [&] { return c.derivative(q, v, z, p, ref.data(), dist.data()); });
           })
      .def("initial_actuator",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z,
              Table ref) {
             return stopped_as_value_error(
                 [&] { return c.initial_actuator(q, v, z, ref.data()); });
           })
      .def("time_parts",
           [](ClosedLoop& c, const VectorXd& q, const VectorXd& v, const VectorXd& z,
              Table ref, Table dist, int repeats) {
             return stopped_as_value_error(
                 [&] { return c.time_parts(q, v, z, ref.data(), dist.data(), repeats); });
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
             {
               // the GIL is released for the block unless a Python plugin runs in it (which
               // would take it back at every stage)
               std::optional<nb::gil_scoped_release> release;
               if (!c.runs_python()) release.emplace();
               s = c.advance(k_begin, k_last, base, ref_half.data(), dist_half.data(),
                             ref_quarter.data(), dist_quarter.data(), noise.data(), log.data(),
                             rows_before, interrupt_at, rows, k_end);
             }
             // a plugin's answer refused in C++ (PluginFailed: the Python error is set): the
             // run stops PLUGIN_FAILED with its rows, the exception handed back as the fifth
             // item (None otherwise; a bridge's own failure is kept by the bridge)
             nb::object error = nb::none();
             if (PyErr_Occurred()) {
               nb::python_error e;
               error = nb::borrow(e.value());
             }
             return std::make_tuple(static_cast<Code>(s.code), s.info, rows, k_end, error);
           })
      .def("stats", [](ClosedLoop& c) { return c.stats; });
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
      .value("PLUGIN_LINALG", STEP_PLUGIN_LINALG)
      .value("SINGULAR_JACOBIAN", STEP_SINGULAR_JACOBIAN)
      .value("OUTSIDE_BOX", STEP_OUTSIDE_BOX)
      .value("TAU_NOT_FINITE", STEP_TAU_NOT_FINITE)
      .value("STATE_NOT_FINITE", STEP_STATE_NOT_FINITE)
      .value("TOO_FAST", STEP_TOO_FAST)
      .value("TAU_TOO_LARGE", STEP_TAU_TOO_LARGE);
  nb::class_<ControlInstant>(mod, "ControlInstant")
      .def(nb::new_([](const BoundArm& arm, nb::handle law_params, const LawLayout& layout,
                       std::optional<Posture> posture, double period, nb::object law_plugin) {
             const int n = arm.arm.n(), m = arm.arm.m();
             return new ControlInstant(arm.arm, make_law(law_params, layout, n, m,
                                                         std::move(law_plugin)),
                                       checked_posture(posture, n), period);
           }),
           nb::arg("arm"), nb::arg("law_params").none(), nb::arg("layout"),
           nb::arg("posture").none(), nb::arg("period"), nb::arg("law_plugin").none())
      .def_ro("n", &ControlInstant::n)
      .def_ro("m", &ControlInstant::m)
      .def_ro("state_size", &ControlInstant::nz)
      .def_ro("signal_size", &ControlInstant::ns)
      .def_ro("period", &ControlInstant::period)
      .def_ro("bad_index", &ControlInstant::bad_index)
      .def_ro("bad_value", &ControlInstant::bad_value)
      .def_rw("singular_threshold", &ControlInstant::singular_threshold)
      .def_rw("feasible_output", &ControlInstant::feasible_output)
      .def_rw("max_velocity", &ControlInstant::max_velocity)
      .def_rw("max_torque", &ControlInstant::max_torque)
      .def_ro("damped_t", &ControlInstant::damped_t)
      .def_ro("damped_sigma", &ControlInstant::damped_sigma)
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
                 if (s.code != PLUGIN_STOP_BARRIER && s.code != PLUGIN_STOP_SINGULAR)
                   // a bridge in a simulated run's mode (its failures as stops): a user's loop
                   // gets the plugin's exception itself from a bridge not in that mode
                   throw std::logic_error("a Python law's bridge made for a simulated run "
                                          "answered a failure to a user's loop");
                 code = s.code == PLUGIN_STOP_BARRIER ? STEP_PLUGIN_BARRIER : STEP_PLUGIN_LINALG;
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
