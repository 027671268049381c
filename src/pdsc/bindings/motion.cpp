// Bindings of the motion stage: the quintic Hermite pieces, the desired joint motion and
// the position-domain lookup, packed by pdsc/sim/native.py and evaluated here; the placement
// search's coarse check of a candidate (pdsc/motion/placement/checks.py).
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include <stdexcept>

#include "pdsc/bindings/bindings.hpp"
#include "pdsc/motion/interpolation.hpp"
#include "pdsc/motion/placement/checks.hpp"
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

void bind_placement_checks(nb::module_& m) {
  m.def("coarse_check", [](TaskKinematics& kin, const Eigen::Ref<const RowMatrixXd>& poses,
                           const Eigen::Ref<const RowMatrixXd>& rates, const Eigen::Ref<const RowMatrixXd>& flow_a,
                           const Eigen::Ref<const RowMatrixXd>& flow_m, const Eigen::Ref<const RowMatrixXd>& flow_b,
                           const Eigen::Ref<const Eigen::VectorXd>& h, Eigen::Index n,
                           const Eigen::Ref<const Eigen::VectorXd>& theta0, const Eigen::VectorXd& lo,
                           const Eigen::VectorXd& hi, const std::vector<double>& thresholds, int master,
                           const std::vector<int>& slaves) {
    if (thresholds.size() != 4)
      throw std::invalid_argument("thresholds: limit margin, singular value, relative rate, servo margin");
    CoarseLimits lim{lo, hi, thresholds[0], thresholds[1], thresholds[2], thresholds[3], master, slaves};
    const CoarseOutcome o = coarse_check(kin, poses, rates, flow_a, flow_m, flow_b, h, n, theta0, lim);
    return nb::make_tuple(static_cast<int>(o.status), o.segment, o.node, o.sign, o.theta, o.evaluations);
  }, "kinematics"_a, "poses"_a, "rates"_a, "flow_a"_a, "flow_m"_a, "flow_b"_a, "h"_a, "n"_a, "theta0"_a, "lo"_a,
     "hi"_a, "thresholds"_a, "master"_a, "slaves"_a,
     "The coarse check of one candidate: (status, segment, node, master sign before it, angles, nodes checked).");
  m.def("screen_seeds", [](TaskKinematics& kin, const Eigen::Ref<const RowMatrixXd>& seeds, const std::vector<int>& rows,
                           bool planar, bool derive_tool, const Eigen::Matrix3d& R, const Eigen::Vector3d& origin,
                           const Eigen::Matrix3d& tool, const Eigen::Vector3d& start, const std::vector<bool>& free,
                           const Eigen::Ref<const RowMatrixXd>& poses, const Eigen::Ref<const RowMatrixXd>& rates,
                           const Eigen::Ref<const RowMatrixXd>& flow_a, const Eigen::Ref<const RowMatrixXd>& flow_m,
                           const Eigen::Ref<const RowMatrixXd>& flow_b, const Eigen::Ref<const Eigen::VectorXd>& h,
                           Eigen::Index n, const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                           const std::vector<double>& thresholds, int master, const std::vector<int>& slaves) {
    if (thresholds.size() != 4)
      throw std::invalid_argument("thresholds: limit margin, singular value, relative rate, servo margin");
    CoarseLimits lim{lo, hi, thresholds[0], thresholds[1], thresholds[2], thresholds[3], master, slaves};
    CandidateTask task{rows, planar, derive_tool, R, tool, origin, start, free};
    const SeedOutcomes o = screen_seeds(kin, seeds, task, poses, rates, flow_a, flow_m, flow_b, h, n, lim);
    return nb::make_tuple(o.status, o.segment, o.node, o.sign, o.theta, o.start, o.evaluations);
  }, "kinematics"_a, "seeds"_a, "rows"_a, "planar"_a, "derive_tool"_a, "rotation"_a, "origin"_a, "tool"_a, "start"_a,
     "free"_a, "poses"_a, "rates"_a, "flow_a"_a, "flow_m"_a, "flow_b"_a, "h"_a, "n"_a, "lo"_a, "hi"_a,
     "thresholds"_a, "master"_a, "slaves"_a,
     "One candidate from each IK start guess: (status, segment, node, sign, angles, starts (S, nv) each, "
     "evaluations).");
}

}  // namespace

void bind_motion(nb::module_& m) {
  bind_interpolation(m);
  bind_trajectory(m);
  bind_reference(m);
  bind_placement_checks(m);
}

}  // namespace pdsc
