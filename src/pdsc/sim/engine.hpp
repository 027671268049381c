// A run of the closed loop (simulate): integrated by RADAU5 (or Boost.Odeint's
// rosenbrock4) with the analytic Jacobian, logged at the spec's times, junction
// crossings as events, restarts at segment boundaries, divergence and stall detection,
// and the zero-order-hold mode.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <string>

#include "pdsc/sim/run_spec.hpp"

namespace pdsc {

// Why a run stopped early, bound as _native.Failure (the Python side words the message).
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

// Called every POLL_STEPS solver steps (both loops) if given: it may throw to end the run
// (the bindings check for Ctrl-C there).
constexpr long POLL_STEPS = 256;
using Poll = std::function<void()>;

RunResult simulate(const RunSpec& spec, const Poll& poll = {});

}  // namespace pdsc
