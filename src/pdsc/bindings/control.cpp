// Bindings of the control stage: the law's kind and the gain matrices (and, for the
// position-domain laws, the master and slaves) that the Python controller objects composed.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include "pdsc/bindings/bindings.hpp"
#include "pdsc/control/laws.hpp"

namespace nb = nanobind;

namespace pdsc {

void bind_control(nb::module_& m) {
  nb::enum_<LawKind>(m, "LawKind")
      .value("time_domain", LawKind::TimeDomain)
      .value("position_domain", LawKind::PositionDomain);

  nb::class_<LawSpec>(m, "LawSpec")
      .def(nb::init<>())
      .def_rw("kind", &LawSpec::kind)
      .def_rw("Ge", &LawSpec::Ge)
      .def_rw("Ged", &LawSpec::Ged)
      .def_rw("Gz", &LawSpec::Gz)
      .def_rw("TT", &LawSpec::TT)
      .def_rw("master", &LawSpec::master)
      .def_rw("slaves", &LawSpec::slaves)
      .def_rw("Kps_bar", &LawSpec::Kps_bar)
      .def_rw("Kds_bar", &LawSpec::Kds_bar)
      .def_rw("Kp_m", &LawSpec::Kp_m)
      .def_rw("Kd_m", &LawSpec::Kd_m)
      .def_rw("v_min", &LawSpec::v_min)
      .def_rw("floor_smooth", &LawSpec::floor_smooth);
}

}  // namespace pdsc
