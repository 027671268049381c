// Piecewise quintic Hermite evaluation: the coefficients are built in Python
// (QuinticHermite.coef) and evaluated here, value and two derivatives at one abscissa,
// without allocation.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <stdexcept>

namespace pdsc {

struct QuinticHermite {
  Eigen::VectorXd breaks;  // (K,) left end of each interval
  Eigen::MatrixXd coef;    // (6 K, d): rows 6 i .. 6 i + 5 are a0..a5 of interval i

  QuinticHermite() = default;
  QuinticHermite(Eigen::VectorXd b, Eigen::MatrixXd c) : breaks(std::move(b)), coef(std::move(c)) {
    if (breaks.size() < 1 || coef.rows() != 6 * breaks.size())
      throw std::invalid_argument("QuinticHermite: coef must have 6 rows per interval");
  }

  Eigen::Index dim() const { return coef.cols(); }

  // Interval of x: the last break <= x (the end pieces extend polynomially).
  Eigen::Index index(double x) const {
    const double* b = breaks.data();
    const Eigen::Index n = breaks.size();
    const Eigen::Index i = std::upper_bound(b, b + n, x) - b - 1;
    return std::max<Eigen::Index>(i, 0);
  }

  template <class V, class D, class DD>
  void eval3(double x, V&& v, D&& d, DD&& dd) const {
    const Eigen::Index i = index(x);
    const double s = x - breaks[i];
    const double s2 = s * s, s3 = s2 * s, s4 = s2 * s2, s5 = s3 * s2;
    const auto c = coef.middleRows(6 * i, 6);
    v = (c.row(0) + s * c.row(1) + s2 * c.row(2) + s3 * c.row(3) + s4 * c.row(4) + s5 * c.row(5)).transpose();
    d = (c.row(1) + 2 * s * c.row(2) + 3 * s2 * c.row(3) + 4 * s3 * c.row(4) + 5 * s4 * c.row(5)).transpose();
    dd = (2 * c.row(2) + 6 * s * c.row(3) + 12 * s2 * c.row(4) + 20 * s3 * c.row(5)).transpose();
  }
};

}  // namespace pdsc
