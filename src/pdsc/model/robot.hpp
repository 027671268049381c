// A Pinocchio model loaded from its serialization (the model text of
// pdsc/model/robot.py, model_text) or copied from one loaded before, its data, and
// joint angles made a configuration as Robot.configuration makes them. For the .cpp
// files on Pinocchio (kinematics.cpp, dynamics.cpp, sim/closed_loop.cpp); the headers
// the bindings include do not include Pinocchio.
#pragma once

#include <Eigen/Core>
#include <string>

#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

namespace pdsc {

// pinocchio::Model::loadFromString, compiled in robot.cpp only: Boost.Serialization of
// every joint type is the heaviest code to compile here, and every file that called
// loadFromString would compile it again.
void load_model(const std::string& text, pinocchio::Model& model);

// Vectors as the compiled algorithms of Pinocchio's library take them. Its headers declare each
// algorithm compiled for one set of argument types (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION):
// aba, crba and forwardKinematics on Eigen::Ref<const VectorXd>, integrate on VectorXd. A call
// with those types links to the library's; a call with any other (a VectorXd for aba, a block
// for integrate) compiles the whole algorithm again in the calling file, for every joint type.
using ConstRef = Eigen::Ref<const Eigen::VectorXd>;

struct LoadedModel {
  explicit LoadedModel(const std::string& text) {
    load_model(text, model);
    make_data();
  }
  explicit LoadedModel(const pinocchio::Model& loaded) : model(loaded) { make_data(); }

  // As Robot.configuration: q = integrate(model, q0, theta), into q.
  const Eigen::VectorXd& configuration(const Eigen::Ref<const Eigen::VectorXd>& theta) {
    theta_ = theta;  // a VectorXd, as the library's integrate takes it (see ConstRef)
    pinocchio::integrate(model, q0, theta_, q);
    return q;
  }

  pinocchio::Model model;
  pinocchio::Data data;
  Eigen::VectorXd q0, q, theta_;

 private:
  void make_data() {
    data = pinocchio::Data(model);
    q0 = pinocchio::neutral(model);
    q.resize(model.nq);
    theta_.resize(model.nv);
  }
};

}  // namespace pdsc
