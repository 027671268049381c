// The extension module pdsc._native: the closed loop compiled on Pinocchio's C++ API, which
// pdsc/sim/native.py packs runs for and unpacks.
#include <nanobind/nanobind.h>

#include "pdsc/bindings/bindings.hpp"

NB_MODULE(_native, m) {
  m.doc() = "pdsc's closed loop compiled on Pinocchio's C++ API (see pdsc.sim.native)";
  pdsc::bind_model(m);
  pdsc::bind_motion(m);
  pdsc::bind_control(m);
  pdsc::bind_sim(m);
}
