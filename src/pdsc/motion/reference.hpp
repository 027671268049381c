// Position-domain lookup (PositionDomainReference.lookup):
// r(q_m) = q_sd(sat(q_m)) and its first two q_m-derivatives by the chain rule through
// the smooth tanh saturation of the measured master angle to the segment's range; the
// weight of the hand-over between segments at a reversal (blend_weight, the quintic law
// of Eq. 41 over `blend` seconds), which the law applies (control/laws.hpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "pdsc/motion/interpolation.hpp"

namespace pdsc {

struct MasterSegment {
  double t_start = 0, q_min = 0, q_max = 0;
  int direction = 1;
  std::vector<QuinticHermite> pieces;
  std::vector<double> junctions;  // master angle at the end of each piece but the last
};

struct Reference {
  std::vector<MasterSegment> segments;
  double margin = 2e-5;
  double blend = 0.0;  // PositionDomainReference.reversal_blend (s)

  std::size_t segment_at(double t) const {
    std::size_t i = 0;
    for (std::size_t j = 0; j < segments.size(); ++j)
      if (t >= segments[j].t_start) i = j;
    return i;
  }

  // Saturated x and dx/dq_m, d2x/dq_m2.
  void saturate(const MasterSegment& seg, double q_m, double& x, double& d1, double& d2) const {
    const double bound = q_m > seg.q_max ? seg.q_max : (q_m < seg.q_min ? seg.q_min : q_m);
    if (bound == q_m) { x = q_m; d1 = 1.0; d2 = 0.0; return; }
    const double th = std::tanh((q_m - bound) / margin);
    x = bound + margin * th;
    d1 = 1.0 - th * th;
    d2 = -2.0 * th * (1.0 - th * th) / margin;
  }

  template <class V, class D, class DD>
  void table(const MasterSegment& seg, double q_m, int piece, V&& v, D&& d, DD&& dd) const {
    double x, s1, s2;
    saturate(seg, q_m, x, s1, s2);
    seg.pieces[piece].eval3(x, v, d, dd);
    dd = dd * (s1 * s1) + d * s2;
    d *= s1;
  }

  template <class V, class D, class DD>
  const MasterSegment& lookup(double t, double q_m, int piece, V&& v, D&& d, DD&& dd) const {
    const MasterSegment& seg = segments[segment_at(t)];
    table(seg, q_m, piece, v, d, dd);
    return seg;
  }

  // The hand-over weight beta of segment k at t and d(beta)/dt: 1 and 0 outside a blend.
  void blend_weight(double t, std::size_t k, double& beta, double& dbeta) const {
    if (k == 0 || blend == 0.0) { beta = 1.0; dbeta = 0.0; return; }
    const double u = std::min(std::max((t - segments[k].t_start) / blend, 0.0), 1.0);
    beta = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
    dbeta = 30.0 * u * u * (1.0 - u) * (1.0 - u) / blend;
  }
};

}  // namespace pdsc
