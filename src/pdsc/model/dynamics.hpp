// Joint-space dynamics along sampled states (stacked_terms, and the accelerations of a
// logged run in pdsc/control/stability/run.py): M (CRBA), C (the Christoffel
// form), G and the forward dynamics (ABA) at every row, in one call, so that the stability
// section does not pay a Python round trip per sample. The same Pinocchio algorithms the
// Python calls, at the same configurations (integrate from the neutral one). Pinocchio is
// included only by dynamics.cpp.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>

#include "pdsc/model/kinematics.hpp"  // RowMatrixXd

namespace pdsc {

class JointSpaceDynamics {
 public:
  // model: pinocchio::Model::saveToString (the model Python built).
  explicit JointSpaceDynamics(const std::string& model);
  ~JointSpaceDynamics();

  // theta, theta_dot (N, nv) -> M and C (N, nv * nv), each matrix row by row, and, if
  // gravity, G (N, nv) (else left empty).
  void terms(const Eigen::Ref<const RowMatrixXd>& theta, const Eigen::Ref<const RowMatrixXd>& theta_dot,
             bool gravity, RowMatrixXd& M, RowMatrixXd& C, RowMatrixXd& G);

  // theta, theta_dot, tau (N, nv) -> joint accelerations (N, nv) of ABA.
  RowMatrixXd aba(const Eigen::Ref<const RowMatrixXd>& theta, const Eigen::Ref<const RowMatrixXd>& theta_dot,
                  const Eigen::Ref<const RowMatrixXd>& tau);

  Eigen::Index nv() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace pdsc
