// Forward kinematics along a sampled motion (ee_positions): the world position of one
// frame at every row of joint angles, in one call, so that the metrics of a run do not
// pay a Python round trip per sample; and the task and inverse kinematics below.
// Pinocchio is included only by kinematics.cpp.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

namespace pdsc {

using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

class FramePositions {
 public:
  // model: pinocchio::Model::saveToString (the model Python built); frame: its frame index.
  FramePositions(const std::string& model, std::size_t frame);
  ~FramePositions();

  // thetas (N, nv) joint angles -> (N, 3) world positions of the frame.
  RowMatrixXd operator()(const Eigen::Ref<const RowMatrixXd>& thetas);

  Eigen::Index nv() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The task kinematics (Task.residual, Task.jacobian) and the
// inverse kinematics on them (ik_dls's damped least squares, the minimum-norm flow of
// a redundant arm in JointTrajectory and the placement checks), step for step as the
// Python does them, so that the placement search and the joint paths do not pay a
// Python round trip per Newton step. The task (its rows of the plane-frame twist
// [linear; angular], whether the in-plane angle is the planar one, the plane and the
// tool) is set before the calls that use it.
class TaskKinematics {
 public:
  TaskKinematics(const std::string& model, std::size_t frame);
  ~TaskKinematics();

  // rows: indices into [lin(3), ang(3)] in the plane's frame; planar: the angle row is
  // the wrapped in-plane angle (the "planar" task); R: plane rotation (columns e1, e2, n).
  void set_task(const std::vector<int>& rows, bool planar, const Eigen::Matrix3d& R, const Eigen::Vector3d& origin,
                const Eigen::Matrix3d& tool);

  Eigen::VectorXd residual(const Eigen::Ref<const Eigen::VectorXd>& theta, const Eigen::Vector3d& pose);
  Eigen::MatrixXd jacobian(const Eigen::Ref<const Eigen::VectorXd>& theta);

  // DLS along poses (N, 3), each warm-started from the previous solution; fills out
  // (N, nv) and returns the number of poses solved (N when all converged).
  Eigen::Index dls_path(const Eigen::Ref<const RowMatrixXd>& poses, const Eigen::Ref<const Eigen::VectorXd>& theta0,
                        double tol, int max_iter, double damping, Eigen::Ref<RowMatrixXd> out);

  // The minimum-norm flow theta' = J^+ v(u): from theta0, per node i >= 1 one RK4 step
  // of length h[i-1] with the task rates v at its start, middle and end (rates_a,
  // rates_m, rates_b rows i-1, (N-1, dim)), then DLS to poses row i, shifted to the
  // turn nearest the RK4 value. Fills out (N, nv), row 0 = theta0; returns the nodes
  // solved (N when all).
  Eigen::Index flow_path(const Eigen::Ref<const RowMatrixXd>& rates_a, const Eigen::Ref<const RowMatrixXd>& rates_m,
                         const Eigen::Ref<const RowMatrixXd>& rates_b, const Eigen::Ref<const Eigen::VectorXd>& h,
                         const Eigen::Ref<const RowMatrixXd>& poses, const Eigen::Ref<const Eigen::VectorXd>& theta0,
                         double tol, int max_iter, double damping, Eigen::Ref<RowMatrixXd> out);

  // JointTrajectory's node derivatives: at joint angles thetas (N, nv) with the task's
  // rates and accelerations (N, dim), the smallest singular value of the task Jacobian,
  // theta' = J^+ v and theta'' = J^+ (a - Jdot theta'), plus for a redundant arm the
  // minimum-norm flow's null-space term (I - J^+ J) Jdot^T (J J^T)^-1 v. Fills sv (N),
  // d1, d2 (N, nv).
  void node_derivatives(const Eigen::Ref<const RowMatrixXd>& thetas, const Eigen::Ref<const RowMatrixXd>& rates,
                        const Eigen::Ref<const RowMatrixXd>& accelerations, Eigen::Ref<Eigen::VectorXd> sv,
                        Eigen::Ref<RowMatrixXd> d1, Eigen::Ref<RowMatrixXd> d2);

  // One node of the placement search's coarse check (src/pdsc/motion/placement/checks.cpp), as
  // the Python calls one ik_dls or min_norm_flow per node: dls_node solves pose from theta
  // (in place) and shifts the solution to the turn nearest theta; flow_node is one step of
  // flow_path (RK4 of length h with rates a, m, b, then DLS, then the shift). Each returns
  // whether the solve converged (theta is then unchanged).
  bool dls_node(const Eigen::Vector3d& pose, Eigen::Ref<Eigen::VectorXd> theta, double tol, int max_iter,
                double damping);
  bool flow_node(const Eigen::Ref<const Eigen::VectorXd>& rate_a, const Eigen::Ref<const Eigen::VectorXd>& rate_m,
                 const Eigen::Ref<const Eigen::VectorXd>& rate_b, double h, const Eigen::Vector3d& pose,
                 Eigen::Ref<Eigen::VectorXd> theta, double tol, int max_iter, double damping);
  // At theta: the smallest singular value of the task Jacobian, and d1 = J^+ rate (minimum norm).
  double node_rate(const Eigen::Ref<const Eigen::VectorXd>& theta, const Eigen::Ref<const Eigen::VectorXd>& rate,
                   Eigen::Ref<Eigen::VectorXd> d1);
  // The world orientation of the frame at theta.
  Eigen::Matrix3d frame_rotation(const Eigen::Ref<const Eigen::VectorXd>& theta);
  // The joint-space inertia matrix at theta (pin.crba, both triangles).
  void mass_matrix(const Eigen::Ref<const Eigen::VectorXd>& theta, Eigen::Ref<Eigen::MatrixXd> M);

  Eigen::Index nv() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace pdsc
