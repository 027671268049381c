// Stribeck friction, Eq. (42), with the tanh-smoothed sign, and its derivative.
#pragma once

#include <Eigen/Core>
#include <cmath>

namespace pdsc {

struct Friction {
  bool active = true;  // false: NoFriction
  Eigen::VectorXd f_c, f_s, f_t, b;  // per joint
  double d = 2.0, v_smooth = 1e-3;

  template <class V, class F>
  void torque(const V& v, F&& out) const {
    if (!active) { out.setZero(); return; }
    for (Eigen::Index j = 0; j < v.size(); ++j) {
      const double st = f_c[j] + (f_s[j] - f_c[j]) * std::exp(-std::pow(std::abs(v[j]) / f_t[j], d));
      out[j] = st * std::tanh(v[j] / v_smooth) + b[j] * v[j];
    }
  }

  template <class V, class F>
  void derivative(const V& v, F&& out) const {
    if (!active) { out.setZero(); return; }
    for (Eigen::Index j = 0; j < v.size(); ++j) {
      const double a = std::abs(v[j]) / f_t[j];
      const double ex = std::exp(-std::pow(a, d));
      const double st = f_c[j] + (f_s[j] - f_c[j]) * ex;
      // For d < 1, a^(d-1) is infinite at rest, where its product with tanh vanishes.
      const double a_pow = std::pow(a > 0 ? a : 1.0, d - 1);
      const double sgn = (v[j] > 0) - (v[j] < 0);
      const double dst = (f_s[j] - f_c[j]) * ex * (-d) * a_pow * sgn / f_t[j];
      const double th = std::tanh(v[j] / v_smooth);
      out[j] = dst * th + st * (1 - th * th) / v_smooth + b[j];
    }
  }
};

}  // namespace pdsc
