// The closed loop as a first-order system x = [theta, theta_dot, z] (ClosedLoop): plant
// (Pinocchio ABA + friction) driven by the controller. Pinocchio is included only by
// closed_loop.cpp.
#pragma once

#include <memory>

#include "pdsc/sim/integrators/integrator.hpp"
#include "pdsc/sim/run_spec.hpp"

namespace pdsc {

class ClosedLoop final : public OdeSystem {
 public:
  explicit ClosedLoop(const RunSpec& spec);
  ~ClosedLoop() override;

  void rhs(double t, const Eigen::VectorXd& x, Eigen::VectorXd& dx) override;
  // Analytic d(rhs)/dx; with a held torque the controller is not differentiated.
  void jacobian(double t, const Eigen::VectorXd& x, Eigen::MatrixXd& J) override;

  // Zero-order hold: the torque the plant gets (nullptr: the controller's, continuously).
  void hold(const Eigen::VectorXd* tau) { held_ = tau; }
  // The controller's torque at a state.
  void torque(double t, const Eigen::VectorXd& x, Eigen::VectorXd& tau);
  // The controller's switching surface g (false if it has none) and its mode.
  bool switching_surface(double t, const Eigen::VectorXd& x, double& g);
  void do_switch(double t);
  // A solver run starts at t: fix the scheduled segment for it, advance the mode past every
  // surface already crossed; false if none is left.
  bool settle(double t, const Eigen::VectorXd& x, double& g);

  Eigen::Index nv() const;
  Eigen::Index nx() const;
  long nfev = 0, njev = 0;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  const Eigen::VectorXd* held_ = nullptr;
};

}  // namespace pdsc
