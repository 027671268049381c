// Desired joint motion q_d(t) (JointTrajectory.at): per contour
// segment a quintic Hermite theta(u) and the quintic timing law u = r((t - t_k) / T_k).
#pragma once

#include <vector>

#include "pdsc/motion/interpolation.hpp"

namespace pdsc {

struct Trajectory {
  std::vector<double> bounds;      // (S + 1,) segment boundaries in time
  std::vector<double> durations;   // (S,)
  std::vector<QuinticHermite> splines;

  template <class Q, class V, class A>
  void at(double t, Q&& q, V&& v, A&& a) const {
    const std::size_t S = durations.size();
    std::size_t k = S - 1;
    for (std::size_t i = 1; i + 1 < bounds.size(); ++i)
      if (t < bounds[i]) { k = i - 1; break; }
    const double T = durations[k];
    const double tau = std::min(std::max((t - bounds[k]) / T, 0.0), 1.0);
    const double t2 = tau * tau;
    const double r = t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
    const double dr = 30.0 * t2 * (1.0 - tau) * (1.0 - tau) / T;
    const double ddr = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T);
    splines[k].eval3(r, q, v, a);
    a = a * (dr * dr) + v * ddr;  // uses d1 before it is scaled
    v *= dr;
  }
};

}  // namespace pdsc
