// pybind11 module wip_wbc._kernel: the compiled tick (kernel.hpp) as wip_wbc.compiled uses it.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <stdexcept>
#include <string>

#include "kernel.hpp"

namespace py = pybind11;
using wip_kernel::ControllerSpec;
using wip_kernel::Kernel;
using wip_kernel::ModelSpec;
using wip_kernel::TaskSpec;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

const double* checked(const Array& a, py::ssize_t size, const char* name) {
  if (a.ndim() != 1 || a.shape(0) != size) {
    throw py::value_error(std::string(name) + ": expected " + std::to_string(size) +
                          " values, got shape " + std::to_string(a.size()));
  }
  return a.data();
}

}  // namespace

PYBIND11_MODULE(_kernel, m) {
  m.doc() = "The whole-body controller tick of wip_wbc compiled (see wip_wbc.compiled).";

  py::class_<ModelSpec>(m, "ModelSpec")
      .def(py::init<>())
      .def_readwrite("planar", &ModelSpec::planar)
      .def_readwrite("nq", &ModelSpec::nq)
      .def_readwrite("nv_full", &ModelSpec::nv_full)
      .def_readwrite("joint_names", &ModelSpec::joint_names)
      .def_readwrite("joint_types", &ModelSpec::joint_types)
      .def_readwrite("joint_parents", &ModelSpec::joint_parents)
      .def_readwrite("joint_axes", &ModelSpec::joint_axes)
      .def_readwrite("joint_placements", &ModelSpec::joint_placements)
      .def_readwrite("inertias", &ModelSpec::inertias)
      .def_readwrite("gravity", &ModelSpec::gravity)
      .def_readwrite("q_neutral", &ModelSpec::q_neutral)
      .def_readwrite("pitch_q", &ModelSpec::pitch_q)
      .def_readwrite("pitch_v", &ModelSpec::pitch_v)
      .def_readwrite("body_q", &ModelSpec::body_q)
      .def_readwrite("body_v", &ModelSpec::body_v)
      .def_readwrite("y0_index", &ModelSpec::y0_index)
      .def_readwrite("n_base", &ModelSpec::n_base)
      .def_readwrite("wheel_radius", &ModelSpec::wheel_radius)
      .def_readwrite("S", &ModelSpec::S)
      .def_readwrite("ee_joints", &ModelSpec::ee_joints)
      .def_readwrite("ee_placements", &ModelSpec::ee_placements)
      .def_readwrite("q_cols", &ModelSpec::q_cols);

  py::class_<TaskSpec>(m, "TaskSpec")
      .def(py::init<>())
      .def_readwrite("kind", &TaskSpec::kind)
      .def_readwrite("ee", &TaskSpec::ee)
      .def_readwrite("axes", &TaskSpec::axes)
      .def_readwrite("row", &TaskSpec::row)
      .def_readwrite("dim", &TaskSpec::dim);

  py::class_<ControllerSpec>(m, "ControllerSpec")
      .def(py::init<>())
      .def_readwrite("kind", &ControllerSpec::kind)
      .def_readwrite("tasks", &ControllerSpec::tasks)
      .def_readwrite("m", &ControllerSpec::m)
      .def_readwrite("kp", &ControllerSpec::kp)
      .def_readwrite("kd", &ControllerSpec::kd)
      .def_readwrite("posture_kp", &ControllerSpec::posture_kp)
      .def_readwrite("posture_kd", &ControllerSpec::posture_kd)
      .def_readwrite("q_nominal", &ControllerSpec::q_nominal)
      .def_readwrite("posture_latched", &ControllerSpec::posture_latched)
      .def_readwrite("pinv_damping", &ControllerSpec::pinv_damping)
      .def_readwrite("P", &ControllerSpec::P)
      .def_readwrite("LF", &ControllerSpec::LF)
      .def_readwrite("PG2", &ControllerSpec::PG2)
      .def_readwrite("eta_index", &ControllerSpec::eta_index)
      .def_readwrite("task_of_eta", &ControllerSpec::task_of_eta)
      .def_readwrite("task_of_mu", &ControllerSpec::task_of_mu)
      .def_readwrite("rates", &ControllerSpec::rates)
      .def_readwrite("lgv_noise", &ControllerSpec::lgv_noise)
      .def_readwrite("ub_noise", &ControllerSpec::ub_noise)
      .def_readwrite("gamma_k", &ControllerSpec::gamma_k)
      .def_readwrite("T", &ControllerSpec::T)
      .def_readwrite("t0", &ControllerSpec::t0)
      .def_readwrite("limits", &ControllerSpec::limits)
      .def_readwrite("balance_task", &ControllerSpec::balance_task)
      .def_readwrite("relaxed_tasks", &ControllerSpec::relaxed_tasks)
      .def_readwrite("relaxation_penalties", &ControllerSpec::relaxation_penalties)
      .def_readwrite("posture_penalty", &ControllerSpec::posture_penalty)
      .def_readwrite("task_weights", &ControllerSpec::task_weights)
      .def_readwrite("w_posture", &ControllerSpec::w_posture)
      .def_readwrite("w_speed", &ControllerSpec::w_speed)
      .def_readwrite("w_reg", &ControllerSpec::w_reg)
      .def_readwrite("eps_abs", &ControllerSpec::eps_abs)
      .def_readwrite("eps_rel", &ControllerSpec::eps_rel)
      .def_readwrite("max_iter", &ControllerSpec::max_iter)
      .def_readwrite("max_iter_in", &ControllerSpec::max_iter_in)
      .def_readwrite("check_duality_gap", &ControllerSpec::check_duality_gap)
      .def_readwrite("verify_primal_tol", &ControllerSpec::verify_primal_tol)
      .def_readwrite("verify_dual_tol", &ControllerSpec::verify_dual_tol);

  py::class_<Kernel>(m, "Kernel")
      .def(py::init<const ModelSpec&, const ControllerSpec&>(), py::arg("model"),
           py::arg("controller"))
      .def(
          "tick",
          [](Kernel& k, const Array& q, const Array& nu, double x, double psi, double theta,
             double theta_dot, double theta_ddot, double tau0, double dt) {
            return k.tick(checked(q, k.n_q(), "q"), checked(nu, k.n_nu(), "nu"), x, psi, theta,
                          theta_dot, theta_ddot, tau0, dt);
          },
          "One tick; returns the status code (-1: non-finite observation), results in out.")
      .def("latch",
           [](Kernel& k, const Array& q, const Array& nu) {
             k.latch(checked(q, k.n_q(), "q"), checked(nu, k.n_nu(), "nu"));
           })
      .def("set_target", &Kernel::set_target)
      .def("target", &Kernel::target)
      .def_property_readonly("targets_latched", &Kernel::targets_latched)
      .def_property_readonly("q_nominal", [](const Kernel& k) { return Eigen::VectorXd(k.q_nominal()); })
      .def_property_readonly("relaxation_events", &Kernel::relaxation_events)
      .def_property_readonly(
          "out",
          [](py::object self) {
            Kernel& k = self.cast<Kernel&>();
            Eigen::VectorXd& out = k.out();
            return py::array_t<double>(out.size(), out.data(), self);  // a view, owner kept
          })
      .def_property_readonly("layout",
                             [](const Kernel& k) {
                               const auto& L = k.layout();
                               py::dict d;
                               d["tau"] = L.tau;
                               d["gamma"] = L.gamma;
                               d["q_ddot"] = L.q_ddot;
                               d["com"] = L.com;
                               d["scalars"] = L.scalars;
                               d["n_scalars"] = wip_kernel::OutLayout::n_scalars;
                               d["V"] = L.V;
                               d["margin"] = L.margin;
                               d["task_error"] = L.task_error;
                               d["mu"] = L.mu;
                               d["slack"] = L.slack;
                               d["residuals"] = L.residuals;
                               d["size"] = L.size;
                               return d;
                             })
      .def(
          "set_probe",
          [](Kernel& k, std::uintptr_t address) {
            k.set_probe(reinterpret_cast<void (*)(int)>(address));
          },
          "Address of a C function void(int) called at a tick's start (0) and end (1); 0: none.");
}
