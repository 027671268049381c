// A run of the closed loop (simulate): integrated by RADAU5 (or Boost.Odeint's
// rosenbrock4) with the analytic Jacobian, logged at the spec's times, junction
// crossings as events, restarts at segment boundaries, divergence and stall detection,
// and the zero-order-hold mode.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "pdsc/model/friction.hpp"
#include "pdsc/motion/reference.hpp"
#include "pdsc/motion/trajectory.hpp"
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
  int integrator = 0;                // 0: radau5, 1: rosenbrock4
};

// Why a run stopped early (the Python side words the message).
enum class Failure { None = 0, NotFinite, Velocity, Error, SolverStalled, MaxSteps, ZohFailed };

struct RunResult {
  Eigen::MatrixXd X;    // (n_logged, nx) logged states
  Eigen::MatrixXd tau;  // (n_logged, nv) logged torques
  long n_logged = 0;
  Failure failure = Failure::None;
  int joint = -1;       // the joint at fault (velocity, error)
  double value = 0;     // its velocity or error
  double t_fail = 0;    // time of the check that failed
  Eigen::VectorXd x_fail;
  std::string solver_message;
  double t_last = 0;
  Eigen::VectorXd x_last;
  long steps = 0, rhs_evaluations = 0, jacobian_evaluations = 0, events = 0;
};

RunResult simulate(const RunSpec& spec);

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
