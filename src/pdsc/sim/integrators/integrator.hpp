// Integrators of the compiled closed loop, behind one interface so that the event loop
// (sim/engine.cpp) does not depend on which one runs:
// - radau5: a port of scipy's Radau (Hairer & Wanner's RADAU5: 3-stage Radau IIA of
//   order 5, simplified Newton on the real and complex systems, third-order embedded
//   error estimate filtered by the Jacobian, Gustafsson step control, collocation
//   dense output), step for step the Python engine's solver;
// - rosenbrock4: Boost.Odeint's controlled rosenbrock4 with dense output (Hairer's
//   RODAS coefficients), fed the analytic Jacobian and df/dt by a one-sided difference.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>

namespace pdsc {

// Which integrator a run takes (RunSpec::integrator), bound as _native.Integrator.
enum class IntegratorKind { Radau5 = 0, Rosenbrock4 = 1 };

// A first-order system dx/dt = f(t, x) with its Jacobian.
class OdeSystem {
 public:
  virtual ~OdeSystem() = default;
  virtual void rhs(double t, const Eigen::VectorXd& x, Eigen::VectorXd& dx) = 0;
  virtual void jacobian(double t, const Eigen::VectorXd& x, Eigen::MatrixXd& J) = 0;
};

class Integrator {
 public:
  virtual ~Integrator() = default;
  // (Re)start at (t0, y0); no step goes past t_bound.
  virtual void start(double t0, const Eigen::VectorXd& y0, double t_bound) = 0;
  // One accepted step; false (with the reason) if the solver cannot go on.
  virtual bool step(std::string& why) = 0;
  // The state at t in [t_old, t] of the last step.
  virtual void dense(double tq, Eigen::VectorXd& out) = 0;
  double t = 0, t_old = 0;
  Eigen::VectorXd y;
};

std::unique_ptr<Integrator> make_radau5(OdeSystem& sys, Eigen::Index n, double rtol, double atol);
std::unique_ptr<Integrator> make_rosenbrock4(OdeSystem& sys, Eigen::Index n, double rtol, double atol);

}  // namespace pdsc
