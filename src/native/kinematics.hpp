// Forward kinematics along a sampled motion (pdsc/kinematics.py, ee_positions): the
// world position of one frame at every row of joint angles, in one call, so that the
// metrics of a run do not pay a Python round trip per sample. Pinocchio is included
// only by kinematics.cpp.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>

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

}  // namespace pdsc
