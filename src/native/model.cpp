// See model.hpp: the one file that compiles Pinocchio's model deserialization.
#include "model.hpp"

#include <pinocchio/serialization/model.hpp>

namespace pdsc {

void load_model(const std::string& text, pinocchio::Model& model) { model.loadFromString(text); }

}  // namespace pdsc
