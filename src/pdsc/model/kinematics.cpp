// Forward kinematics, task kinematics and inverse kinematics on Pinocchio's C++ API (see kinematics.hpp).
#include "pdsc/model/kinematics.hpp"
#include "pdsc/model/robot.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/spatial/explog.hpp>

namespace pdsc {

namespace {
// One frame of a loaded model.
struct FrameModel : LoadedModel {
  FrameModel(const std::string& text, std::size_t f) : LoadedModel(text) {
    if (f >= model.frames.size()) throw std::invalid_argument("frame index out of range of the model's frames");
    frame = f;
  }

  pinocchio::FrameIndex frame = 0;
};
}  // namespace

struct FramePositions::Impl : FrameModel {
  using FrameModel::FrameModel;
};

FramePositions::FramePositions(const std::string& model, std::size_t frame)
    : impl_(std::make_unique<Impl>(model, frame)) {}
FramePositions::~FramePositions() = default;

Eigen::Index FramePositions::nv() const { return impl_->model.nv; }

RowMatrixXd FramePositions::operator()(const Eigen::Ref<const RowMatrixXd>& thetas) {
  Impl& k = *impl_;
  if (thetas.cols() != k.model.nv) throw std::invalid_argument("joint angles have the wrong number of columns");
  RowMatrixXd out(thetas.rows(), 3);
  for (Eigen::Index i = 0; i < thetas.rows(); ++i) {
    // As Robot.configuration and pin.framesForwardKinematics do, for one frame.
    pinocchio::forwardKinematics(k.model, k.data, ConstRef(k.configuration(thetas.row(i).transpose())));
    out.row(i) = pinocchio::updateFramePlacement(k.model, k.data, k.frame).translation().transpose();
  }
  return out;
}

// ---------------------------------------------------------------- task kinematics and IK
struct TaskKinematics::Impl : FrameModel {
  Impl(const std::string& text, std::size_t f) : FrameModel(text, f) { J6.setZero(6, model.nv); }

  void configure(const Eigen::Ref<const Eigen::VectorXd>& theta) {
    if (theta.size() != model.nv) throw std::invalid_argument("joint angles have the wrong size");
    configuration(theta);
  }

  // Task.residual: desired - actual, in the plane's frame, the task's rows.
  void residual(const Eigen::Ref<const Eigen::VectorXd>& theta, const Eigen::Vector3d& pose, Eigen::VectorXd& e) {
    configure(theta);
    pinocchio::forwardKinematics(model, data, ConstRef(q));
    const pinocchio::SE3& oMf = pinocchio::updateFramePlacement(model, data, frame);
    const Eigen::Vector3d des = origin + pose[0] * R.col(0) + pose[1] * R.col(1);
    full.head<3>() = R.transpose() * (des - oMf.translation());
    if (need_angles) {
      const double c = std::cos(pose[2]), s = std::sin(pose[2]);
      Eigen::Matrix3d Rz;
      Rz << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
      const Eigen::Matrix3d R_des = R * Rz * tool;
      full.tail<3>() = R.transpose() * pinocchio::log3(Eigen::Matrix3d(R_des * oMf.rotation().transpose()));
      if (planar) {
        const Eigen::Vector3d x_axis = R.transpose() * oMf.rotation() * tool.row(0).transpose();
        const double d = pose[2] - std::atan2(x_axis[1], x_axis[0]);
        full[5] = std::atan2(std::sin(d), std::cos(d));
      }
    } else {
      full.tail<3>().setZero();
    }
    for (std::size_t r = 0; r < rows.size(); ++r) e[r] = full[rows[r]];
  }

  // Task.jacobian: the frame Jacobian (LOCAL_WORLD_ALIGNED) in the plane's frame, the task's rows.
  void jacobian(const Eigen::Ref<const Eigen::VectorXd>& theta, Eigen::MatrixXd& J) {
    configure(theta);
    J6.setZero();
    pinocchio::computeFrameJacobian(model, data, q, frame, pinocchio::LOCAL_WORLD_ALIGNED, J6);
    Jp.topRows<3>() = R.transpose() * J6.topRows<3>();
    Jp.bottomRows<3>() = R.transpose() * J6.bottomRows<3>();
    for (std::size_t r = 0; r < rows.size(); ++r) J.row(r) = Jp.row(rows[r]);
  }

  // _dls_solve: Levenberg-Marquardt steps with the damping shrinking as the error falls.
  bool dls(const Eigen::Vector3d& pose, Eigen::VectorXd& theta, double tol, int max_iter, double damping) {
    residual(theta, pose, e);
    double err = e.norm(), lam = damping;
    for (int it = 0; it < max_iter; ++it) {
      if (err < tol) return true;
      jacobian(theta, J);
      const double lam_eff = lam * std::min(1.0, err);
      A.noalias() = J * J.transpose();
      A.diagonal().array() += lam_eff * lam_eff;
      lu.compute(A);
      // numpy's solve raises on an exactly singular matrix (a pose on the workspace boundary).
      if ((lu.matrixLU().diagonal().array() == 0.0).any()) break;
      trial = theta + J.transpose() * lu.solve(e);
      residual(trial, pose, e_new);
      const double err_new = e_new.norm();
      if (err_new < err) {
        theta.swap(trial);
        e.swap(e_new);
        err = err_new;
        lam = std::max(lam / 3, 1e-9);
      } else {
        lam *= 4;
        if (lam > 1e3) break;
      }
    }
    if (!(err < tol * 1e3)) return false;
    jacobian(theta, J);
    svd.compute(J);
    return svd.singularValues().minCoeff() > 1e-6;
  }

  // One rate of the minimum-norm flow: J^+ v (numpy's lstsq, the minimum-norm least-squares solution).
  void flow_rate(const Eigen::VectorXd& theta, const Eigen::Ref<const Eigen::VectorXd>& v, Eigen::VectorXd& k) {
    jacobian(theta, J);
    cod.compute(J);
    k = cod.solve(v);
  }

  // Task.drift: the task acceleration at zero joint acceleration, Jdot(theta, v) v.
  void drift(const Eigen::VectorXd& v, Eigen::VectorXd& out) {
    pinocchio::forwardKinematics(model, data, ConstRef(q), ConstRef(v), ConstRef(zero_a));
    pinocchio::updateFramePlacements(model, data);
    const pinocchio::Motion a =
        pinocchio::getFrameClassicalAcceleration(model, data, frame, pinocchio::LOCAL_WORLD_ALIGNED);
    full.head<3>() = R.transpose() * a.linear();
    full.tail<3>() = R.transpose() * a.angular();
    for (std::size_t r = 0; r < rows.size(); ++r) out[r] = full[rows[r]];
  }

  // Task.jacobian_rate: dJ/dt along v, in the plane's frame, the task's rows.
  void jacobian_rate(const Eigen::VectorXd& v, Eigen::MatrixXd& out) {
    pinocchio::computeJointJacobiansTimeVariation(model, data, ConstRef(q), ConstRef(v));
    pinocchio::updateFramePlacements(model, data);
    J6.setZero();
    pinocchio::getFrameJacobianTimeVariation(model, data, frame, pinocchio::LOCAL_WORLD_ALIGNED, J6);
    Jp.topRows<3>() = R.transpose() * J6.topRows<3>();
    Jp.bottomRows<3>() = R.transpose() * J6.bottomRows<3>();
    for (std::size_t r = 0; r < rows.size(); ++r) out.row(r) = Jp.row(rows[r]);
  }

  void set_sizes() {
    const Eigen::Index dim = static_cast<Eigen::Index>(rows.size()), nv = model.nv;
    e.resize(dim);
    e_new.resize(dim);
    J.resize(dim, nv);
    Jp.resize(6, nv);
    A.resize(dim, dim);
    lu = Eigen::PartialPivLU<Eigen::MatrixXd>(dim);
    svd = Eigen::JacobiSVD<Eigen::MatrixXd>(dim, nv);
    cod = Eigen::CompleteOrthogonalDecomposition<Eigen::MatrixXd>(dim, nv);
    trial.resize(nv);
    for (auto* v : {&k1, &k2, &k3, &k4, &tmp, &guess, &th, &v1, &v2}) v->resize(nv);
    zero_a = Eigen::VectorXd::Zero(nv);
    dJ.resize(dim, nv);
    rhs.resize(dim);
    llt = Eigen::LDLT<Eigen::MatrixXd>(dim);
  }

  std::vector<int> rows;
  bool planar = false, need_angles = false;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity(), tool = Eigen::Matrix3d::Identity();
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Matrix<double, 6, 1> full;
  pinocchio::Data::Matrix6x J6;  // the type the library's frame Jacobians take (see robot.hpp)
  Eigen::MatrixXd Jp, J, A;
  Eigen::VectorXd e, e_new, trial, k1, k2, k3, k4, tmp, guess, th, v1, v2, zero_a, rhs;
  Eigen::MatrixXd dJ;
  Eigen::LDLT<Eigen::MatrixXd> llt;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu;
  Eigen::JacobiSVD<Eigen::MatrixXd> svd;
  Eigen::CompleteOrthogonalDecomposition<Eigen::MatrixXd> cod;
};

TaskKinematics::TaskKinematics(const std::string& model, std::size_t frame)
    : impl_(std::make_unique<Impl>(model, frame)) {}
TaskKinematics::~TaskKinematics() = default;

Eigen::Index TaskKinematics::nv() const { return impl_->model.nv; }

void TaskKinematics::set_task(const std::vector<int>& rows, bool planar, const Eigen::Matrix3d& R,
                              const Eigen::Vector3d& origin, const Eigen::Matrix3d& tool) {
  if (rows.empty() || rows.size() > 6) throw std::invalid_argument("a task has 1 to 6 rows");
  Impl& k = *impl_;
  k.need_angles = false;
  for (int r : rows) {
    if (r < 0 || r > 5) throw std::invalid_argument("task rows index the 6 twist coordinates");
    k.need_angles = k.need_angles || r >= 3;
  }
  k.rows = rows;
  k.planar = planar;
  k.R = R;
  k.origin = origin;
  k.tool = tool;
  k.set_sizes();
}

Eigen::VectorXd TaskKinematics::residual(const Eigen::Ref<const Eigen::VectorXd>& theta, const Eigen::Vector3d& pose) {
  if (impl_->rows.empty()) throw std::logic_error("set_task first");
  Eigen::VectorXd e(impl_->rows.size());
  impl_->residual(theta, pose, e);
  return e;
}

Eigen::MatrixXd TaskKinematics::jacobian(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  if (impl_->rows.empty()) throw std::logic_error("set_task first");
  Eigen::MatrixXd J(impl_->rows.size(), impl_->model.nv);
  impl_->jacobian(theta, J);
  return J;
}

Eigen::Index TaskKinematics::dls_path(const Eigen::Ref<const RowMatrixXd>& poses,
                                      const Eigen::Ref<const Eigen::VectorXd>& theta0, double tol, int max_iter,
                                      double damping, Eigen::Ref<RowMatrixXd> out) {
  Impl& k = *impl_;
  if (k.rows.empty()) throw std::logic_error("set_task first");
  if (poses.cols() != 3 || out.rows() != poses.rows() || out.cols() != k.model.nv || theta0.size() != k.model.nv)
    throw std::invalid_argument("dls_path: poses (N, 3), theta0 (nv,), out (N, nv)");
  Eigen::VectorXd theta = theta0;
  for (Eigen::Index i = 0; i < poses.rows(); ++i) {
    if (!k.dls(poses.row(i).transpose(), theta, tol, max_iter, damping)) return i;
    out.row(i) = theta.transpose();
  }
  return poses.rows();
}

void TaskKinematics::node_derivatives(const Eigen::Ref<const RowMatrixXd>& thetas,
                                      const Eigen::Ref<const RowMatrixXd>& rates,
                                      const Eigen::Ref<const RowMatrixXd>& accelerations,
                                      Eigen::Ref<Eigen::VectorXd> sv, Eigen::Ref<RowMatrixXd> d1,
                                      Eigen::Ref<RowMatrixXd> d2) {
  Impl& k = *impl_;
  const Eigen::Index n = thetas.rows(), dim = static_cast<Eigen::Index>(k.rows.size()), nv = k.model.nv;
  if (k.rows.empty()) throw std::logic_error("set_task first");
  if (thetas.cols() != nv || rates.rows() != n || rates.cols() != dim || accelerations.rows() != n ||
      accelerations.cols() != dim || sv.size() != n || d1.rows() != n || d1.cols() != nv || d2.rows() != n ||
      d2.cols() != nv)
    throw std::invalid_argument("node_derivatives: thetas (N, nv), rates and accelerations (N, dim), sv (N,), "
                                "d1 and d2 (N, nv)");
  const bool redundant = dim < nv;
  for (Eigen::Index i = 0; i < n; ++i) {
    k.th = thetas.row(i).transpose();
    k.jacobian(k.th, k.J);  // leaves k.q at theta
    k.svd.compute(k.J);
    sv[i] = k.svd.singularValues().minCoeff();
    k.cod.compute(k.J);
    k.v1 = k.cod.solve(rates.row(i).transpose());
    k.drift(k.v1, k.rhs);
    k.rhs = accelerations.row(i).transpose() - k.rhs;
    k.v2 = k.cod.solve(k.rhs);
    if (redundant) {
      // d/du (J^+ v) = J^+ (v' - Jdot theta') + (I - J^+ J) Jdot^T (J J^T)^-1 v.
      k.jacobian_rate(k.v1, k.dJ);
      k.A.noalias() = k.J * k.J.transpose();
      k.llt.compute(k.A);
      k.tmp = k.dJ.transpose() * k.llt.solve(rates.row(i).transpose());
      k.v2 += k.tmp - k.cod.solve(k.J * k.tmp);
    }
    d1.row(i) = k.v1.transpose();
    d2.row(i) = k.v2.transpose();
  }
}

namespace {
// ik_dls's shift of a solution to the turn nearest its guess (round half to even, as numpy).
void nearest_turn(Eigen::Ref<Eigen::VectorXd> theta, const Eigen::VectorXd& guess) {
  for (Eigen::Index j = 0; j < theta.size(); ++j)
    theta[j] -= 2 * M_PI * std::nearbyint((theta[j] - guess[j]) / (2 * M_PI));
}
}  // namespace

bool TaskKinematics::dls_node(const Eigen::Vector3d& pose, Eigen::Ref<Eigen::VectorXd> theta, double tol,
                              int max_iter, double damping) {
  Impl& k = *impl_;
  if (k.rows.empty()) throw std::logic_error("set_task first");
  k.guess = theta;
  k.th = theta;
  if (!k.dls(pose, k.th, tol, max_iter, damping)) return false;
  nearest_turn(k.th, k.guess);
  theta = k.th;
  return true;
}

bool TaskKinematics::flow_node(const Eigen::Ref<const Eigen::VectorXd>& rate_a,
                               const Eigen::Ref<const Eigen::VectorXd>& rate_m,
                               const Eigen::Ref<const Eigen::VectorXd>& rate_b, double h, const Eigen::Vector3d& pose,
                               Eigen::Ref<Eigen::VectorXd> theta, double tol, int max_iter, double damping) {
  Impl& k = *impl_;
  if (k.rows.empty()) throw std::logic_error("set_task first");
  // flow_path's step, from theta.
  k.th = theta;
  k.flow_rate(k.th, rate_a, k.k1);
  k.tmp = k.th + h / 2 * k.k1;
  k.flow_rate(k.tmp, rate_m, k.k2);
  k.tmp = k.th + h / 2 * k.k2;
  k.flow_rate(k.tmp, rate_m, k.k3);
  k.tmp = k.th + h * k.k3;
  k.flow_rate(k.tmp, rate_b, k.k4);
  k.th += h / 6 * (k.k1 + 2 * k.k2 + 2 * k.k3 + k.k4);
  k.guess = k.th;
  if (!k.dls(pose, k.th, tol, max_iter, damping)) return false;
  nearest_turn(k.th, k.guess);
  theta = k.th;
  return true;
}

double TaskKinematics::node_rate(const Eigen::Ref<const Eigen::VectorXd>& theta,
                                 const Eigen::Ref<const Eigen::VectorXd>& rate, Eigen::Ref<Eigen::VectorXd> d1) {
  Impl& k = *impl_;
  if (k.rows.empty()) throw std::logic_error("set_task first");
  k.th = theta;
  k.jacobian(k.th, k.J);
  k.svd.compute(k.J);
  k.cod.compute(k.J);
  d1 = k.cod.solve(rate);
  return k.svd.singularValues().minCoeff();
}

Eigen::Matrix3d TaskKinematics::frame_rotation(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  Impl& k = *impl_;
  k.configure(theta);
  pinocchio::forwardKinematics(k.model, k.data, ConstRef(k.q));
  return pinocchio::updateFramePlacement(k.model, k.data, k.frame).rotation();
}

void TaskKinematics::mass_matrix(const Eigen::Ref<const Eigen::VectorXd>& theta, Eigen::Ref<Eigen::MatrixXd> M) {
  Impl& k = *impl_;
  k.configure(theta);
  pinocchio::crba(k.model, k.data, ConstRef(k.q), pinocchio::Convention::LOCAL);
  // CRBA fills the upper triangle; pin.crba returns the matrix completed from it.
  k.data.M.triangularView<Eigen::StrictlyLower>() = k.data.M.transpose();
  M = k.data.M;
}

Eigen::Index TaskKinematics::flow_path(const Eigen::Ref<const RowMatrixXd>& rates_a,
                                       const Eigen::Ref<const RowMatrixXd>& rates_m,
                                       const Eigen::Ref<const RowMatrixXd>& rates_b,
                                       const Eigen::Ref<const Eigen::VectorXd>& h,
                                       const Eigen::Ref<const RowMatrixXd>& poses,
                                       const Eigen::Ref<const Eigen::VectorXd>& theta0, double tol, int max_iter,
                                       double damping, Eigen::Ref<RowMatrixXd> out) {
  Impl& k = *impl_;
  const Eigen::Index n = poses.rows(), dim = static_cast<Eigen::Index>(k.rows.size()), nv = k.model.nv;
  if (k.rows.empty()) throw std::logic_error("set_task first");
  if (n < 1 || poses.cols() != 3 || out.rows() != n || out.cols() != nv || theta0.size() != nv || h.size() != n - 1 ||
      rates_a.rows() != n - 1 || rates_m.rows() != n - 1 || rates_b.rows() != n - 1 || rates_a.cols() != dim ||
      rates_m.cols() != dim || rates_b.cols() != dim)
    throw std::invalid_argument("flow_path: rates (N-1, dim), h (N-1,), poses (N, 3), theta0 (nv,), out (N, nv)");
  Eigen::VectorXd theta = theta0;
  out.row(0) = theta.transpose();
  for (Eigen::Index i = 1; i < n; ++i) {
    const double hi = h[i - 1];
    k.flow_rate(theta, rates_a.row(i - 1).transpose(), k.k1);
    k.tmp = theta + hi / 2 * k.k1;
    k.flow_rate(k.tmp, rates_m.row(i - 1).transpose(), k.k2);
    k.tmp = theta + hi / 2 * k.k2;
    k.flow_rate(k.tmp, rates_m.row(i - 1).transpose(), k.k3);
    k.tmp = theta + hi * k.k3;
    k.flow_rate(k.tmp, rates_b.row(i - 1).transpose(), k.k4);
    theta += hi / 6 * (k.k1 + 2 * k.k2 + 2 * k.k3 + k.k4);
    k.guess = theta;
    if (!k.dls(poses.row(i).transpose(), theta, tol, max_iter, damping)) return i;
    // ik_dls's shift of a solution to the turn nearest its guess (round half to even, as numpy).
    for (Eigen::Index j = 0; j < nv; ++j)
      theta[j] -= 2 * M_PI * std::nearbyint((theta[j] - k.guess[j]) / (2 * M_PI));
    out.row(i) = theta.transpose();
  }
  return n;
}

}  // namespace pdsc
