// What a run of the closed loop is given (RunSpec), read by the closed loop (closed_loop.cpp)
// and by the engine (engine.cpp), and Probe: the closed loop of a spec at one state, for the
// tests against the Python pieces (defined in closed_loop.cpp).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "pdsc/control/laws.hpp"
#include "pdsc/model/friction.hpp"
#include "pdsc/motion/reference.hpp"
#include "pdsc/motion/trajectory.hpp"
#include "pdsc/sim/integrators/integrator.hpp"  // IntegratorKind
#include "pdsc/sim/perturbations.hpp"

namespace pdsc {

struct RunSpec {
  std::string model;                // pinocchio::Model, saveToString (Boost text archive)
  Friction friction;
  Trajectory trajectory;
  Reference reference;              // empty for the time-domain laws
  LawSpec law;
  PerturbationSpec perturbation;
  Eigen::VectorXd x0;
  Eigen::VectorXd t_log;
  std::vector<double> windows;      // restart times: 0, the interior boundaries, t_end
  double rtol = 1e-6, atol = 1e-8;
  double max_velocity = 100, max_error = 1;
  long max_steps = 2000000;
  double zoh_rate = 0;              // 0: continuous-time controller
  IntegratorKind integrator = IntegratorKind::Radau5;
};

// Single evaluations at one state, for tests against the Python pieces.
struct Probe {
  explicit Probe(const RunSpec& spec);
  ~Probe();
  Eigen::VectorXd rhs(double t, const Eigen::VectorXd& x);
  Eigen::MatrixXd jacobian(double t, const Eigen::VectorXd& x);
  Eigen::VectorXd torque(double t, const Eigen::VectorXd& x);
  void set_pieces(double t, int n_switches);
  struct Impl;
  Impl* impl;
};

}  // namespace pdsc
