// The joint-space dynamics on Pinocchio's C++ API (see dynamics.hpp).
#include "pdsc/model/dynamics.hpp"

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <stdexcept>

#include "pdsc/model/robot.hpp"

namespace pdsc {

struct JointSpaceDynamics::Impl : LoadedModel {
  using LoadedModel::LoadedModel;

  void check(const Eigen::Ref<const RowMatrixXd>& a, Eigen::Index rows, const char* name) const {
    if (a.cols() != model.nv || a.rows() != rows)
      throw std::invalid_argument(std::string(name) + " must have one row per sample and nv columns");
  }
};

JointSpaceDynamics::JointSpaceDynamics(const std::string& model) : impl_(std::make_unique<Impl>(model)) {}
JointSpaceDynamics::~JointSpaceDynamics() = default;

Eigen::Index JointSpaceDynamics::nv() const { return impl_->model.nv; }

void JointSpaceDynamics::terms(const Eigen::Ref<const RowMatrixXd>& theta,
                               const Eigen::Ref<const RowMatrixXd>& theta_dot, bool gravity, RowMatrixXd& M,
                               RowMatrixXd& C, RowMatrixXd& G) {
  Impl& d = *impl_;
  const Eigen::Index N = theta.rows(), nv = d.model.nv;
  d.check(theta, N, "theta");
  d.check(theta_dot, N, "theta_dot");
  M.resize(N, nv * nv);
  C.resize(N, nv * nv);
  G.resize(gravity ? N : 0, nv);
  Eigen::VectorXd v(nv);
  for (Eigen::Index k = 0; k < N; ++k) {
    const Eigen::VectorXd& q = d.configuration(theta.row(k).transpose());
    v = theta_dot.row(k).transpose();
    // The same calls and conventions as pin.crba, pin.computeCoriolisMatrix and
    // pin.computeGeneralizedGravity with their defaults.
    pinocchio::crba(d.model, d.data, ConstRef(q), pinocchio::Convention::LOCAL);
    // CRBA fills the upper triangle; pin.crba returns the matrix completed from it.
    d.data.M.triangularView<Eigen::StrictlyLower>() = d.data.M.transpose();
    for (Eigen::Index i = 0; i < nv; ++i) M.row(k).segment(i * nv, nv) = d.data.M.row(i);
    const auto& Ck = pinocchio::computeCoriolisMatrix(d.model, d.data, q, v);
    for (Eigen::Index i = 0; i < nv; ++i) C.row(k).segment(i * nv, nv) = Ck.row(i);
    if (gravity) G.row(k) = pinocchio::computeGeneralizedGravity(d.model, d.data, q).transpose();
  }
}

RowMatrixXd JointSpaceDynamics::aba(const Eigen::Ref<const RowMatrixXd>& theta,
                                    const Eigen::Ref<const RowMatrixXd>& theta_dot,
                                    const Eigen::Ref<const RowMatrixXd>& tau) {
  Impl& d = *impl_;
  const Eigen::Index N = theta.rows(), nv = d.model.nv;
  d.check(theta, N, "theta");
  d.check(theta_dot, N, "theta_dot");
  d.check(tau, N, "tau");
  RowMatrixXd out(N, nv);
  Eigen::VectorXd v(nv), u(nv);
  for (Eigen::Index k = 0; k < N; ++k) {
    const Eigen::VectorXd& q = d.configuration(theta.row(k).transpose());
    v = theta_dot.row(k).transpose();
    u = tau.row(k).transpose();
    out.row(k) = pinocchio::aba(d.model, d.data, ConstRef(q), ConstRef(v), ConstRef(u), pinocchio::Convention::LOCAL).transpose();
  }
  return out;
}

}  // namespace pdsc
