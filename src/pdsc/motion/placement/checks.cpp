// The placement search's coarse check of one candidate (see checks.hpp).
#include "pdsc/motion/placement/checks.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace pdsc {

namespace {
// The IK settings of ik_dls and min_norm_flow as the coarse check calls them (their defaults).
constexpr double kTol = 1e-12, kDamping = 1e-3;
constexpr int kMaxIter = 200;

// servo_margin of checks.py at one node: min Re eig(P diag(M_ss)), P = W_ss - (d1_s / d1_m) W_ms,
// W = M^-1; +inf where the master does not move.
double servo_margin(TaskKinematics& kin, const Eigen::VectorXd& theta, const Eigen::VectorXd& d1,
                    const CoarseLimits& lim, Eigen::MatrixXd& M) {
  const int m = lim.master;
  if (!(std::abs(d1[m]) >= 1e-12)) return std::numeric_limits<double>::infinity();
  kin.mass_matrix(theta, M);
  const Eigen::MatrixXd W = M.inverse();
  const Eigen::Index ns = static_cast<Eigen::Index>(lim.slaves.size());
  Eigen::MatrixXd P(ns, ns);
  for (Eigen::Index a = 0; a < ns; ++a)
    for (Eigen::Index b = 0; b < ns; ++b) {
      const int sa = lim.slaves[a], sb = lim.slaves[b];
      P(a, b) = (W(sa, sb) - d1[sa] / d1[m] * W(m, sb)) * M(sb, sb);
    }
  Eigen::EigenSolver<Eigen::MatrixXd> eig(P, false);
  return eig.eigenvalues().real().minCoeff();
}

// relative_rate of checks.py at one node: the largest |dq_s/dq_m| (0 where 0/0).
double relative_rate(const Eigen::VectorXd& d1, const CoarseLimits& lim) {
  double worst = 0.0;
  for (int s : lim.slaves) {
    const double r = std::abs(d1[s] / d1[lim.master]);
    if (!std::isnan(r) && r > worst) worst = r;
  }
  return worst;
}

int sign_of(double x) { return (x > 0) - (x < 0); }

// The checks of one node at theta after its IK (_coarse_node of checks.py); Pass or the first that fails.
CoarseStatus node_checks(TaskKinematics& kin, const Eigen::VectorXd& theta, const Eigen::VectorXd& rate,
                         const CoarseLimits& lim, bool inner, int& sign, Eigen::VectorXd& d1, Eigen::MatrixXd& M) {
  const double clear = (theta - lim.lo).cwiseMin(lim.hi - theta).minCoeff();
  if (clear < lim.limit_margin) return CoarseStatus::JointLimit;
  const double sv = kin.node_rate(theta, rate, d1);
  if (sv < lim.min_singular_value) return CoarseStatus::Singular;
  if (relative_rate(d1, lim) > lim.max_relative_rate) return CoarseStatus::SlavesRace;
  if (servo_margin(kin, theta, d1, lim, M) < lim.min_servo_margin) return CoarseStatus::ServoUnstable;
  if (inner) {
    const int now = sign_of(d1[lim.master]);
    if (sign && now != sign) return CoarseStatus::MasterReverses;
    if (now) sign = now;
  }
  return CoarseStatus::Pass;
}
}  // namespace

CoarseOutcome coarse_check(TaskKinematics& kin, const Eigen::Ref<const RowMatrixXd>& poses,
                           const Eigen::Ref<const RowMatrixXd>& rates, const Eigen::Ref<const RowMatrixXd>& flow_a,
                           const Eigen::Ref<const RowMatrixXd>& flow_m, const Eigen::Ref<const RowMatrixXd>& flow_b,
                           const Eigen::Ref<const Eigen::VectorXd>& h, Eigen::Index n,
                           const Eigen::Ref<const Eigen::VectorXd>& theta0, const CoarseLimits& limits) {
  const Eigen::Index nv = kin.nv();
  const bool flow = flow_a.rows() > 0;
  if (n < 3 || poses.rows() % n != 0 || poses.cols() != 3 || rates.rows() != poses.rows() || theta0.size() != nv ||
      limits.lo.size() != nv || limits.hi.size() != nv || limits.master < 0 || limits.master >= nv)
    throw std::invalid_argument("coarse_check: poses and rates (K n, 3 and dim), theta0, lo and hi (nv,)");
  const Eigen::Index segments = poses.rows() / n;
  if (flow && (flow_a.rows() != segments * (n - 1) || flow_m.rows() != flow_a.rows() ||
               flow_b.rows() != flow_a.rows() || h.size() != n - 1))
    throw std::invalid_argument("coarse_check: flow rates (K (n - 1), dim) and h (n - 1,)");
  CoarseOutcome out;
  out.theta = theta0;
  Eigen::VectorXd d1(nv);
  Eigen::MatrixXd M(nv, nv);
  for (Eigen::Index k = 0; k < segments; ++k) {
    out.sign = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      out.segment = k;
      out.node = i;
      ++out.evaluations;
      const Eigen::Index row = k * n + i;
      if (i > 0) {
        const Eigen::Vector3d pose = poses.row(row).transpose();
        const Eigen::Index step = k * (n - 1) + i - 1;
        const bool solved =
            flow ? kin.flow_node(flow_a.row(step).transpose(), flow_m.row(step).transpose(),
                                 flow_b.row(step).transpose(), h[i - 1], pose, out.theta, kTol, kMaxIter, kDamping)
                 : kin.dls_node(pose, out.theta, kTol, kMaxIter, kDamping);
        if (!solved) {
          out.status = CoarseStatus::IkFailed;
          return out;
        }
      }
      int sign = out.sign;
      out.status = node_checks(kin, out.theta, rates.row(row).transpose(), limits, 0 < i && i < n - 1, sign, d1, M);
      if (out.status != CoarseStatus::Pass) return out;
      out.sign = sign;
    }
  }
  return out;
}

namespace {
// np.mod: the remainder with the divisor's sign.
double mod(double x, double y) {
  double r = std::fmod(x, y);
  if (r != 0 && ((y < 0) != (r < 0))) r += y;
  return r;
}
}  // namespace

SeedOutcomes screen_seeds(TaskKinematics& kin, const Eigen::Ref<const RowMatrixXd>& seeds, const CandidateTask& task,
                          const Eigen::Ref<const RowMatrixXd>& poses, const Eigen::Ref<const RowMatrixXd>& rates,
                          const Eigen::Ref<const RowMatrixXd>& flow_a, const Eigen::Ref<const RowMatrixXd>& flow_m,
                          const Eigen::Ref<const RowMatrixXd>& flow_b, const Eigen::Ref<const Eigen::VectorXd>& h,
                          Eigen::Index n, const CoarseLimits& limits) {
  const Eigen::Index count = seeds.rows(), nv = kin.nv();
  if (seeds.cols() != nv || static_cast<Eigen::Index>(task.free.size()) != nv)
    throw std::invalid_argument("screen_seeds: seeds (S, nv), free (nv,)");
  SeedOutcomes out;
  for (auto* v : {&out.status, &out.segment, &out.node, &out.sign}) v->setZero(count);
  out.theta = RowMatrixXd::Zero(count, nv);
  out.start = RowMatrixXd::Zero(count, nv);
  const std::vector<int> position = {0, 1, 2};
  RowMatrixXd keys(count, nv);
  Eigen::Index seen = 0;
  Eigen::VectorXd at(nv);
  for (Eigen::Index g = 0; g < count; ++g) {
    if (task.derive_tool) kin.set_task(position, false, task.R, task.origin, task.tool);
    else if (g == 0) kin.set_task(task.rows, task.planar, task.R, task.origin, task.tool);
    at = seeds.row(g).transpose();
    ++out.evaluations;
    if (!kin.dls_node(task.start, at, 1e-12, 200, 1e-3)) {
      out.status[g] = kStartFailed;
      continue;
    }
    out.start.row(g) = at.transpose();
    Eigen::RowVectorXd key = at.transpose();
    for (Eigen::Index j = 0; j < nv; ++j)
      if (task.free[j]) key[j] = mod(at[j], 2 * M_PI);
    bool repeat = false;
    for (Eigen::Index r = 0; r < seen && !repeat; ++r) repeat = ((keys.row(r) - key).cwiseAbs().array() <= 1e-7).all();
    if (repeat) {
      out.status[g] = kSeen;
      continue;
    }
    keys.row(seen++) = key;
    if (task.derive_tool) {
      const double c = std::cos(task.start[2]), s = std::sin(task.start[2]);
      Eigen::Matrix3d Rz;
      Rz << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
      const Eigen::Matrix3d tool = (task.R * Rz).transpose() * kin.frame_rotation(at);
      kin.set_task(task.rows, task.planar, task.R, task.origin, tool);
    }
    const CoarseOutcome o = coarse_check(kin, poses, rates, flow_a, flow_m, flow_b, h, n, at, limits);
    out.evaluations += o.evaluations;
    out.status[g] = static_cast<int>(o.status);
    out.segment[g] = static_cast<int>(o.segment);
    out.node[g] = static_cast<int>(o.node);
    out.sign[g] = o.sign;
    out.theta.row(g) = o.theta.transpose();
  }
  return out;
}

}  // namespace pdsc
