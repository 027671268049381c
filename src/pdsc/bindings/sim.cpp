// Bindings of the sim stage: the perturbations, a run's spec, the run itself (simulate)
// and Probe, the closed loop at one state.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "pdsc/bindings/bindings.hpp"
#include "pdsc/sim/engine.hpp"
#include "pdsc/sim/perturbations.hpp"
#include "pdsc/sim/run_spec.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace pdsc {
namespace {

void bind_perturbations(nb::module_& m) {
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
}

void bind_run_spec(nb::module_& m) {
  nb::enum_<IntegratorKind>(m, "Integrator", "The integrator of a run (RunSpec.integrator).")
      .value("radau5", IntegratorKind::Radau5)
      .value("rosenbrock4", IntegratorKind::Rosenbrock4);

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
}

// What simulate returns to Python: the logged samples and why the run stopped.
nb::dict result_dict(const RunResult& r) {
  nb::dict out;
  out["X"] = Eigen::MatrixXd(r.X.topRows(r.n_logged));
  out["tau"] = Eigen::MatrixXd(r.tau.topRows(r.n_logged));
  out["failure"] = r.failure;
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
}

void bind_engine(nb::module_& m) {
  nb::enum_<Failure>(m, "Failure", "Why a run stopped early (simulate's \"failure\"); none: it did not.")
      .value("none", Failure::None)
      .value("not_finite", Failure::NotFinite)
      .value("velocity", Failure::Velocity)
      .value("error", Failure::Error)
      .value("stalled", Failure::SolverStalled)
      .value("max_steps", Failure::MaxSteps)
      .value("zoh_failed", Failure::ZohFailed);

  m.def("simulate", [](const RunSpec& spec) {
    RunResult r;
    {
      // The run holds no GIL; every POLL_STEPS steps it takes it back to look for a
      // signal (Ctrl-C), whose Python exception (KeyboardInterrupt) then ends the run.
      nb::gil_scoped_release release;
      r = simulate(spec, [] {
        nb::gil_scoped_acquire acquire;
        if (PyErr_CheckSignals() != 0) throw nb::python_error();
      });
    }
    return result_dict(r);
  }, "spec"_a, "Run the closed loop; the log and why it stopped (pdsc.sim.native words the message).");

  nb::class_<Probe>(m, "Probe")
      .def(nb::init<const RunSpec&>(), nb::keep_alive<1, 2>())
      .def("rhs", &Probe::rhs)
      .def("jacobian", &Probe::jacobian)
      .def("torque", &Probe::torque)
      .def("set_pieces", &Probe::set_pieces);
}

}  // namespace

void bind_sim(nb::module_& m) {
  bind_perturbations(m);
  bind_run_spec(m);
  bind_engine(m);
}

}  // namespace pdsc
