// A Pinocchio model loaded from its serialization (the model Python built, see
// pdsc.kinematics.model_text), its data, and joint angles made a configuration as
// Robot.configuration makes them. For the .cpp files on Pinocchio (kinematics.cpp,
// dynamics.cpp); the headers the bindings include do not include Pinocchio.
#pragma once

#include <Eigen/Core>
#include <string>

#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/serialization/model.hpp>

namespace pdsc {

struct LoadedModel {
  explicit LoadedModel(const std::string& text) {
    model.loadFromString(text);
    data = pinocchio::Data(model);
    q0 = pinocchio::neutral(model);
    q.resize(model.nq);
  }

  // As Robot.configuration: q = integrate(model, q0, theta), into q.
  const Eigen::VectorXd& configuration(const Eigen::Ref<const Eigen::VectorXd>& theta) {
    pinocchio::integrate(model, q0, theta, q);
    return q;
  }

  pinocchio::Model model;
  pinocchio::Data data;
  Eigen::VectorXd q0, q;
};

}  // namespace pdsc
