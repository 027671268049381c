// The placement search's coarse check of one candidate (coarse_check of
// pdsc/motion/placement/checks.py, its damped-least-squares branch), node for node as the
// Python does it: solve the node on the compiled IK, then the joint limits, the task
// Jacobian's smallest singular value, |dq_s/dq_m|, the slaves' servo margin and the master's
// direction, stopping at the first node that fails. Python builds every number it is given
// (the nodes' poses and rates, the limits and thresholds); the outcome names the failing
// node, whose failure Python then states with its own checks.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "pdsc/model/kinematics.hpp"

namespace pdsc {

// What a coarse check holds the path to (PlacementSearch's settings, the effective limits).
struct CoarseLimits {
  Eigen::VectorXd lo, hi;  // joint limits (-inf/inf where unlimited)
  double limit_margin = 0.0, min_singular_value = 0.0, max_relative_rate = 0.0, min_servo_margin = 0.0;
  int master = 0;
  std::vector<int> slaves;
};

// The checks in the order coarse_check makes them; Pass when every node passed.
enum class CoarseStatus : int { Pass = 0, IkFailed, JointLimit, Singular, SlavesRace, ServoUnstable, MasterReverses };

struct CoarseOutcome {
  CoarseStatus status = CoarseStatus::Pass;
  Eigen::Index segment = 0, node = 0;  // where it failed
  int sign = 0;                        // the master's direction in the segment before that node
  Eigen::VectorXd theta;               // the node's angles (the previous node's when its IK failed)
  long evaluations = 0;                // nodes checked, the failing one included
};

// poses (K n, 3) and rates (K n, dim): the K segments' n nodes and their task rates; for a
// redundant arm (dim < nv) flow_a, flow_m, flow_b (K (n - 1), dim) and h (n - 1) are the
// minimum-norm flow's step rates (flow_rates), else empty. The task of kin is set.
CoarseOutcome coarse_check(TaskKinematics& kin, const Eigen::Ref<const RowMatrixXd>& poses,
                           const Eigen::Ref<const RowMatrixXd>& rates, const Eigen::Ref<const RowMatrixXd>& flow_a,
                           const Eigen::Ref<const RowMatrixXd>& flow_m, const Eigen::Ref<const RowMatrixXd>& flow_b,
                           const Eigen::Ref<const Eigen::VectorXd>& h, Eigen::Index n,
                           const Eigen::Ref<const Eigen::VectorXd>& theta0, const CoarseLimits& limits);

// One candidate of the search from each IK start guess in turn (_Attempts.attempt of
// pdsc/motion/placement/search.py): the IK of the contour's start from the guess (of its
// position alone when derive_tool), Seen when that start is one an earlier guess reached (up
// to turns of the joints marked free), else, with the tool the arm has there when derived,
// coarse_check from it. The task is rows (planar: the "planar" angle row) in the plane R,
// origin, tool.
struct CandidateTask {
  std::vector<int> rows;
  bool planar = false, derive_tool = false;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity(), tool = Eigen::Matrix3d::Identity();
  Eigen::Vector3d origin = Eigen::Vector3d::Zero(), start = Eigen::Vector3d::Zero();
  std::vector<bool> free;
};

// Per guess: status (a CoarseStatus, or StartFailed, Seen), the failing segment and node, the master's
// sign before it, the angles there and the start reached; evaluations: the IK solves of the starts
// and the nodes checked, over all guesses.
constexpr int kStartFailed = 7, kSeen = 8;
struct SeedOutcomes {
  Eigen::VectorXi status, segment, node, sign;
  RowMatrixXd theta, start;
  long evaluations = 0;
};

SeedOutcomes screen_seeds(TaskKinematics& kin, const Eigen::Ref<const RowMatrixXd>& seeds, const CandidateTask& task,
                          const Eigen::Ref<const RowMatrixXd>& poses, const Eigen::Ref<const RowMatrixXd>& rates,
                          const Eigen::Ref<const RowMatrixXd>& flow_a, const Eigen::Ref<const RowMatrixXd>& flow_m,
                          const Eigen::Ref<const RowMatrixXd>& flow_b, const Eigen::Ref<const Eigen::VectorXd>& h,
                          Eigen::Index n, const CoarseLimits& limits);

}  // namespace pdsc
