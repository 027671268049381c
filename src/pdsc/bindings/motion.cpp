// Bindings of the motion stage: the quintic Hermite pieces, the desired joint motion and
// the position-domain lookup, packed by pdsc/sim/native.py and evaluated here.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include "pdsc/bindings/bindings.hpp"
#include "pdsc/motion/interpolation.hpp"
#include "pdsc/motion/reference.hpp"
#include "pdsc/motion/trajectory.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace pdsc {
namespace {

void bind_interpolation(nb::module_& m) {
  nb::class_<QuinticHermite>(m, "QuinticHermite")
      .def(nb::init<Eigen::VectorXd, Eigen::MatrixXd>(), "breaks"_a, "coef"_a)
      .def("eval3", [](const QuinticHermite& p, double x) {
        Eigen::VectorXd v(p.dim()), d(p.dim()), dd(p.dim());
        p.eval3(x, v, d, dd);
        return nb::make_tuple(v, d, dd);
      });
}

void bind_trajectory(nb::module_& m) {
  nb::class_<Trajectory>(m, "Trajectory")
      .def(nb::init<>())
      .def_rw("bounds", &Trajectory::bounds)
      .def_rw("durations", &Trajectory::durations)
      .def_rw("splines", &Trajectory::splines)
      .def("at", [](const Trajectory& tr, double t) {
        const Eigen::Index n = tr.splines.at(0).dim();
        Eigen::VectorXd q(n), v(n), a(n);
        tr.at(t, q, v, a);
        return nb::make_tuple(q, v, a);
      });
}

void bind_reference(nb::module_& m) {
  nb::class_<MasterSegment>(m, "MasterSegment")
      .def(nb::init<>())
      .def_rw("t_start", &MasterSegment::t_start)
      .def_rw("direction", &MasterSegment::direction)
      .def_rw("q_min", &MasterSegment::q_min)
      .def_rw("q_max", &MasterSegment::q_max)
      .def_rw("pieces", &MasterSegment::pieces)
      .def_rw("junctions", &MasterSegment::junctions);

  nb::class_<Reference>(m, "Reference")
      .def(nb::init<>())
      .def_rw("segments", &Reference::segments)
      .def_rw("margin", &Reference::margin)
      .def_rw("blend", &Reference::blend)
      .def("lookup", [](const Reference& r, double t, double q_m, int piece) {
        const Eigen::Index n = r.segments.at(0).pieces.at(0).dim();
        Eigen::VectorXd v(n), d(n), dd(n);
        r.lookup(t, q_m, piece, v, d, dd);
        return nb::make_tuple(v, d, dd);
      });
}

}  // namespace

void bind_motion(nb::module_& m) {
  bind_interpolation(m);
  bind_trajectory(m);
  bind_reference(m);
}

}  // namespace pdsc
