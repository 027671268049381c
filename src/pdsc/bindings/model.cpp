// Bindings of the model stage: friction, forward, task and inverse kinematics, and the
// joint-space dynamics along sampled states.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "pdsc/bindings/bindings.hpp"
#include "pdsc/model/dynamics.hpp"
#include "pdsc/model/friction.hpp"
#include "pdsc/model/kinematics.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace pdsc {
namespace {

void bind_friction(nb::module_& m) {
  nb::class_<Friction>(m, "Friction")
      .def(nb::init<>())
      .def_rw("active", &Friction::active)
      .def_rw("f_c", &Friction::f_c)
      .def_rw("f_s", &Friction::f_s)
      .def_rw("f_t", &Friction::f_t)
      .def_rw("b", &Friction::b)
      .def_rw("d", &Friction::d)
      .def_rw("v_smooth", &Friction::v_smooth)
      .def("torque", [](const Friction& f, const Eigen::VectorXd& v) {
        Eigen::VectorXd out(v.size());
        f.torque(v, out);
        return out;
      })
      .def("derivative", [](const Friction& f, const Eigen::VectorXd& v) {
        Eigen::VectorXd out(v.size());
        f.derivative(v, out);
        return out;
      });
}

void bind_frame_positions(nb::module_& m) {
  nb::class_<FramePositions>(m, "FramePositions")
      .def(nb::init<const std::string&, std::size_t>(), "model"_a, "frame"_a)
      .def_prop_ro("nv", &FramePositions::nv)
      .def("__call__", [](FramePositions& k, const Eigen::Ref<const RowMatrixXd>& thetas) {
        return k(thetas);
      }, "thetas"_a, "World positions (N, 3) of the frame along joint angles (N, nv).");
}

void bind_dynamics(nb::module_& m) {
  nb::class_<JointSpaceDynamics>(m, "JointSpaceDynamics")
      .def(nb::init<const std::string&>(), "model"_a)
      .def_prop_ro("nv", &JointSpaceDynamics::nv)
      .def("terms", [](JointSpaceDynamics& d, const Eigen::Ref<const RowMatrixXd>& theta,
                       const Eigen::Ref<const RowMatrixXd>& theta_dot, bool gravity) {
        RowMatrixXd M, C, G;
        d.terms(theta, theta_dot, gravity, M, C, G);
        return nb::make_tuple(M, C, G);
      }, "theta"_a, "theta_dot"_a, "gravity"_a,
      "M and C (N, nv * nv, each matrix row by row) and G (N, nv; empty without gravity) at N states.")
      .def("aba", &JointSpaceDynamics::aba, "theta"_a, "theta_dot"_a, "tau"_a,
           "Joint accelerations (N, nv) of ABA at N states and torques.");
}

void bind_task_kinematics(nb::module_& m) {
  nb::class_<TaskKinematics>(m, "TaskKinematics")
      .def(nb::init<const std::string&, std::size_t>(), "model"_a, "frame"_a)
      .def_prop_ro("nv", &TaskKinematics::nv)
      .def("set_task", &TaskKinematics::set_task, "rows"_a, "planar"_a, "rotation"_a, "origin"_a, "tool"_a)
      .def("residual", &TaskKinematics::residual, "theta"_a, "pose"_a)
      .def("jacobian", &TaskKinematics::jacobian, "theta"_a)
      .def("dls_path", [](TaskKinematics& k, const Eigen::Ref<const RowMatrixXd>& poses,
                          const Eigen::Ref<const Eigen::VectorXd>& theta0, double tol, int max_iter, double damping) {
        RowMatrixXd out = RowMatrixXd::Zero(poses.rows(), k.nv());
        const Eigen::Index solved = k.dls_path(poses, theta0, tol, max_iter, damping, out);
        return nb::make_tuple(out, solved);
      }, "poses"_a, "theta0"_a, "tol"_a, "max_iter"_a, "damping"_a,
         "DLS IK along poses (N, 3): (angles (N, nv), number of poses solved).")
      .def("flow_path", [](TaskKinematics& k, const Eigen::Ref<const RowMatrixXd>& rates_a,
                           const Eigen::Ref<const RowMatrixXd>& rates_m, const Eigen::Ref<const RowMatrixXd>& rates_b,
                           const Eigen::Ref<const Eigen::VectorXd>& h, const Eigen::Ref<const RowMatrixXd>& poses,
                           const Eigen::Ref<const Eigen::VectorXd>& theta0, double tol, int max_iter, double damping) {
        RowMatrixXd out = RowMatrixXd::Zero(poses.rows(), k.nv());
        const Eigen::Index solved = k.flow_path(rates_a, rates_m, rates_b, h, poses, theta0, tol, max_iter, damping, out);
        return nb::make_tuple(out, solved);
      }, "rates_a"_a, "rates_m"_a, "rates_b"_a, "h"_a, "poses"_a, "theta0"_a, "tol"_a, "max_iter"_a, "damping"_a,
         "Minimum-norm flow (RK4, then DLS per node): (angles (N, nv), number of nodes solved).")
      .def("node_derivatives", [](TaskKinematics& k, const Eigen::Ref<const RowMatrixXd>& thetas,
                                  const Eigen::Ref<const RowMatrixXd>& rates,
                                  const Eigen::Ref<const RowMatrixXd>& accelerations) {
        Eigen::VectorXd sv(thetas.rows());
        RowMatrixXd d1(thetas.rows(), k.nv()), d2(thetas.rows(), k.nv());
        k.node_derivatives(thetas, rates, accelerations, sv, d1, d2);
        return nb::make_tuple(sv, d1, d2);
      }, "thetas"_a, "rates"_a, "accelerations"_a,
         "Per node: (smallest singular value of the task Jacobian, theta', theta''), as JointTrajectory's nodes.");
}

}  // namespace

void bind_model(nb::module_& m) {
  bind_friction(m);
  bind_frame_positions(m);
  bind_dynamics(m);
  bind_task_kinematics(m);
}

}  // namespace pdsc
