// Forward kinematics on Pinocchio's C++ API (see kinematics.hpp).
#include "kinematics.hpp"

#include <stdexcept>

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>

namespace pdsc {

struct FramePositions::Impl {
  Impl(const std::string& text, std::size_t f) {
    model.loadFromString(text);
    if (f >= model.frames.size()) throw std::invalid_argument("frame index out of range of the model's frames");
    data = pinocchio::Data(model);
    frame = f;
    q0 = pinocchio::neutral(model);
    q.resize(model.nq);
  }

  pinocchio::Model model;
  pinocchio::Data data;
  pinocchio::FrameIndex frame = 0;
  Eigen::VectorXd q0, q;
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
    pinocchio::integrate(k.model, k.q0, thetas.row(i).transpose(), k.q);
    pinocchio::forwardKinematics(k.model, k.data, k.q);
    out.row(i) = pinocchio::updateFramePlacement(k.model, k.data, k.frame).translation().transpose();
  }
  return out;
}

}  // namespace pdsc
