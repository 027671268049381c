// The one file that compiles Pinocchio's model deserialization (see robot.hpp).
#include "pdsc/model/robot.hpp"

#include <pinocchio/serialization/model.hpp>

namespace pdsc {

void load_model(const std::string& text, pinocchio::Model& model) { model.loadFromString(text); }

}  // namespace pdsc
