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
  // nanobind reports the instances still alive when the interpreter ends as leaks. The
  // `pdsc` command ends with gc.freeze(), which leaves whatever is in reference cycles to the
  // operating system on purpose; it turns the report off first (pdsc.util.compiled.leave_to_exit).
  m.def("set_leak_warnings", [](bool on) { nanobind::set_leak_warnings(on); }, nanobind::arg("on"),
        "Whether nanobind reports the instances of this module alive at interpreter exit.");
}
