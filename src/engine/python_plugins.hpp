// Python plugins inside the compiled loop: a control law or a plant written in Python (a
// Controller or Plant subclass without a compiled counterpart) is called
// from the C++ loop at every stage, with the GIL held for its own part only.  The engine fills
// a Python TaskTerms (udetask.robot.task_space) whose numpy arrays it holds, then calls the
// plugin's bridge (udetask.sim.plugins): the plugin sees the same terms as in Python, and the
// loop, the other laws' maths, the plant and every check stay in C++.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "law.hpp"
#include "terms.hpp"

namespace udetask {

namespace nb = nanobind;
using PyArray = nb::ndarray<double, nb::c_contig, nb::device::cpu>;

// A Python plugin raised an exception that is not a stop of the run: it is restored as the
// thread's Python error and re-raised by the binding once the loop has returned.
struct PluginFailed {};
// A plugin's law is undefined here (BarrierBroken) or a matrix of it is singular
// (LinAlgError): the bridge keeps the message, the run stops with it.
struct PluginStopped {
  int code;  // 1 barrier, 2 singular matrix
};

// The Python TaskTerms the engine writes before each plugin call (row-major numpy arrays).
class TermsMirror {
 public:
  TermsMirror() = default;
  // ``for_writing``: the engine fills the arrays (fill()), so each must be a C-contiguous
  // float64 array it can write into in place; a mirror only read (read()) takes any array
  // numpy can convert, the converted copy held for the mirror's life.
  explicit TermsMirror(nb::object terms, bool for_writing = true)
      : obj(std::move(terms)), writable(for_writing) {
    q = data("q"); v = data("v"); M = data("M"); M_inv = data("M_inv"); C = data("C");
    Cv = data("Cv"); g = data("g"); J = data("J"); J_dot = data("J_dot"); x = data("x");
    Lam = data("task_inertia"); Lam_inv = data("task_inertia_inv");
    force_map = data("force_map"); vec = data("vec"); J6 = data("frame_jacobian");
    R = data("rotation");
  }

  // The arrays are still the ones the engine writes (a plugin that rebinds an attribute of the
  // terms, e.g. by Robot.evaluate(..., out=terms), is refused rather than fed stale values).
  void check() const {
    for (const auto& [name, array] : held)
      if (!obj.attr(name).is(array)) {
        const std::string message = std::string("a Python plugin rebound TaskTerms.") + name +
                                    ", which the compiled loop fills: write into it instead";
        PyErr_SetString(PyExc_ValueError, message.c_str());
        throw PluginFailed{};
      }
  }
  bool active() const { return obj.is_valid(); }

  // The terms of ``t`` into the Python object (call with the GIL held).  The bridges' terms
  // (udetask.robot.task_space.HeldTerms) refuse a rebinding themselves, so the arrays are
  // checked once, not at every stage.
  void fill(const Terms& t) {
    if (!sizes_checked) {
      check();
      check_sizes(t);
      sizes_checked = true;
    }
    const int n = t.n, m = t.m;
    std::copy(t.q.data(), t.q.data() + t.q.size(), q);
    std::copy(t.v.data(), t.v.data() + n, v);
    rows(t.M, M); rows(t.M_inv, M_inv); rows(t.C, C);
    std::copy(t.Cv.data(), t.Cv.data() + n, Cv);
    std::copy(t.g.data(), t.g.data() + n, g);
    rows(t.J, J); rows(t.J_dot, J_dot);
    std::copy(t.x.data(), t.x.data() + m, x);
    rows(t.Lam, Lam); rows(t.Lam_inv, Lam_inv); rows(t.force_map, force_map);
    // vec = (J̇ q̇, ẋ, μ, g_x, Λ̇ẋ), the TaskTerms' five task vectors
    const VectorXd* five[5] = {&t.J_dot_v, &t.x_dot, &t.mu, &t.g_x, &t.lamdot_xdot};
    for (int r = 0; r < 5; ++r) std::copy(five[r]->data(), five[r]->data() + m, vec + r * m);
    rows(t.J6, J6);
    rows(t.R, R);
    obj.attr("sigma_min") = t.sigma;
    obj.attr("damped") = t.damped;
  }

  // The terms of the Python object into ``t`` (sized n, m; call with the GIL held): what a
  // Python caller gives a compiled law, posture or plant (a subclass's super().compute()).
  // Arrays of other sizes are refused naming the attribute.
  void read(Terms& t) const {
    const int n = t.n, m = t.m;
    check_sizes(t);
    t.q = Eigen::Map<const VectorXd>(q, t.q.size());
    t.v = Eigen::Map<const VectorXd>(v, n);
    unrows(M, t.M); unrows(M_inv, t.M_inv); unrows(C, t.C);
    t.Cv = Eigen::Map<const VectorXd>(Cv, n);
    t.g = Eigen::Map<const VectorXd>(g, n);
    unrows(J, t.J); unrows(J_dot, t.J_dot);
    t.x = Eigen::Map<const VectorXd>(x, m);
    unrows(Lam, t.Lam); unrows(Lam_inv, t.Lam_inv); unrows(force_map, t.force_map);
    VectorXd* five[5] = {&t.J_dot_v, &t.x_dot, &t.mu, &t.g_x, &t.lamdot_xdot};
    for (int r = 0; r < 5; ++r) *five[r] = Eigen::Map<const VectorXd>(vec + r * m, m);
    unrows(J6, t.J6);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) t.R(i, j) = R[3 * i + j];
    t.sigma = nb::cast<double>(obj.attr("sigma_min"));
    t.damped = nb::cast<bool>(obj.attr("damped"));
    t.p.noalias() = t.Lam * t.x_dot;   // the task momentum, as Arm::evaluate forms it
  }

 private:
  std::vector<std::pair<const char*, size_t>> sizes;   // each array's number of entries
  bool sizes_checked = false;
  bool writable = true;
  std::vector<nb::object> converted;   // a read mirror's converted copies, kept alive

  // Every array of the Python terms has the size of ``t``'s (refused naming the first that
  // has not: a TaskTerms of another arm is never read or written past its end).
  void check_sizes(const Terms& t) const {
    const int n = t.n, m = t.m;
    expect("q", t.q.size()); expect("v", n); expect("M", n * n); expect("M_inv", n * n);
    expect("C", n * n); expect("Cv", n); expect("g", n); expect("J", m * n);
    expect("J_dot", m * n); expect("x", m); expect("task_inertia", m * m);
    expect("task_inertia_inv", m * m); expect("force_map", m * n); expect("vec", 5 * m);
    expect("frame_jacobian", 6 * n); expect("rotation", 9);
  }
  void expect(const char* name, Eigen::Index size) const {
    for (const auto& [held_name, held_size] : sizes)
      if (std::string(held_name) == name && held_size != static_cast<size_t>(size))
        throw std::invalid_argument(std::string("TaskTerms.") + name + " has " +
                                    std::to_string(held_size) + " entries, the arm needs " +
                                    std::to_string(size));
  }
  template <class Mat>
  static void unrows(const double* in, Mat& A) {
    for (Eigen::Index i = 0; i < A.rows(); ++i)
      for (Eigen::Index j = 0; j < A.cols(); ++j) A(i, j) = in[i * A.cols() + j];
  }

  nb::object obj;
  double *q = nullptr, *v = nullptr, *M = nullptr, *M_inv = nullptr, *C = nullptr;
  double *Cv = nullptr, *g = nullptr, *J = nullptr, *J_dot = nullptr, *x = nullptr;
  double *Lam = nullptr, *Lam_inv = nullptr, *force_map = nullptr, *vec = nullptr;
  double *J6 = nullptr, *R = nullptr;

  std::vector<std::pair<const char*, nb::object>> held;   // each array, kept alive

  double* data(const char* name) {
    nb::object array = obj.attr(name);
    held.emplace_back(name, array);
    // written: no conversion (the engine would write into a copy); read: the converted copy
    // is held with the mirror, so its data outlives every read
    PyArray a;
    if (!nb::try_cast<PyArray>(array, a, false)) {
      if (writable || !nb::try_cast<PyArray>(array, a, true))
        throw std::invalid_argument(std::string("TaskTerms.") + name +
                                    " must be a C-contiguous float64 numpy array (the "
                                    "engine writes into it in place)");
      converted.push_back(nb::cast(a));
    }
    sizes.emplace_back(name, a.size());
    return a.data();
  }
  template <class Mat>
  static void rows(const Mat& A, double* out) {
    for (Eigen::Index i = 0; i < A.rows(); ++i)
      for (Eigen::Index j = 0; j < A.cols(); ++j) out[i * A.cols() + j] = A(i, j);
  }
};

// Calls a bridge (GIL held by the caller): an int answer is a stop the bridge recorded
// (PluginStopped), an exception is restored and re-raised once the loop returns.
template <class... Args>
inline nb::object call_plugin(const nb::object& fn, Args&&... args) {
  nb::object r;
  try {
    r = fn(std::forward<Args>(args)...);
  } catch (nb::python_error& e) {
    e.restore();
    throw PluginFailed{};
  }
  if (nb::isinstance<nb::int_>(r)) throw PluginStopped{nb::cast<int>(r)};
  return r;
}

// A plugin's answer into ``to`` (sized by the engine): anything but a float64 vector of that
// size is refused as a ValueError of the plugin (never a read past its buffer).
inline void copy_out(const nb::handle& array, VectorXd& to, const char* what) {
  PyArray a;
  if (!nb::try_cast<PyArray>(array, a) || a.ndim() != 1 ||
      a.shape(0) != static_cast<size_t>(to.size())) {
    const std::string message = std::string("a Python plugin returned ") + what +
                                " that is not a float64 vector of length " +
                                std::to_string(to.size());
    PyErr_SetString(PyExc_ValueError, message.c_str());
    throw PluginFailed{};
  }
  to = Eigen::Map<const VectorXd>(a.data(), static_cast<Eigen::Index>(a.size()));
}

// A control law written in Python (udetask.sim.plugins.LawBridge): τ, ż and the signals.
class PythonLaw : public Law {
 public:
  PythonLaw(const LawLayout& layout, int n_, int m_, nb::object bridge_)
      : Law(layout, n_, m_), bridge(std::move(bridge_)) {
    nb::gil_scoped_acquire gil;
    mirror = TermsMirror(bridge.attr("terms"));
    z_in = nb::cast<PyArray>(bridge.attr("state")).data();
    ref_in = nb::cast<PyArray>(bridge.attr("reference")).data();
    call = bridge.attr("compute");
  }

  bool reads_coriolis_matrix() const override { return true; }   // TaskTerms.C

  void compute(const Terms& t, const double* ref, const VectorXd& z, const VectorXd*,
               Output& out) override {
    nb::gil_scoped_acquire gil;
    mirror.fill(t);
    std::copy(ref, ref + 9 * m, ref_in);
    std::copy(z.data(), z.data() + z.size(), z_in);
    nb::object r = call_plugin(call, time, want_signals);
    nb::tuple answer = nb::cast<nb::tuple>(r);
    copy_out(answer[0], out.tau, "a torque");
    copy_out(answer[1], out.zdot, "a state derivative");
    if (want_signals) copy_out(answer[2], out.sig, "signals");
    saturate(out.tau, limit, out.applied);   // U(τ) of eq. (2), as the built-in laws report
  }

 private:
  nb::object bridge, call;
  TermsMirror mirror;
  double *z_in = nullptr, *ref_in = nullptr;
};

}  // namespace udetask
