// Python bindings of the compiled closed loop (pdsc/native.py packs and unpacks).
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "pdsc/model/dynamics.hpp"
#include "pdsc/model/kinematics.hpp"
#include "pdsc/sim/engine.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using namespace pdsc;

NB_MODULE(_native, m) {
  m.doc() = "pdsc's closed loop compiled on Pinocchio's C++ API (see pdsc.native)";

  nb::class_<QuinticHermite>(m, "QuinticHermite")
      .def(nb::init<Eigen::VectorXd, Eigen::MatrixXd>(), "breaks"_a, "coef"_a)
      .def("eval3", [](const QuinticHermite& p, double x) {
        Eigen::VectorXd v(p.dim()), d(p.dim()), dd(p.dim());
        p.eval3(x, v, d, dd);
        return nb::make_tuple(v, d, dd);
      });

  nb::class_<Trajectory>(m, "Trajectory")
      .def(nb::init<>())
      .def_rw("bounds", &Trajectory::bounds)
      .def_rw("durations", &Trajectory::durations)
      .def_rw("splines", &Trajectory::splines)
      .def("at", [](const Trajectory& tr, double t) {
        const Eigen::Index n = tr.splines.at(0).dim();
        Eigen::VectorXd q(n), v(n), a(n);
        tr.at(t, q, v, a);
        return nb::make_tuple(q, v, a);
      });

  nb::class_<MasterSegment>(m, "MasterSegment")
      .def(nb::init<>())
      .def_rw("t_start", &MasterSegment::t_start)
      .def_rw("direction", &MasterSegment::direction)
      .def_rw("q_min", &MasterSegment::q_min)
      .def_rw("q_max", &MasterSegment::q_max)
      .def_rw("pieces", &MasterSegment::pieces)
      .def_rw("junctions", &MasterSegment::junctions);

  nb::class_<Reference>(m, "Reference")
      .def(nb::init<>())
      .def_rw("segments", &Reference::segments)
      .def_rw("margin", &Reference::margin)
      .def_rw("blend", &Reference::blend)
      .def("lookup", [](const Reference& r, double t, double q_m, int piece) {
        const Eigen::Index n = r.segments.at(0).pieces.at(0).dim();
        Eigen::VectorXd v(n), d(n), dd(n);
        r.lookup(t, q_m, piece, v, d, dd);
        return nb::make_tuple(v, d, dd);
      });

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

  nb::enum_<LawKind>(m, "LawKind")
      .value("time_domain", LawKind::TimeDomain)
      .value("position_domain", LawKind::PositionDomain);

  nb::class_<LawSpec>(m, "LawSpec")
      .def(nb::init<>())
      .def_rw("kind", &LawSpec::kind)
      .def_rw("Ge", &LawSpec::Ge)
      .def_rw("Ged", &LawSpec::Ged)
      .def_rw("Gz", &LawSpec::Gz)
      .def_rw("TT", &LawSpec::TT)
      .def_rw("master", &LawSpec::master)
      .def_rw("slaves", &LawSpec::slaves)
      .def_rw("Kps_bar", &LawSpec::Kps_bar)
      .def_rw("Kds_bar", &LawSpec::Kds_bar)
      .def_rw("Kp_m", &LawSpec::Kp_m)
      .def_rw("Kd_m", &LawSpec::Kd_m)
      .def_rw("v_min", &LawSpec::v_min)
      .def_rw("floor_smooth", &LawSpec::floor_smooth);

  nb::class_<NoiseSpec>(m, "NoiseSpec")
      .def(nb::init<>())
      .def_rw("re", &NoiseSpec::re)
      .def_rw("im", &NoiseSpec::im)
      .def_rw("omega0", &NoiseSpec::omega0);

  nb::class_<PerturbationSpec>(m, "PerturbationSpec")
      .def(nb::init<>())
      .def_rw("noise", &PerturbationSpec::noise)
      .def_rw("q_step", &PerturbationSpec::q_step)
      .def_rw("q_smoothing", &PerturbationSpec::q_smoothing)
      .def_rw("filtered", &PerturbationSpec::filtered)
      .def_rw("wc", &PerturbationSpec::wc)
      .def_rw("q_meas0", &PerturbationSpec::q_meas0)
      .def_rw("limit", &PerturbationSpec::limit)
      .def_rw("limit_tanh", &PerturbationSpec::limit_tanh)
      .def_rw("step_torque", &PerturbationSpec::step_torque)
      .def_rw("step_t_on", &PerturbationSpec::step_t_on)
      .def_rw("step_rise", &PerturbationSpec::step_rise)
      .def_rw("sine_amplitude", &PerturbationSpec::sine_amplitude)
      .def_rw("sine_frequency", &PerturbationSpec::sine_frequency)
      .def_rw("sine_phase", &PerturbationSpec::sine_phase)
      .def_rw("disturbance_noise", &PerturbationSpec::disturbance_noise);

  nb::class_<RunSpec>(m, "RunSpec")
      .def(nb::init<>())
      .def_rw("model", &RunSpec::model)
      .def_rw("friction", &RunSpec::friction)
      .def_rw("trajectory", &RunSpec::trajectory)
      .def_rw("reference", &RunSpec::reference)
      .def_rw("law", &RunSpec::law)
      .def_rw("perturbation", &RunSpec::perturbation)
      .def_rw("x0", &RunSpec::x0)
      .def_rw("t_log", &RunSpec::t_log)
      .def_rw("windows", &RunSpec::windows)
      .def_rw("rtol", &RunSpec::rtol)
      .def_rw("atol", &RunSpec::atol)
      .def_rw("max_velocity", &RunSpec::max_velocity)
      .def_rw("max_error", &RunSpec::max_error)
      .def_rw("max_steps", &RunSpec::max_steps)
      .def_rw("zoh_rate", &RunSpec::zoh_rate)
      .def_rw("integrator", &RunSpec::integrator);

  m.def("simulate", [](const RunSpec& spec) {
    RunResult r;
    {
      nb::gil_scoped_release release;
      r = simulate(spec);
    }
    nb::dict out;
    out["X"] = Eigen::MatrixXd(r.X.topRows(r.n_logged));
    out["tau"] = Eigen::MatrixXd(r.tau.topRows(r.n_logged));
    out["failure"] = static_cast<int>(r.failure);
    out["joint"] = r.joint;
    out["value"] = r.value;
    out["t_fail"] = r.t_fail;
    out["x_fail"] = r.x_fail;
    out["solver_message"] = r.solver_message;
    out["t_last"] = r.t_last;
    out["x_last"] = r.x_last;
    out["steps"] = r.steps;
    out["rhs_evaluations"] = r.rhs_evaluations;
    out["jacobian_evaluations"] = r.jacobian_evaluations;
    out["events"] = r.events;
    return out;
  }, "spec"_a, "Run the closed loop; the log and why it stopped (pdsc.native words the message).");

  nb::class_<FramePositions>(m, "FramePositions")
      .def(nb::init<const std::string&, std::size_t>(), "model"_a, "frame"_a)
      .def_prop_ro("nv", &FramePositions::nv)
      .def("__call__", [](FramePositions& k, const Eigen::Ref<const RowMatrixXd>& thetas) {
        return k(thetas);
      }, "thetas"_a, "World positions (N, 3) of the frame along joint angles (N, nv).");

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

  nb::class_<Probe>(m, "Probe")
      .def(nb::init<const RunSpec&>(), nb::keep_alive<1, 2>())
      .def("rhs", &Probe::rhs)
      .def("jacobian", &Probe::jacobian)
      .def("torque", &Probe::torque)
      .def("set_pieces", &Probe::set_pieces);
}
