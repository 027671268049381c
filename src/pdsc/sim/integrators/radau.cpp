// RADAU5 as scipy.integrate.Radau implements it (scipy/integrate/_ivp/radau.py), in C++:
// the same constants, Newton iteration, error estimate, step-size control and dense
// output, so that the native engine takes the steps the Python engine takes.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>

#include "pdsc/sim/integrators/integrator.hpp"

namespace pdsc {
namespace {

using Eigen::Index;
using Eigen::MatrixXcd;
using Eigen::MatrixXd;
using Eigen::VectorXcd;
using Eigen::VectorXd;
using cd = std::complex<double>;

const double S6 = std::sqrt(6.0);
const double C[3] = {(4 - S6) / 10, (4 + S6) / 10, 1.0};
const double E[3] = {(-13 - 7 * S6) / 3, (-13 + 7 * S6) / 3, -1.0 / 3};
const double MU_REAL = 3 + std::pow(3.0, 2.0 / 3) - std::pow(3.0, 1.0 / 3);
const cd MU_COMPLEX(3 + 0.5 * (std::pow(3.0, 1.0 / 3) - std::pow(3.0, 2.0 / 3)),
                    -0.5 * (std::pow(3.0, 5.0 / 6) + std::pow(3.0, 7.0 / 6)));
const double T[3][3] = {{0.09443876248897524, -0.14125529502095421, 0.03002919410514742},
                        {0.25021312296533332, 0.20412935229379994, -0.38294211275726192},
                        {1, 1, 0}};
const double TI[3][3] = {{4.17871859155190428, 0.32768282076106237, 0.52337644549944951},
                         {-4.17871859155190428, -0.32768282076106237, 0.47662355450055044},
                         {0.50287263494578682, -2.57192694985560522, 0.59603920482822492}};
const double P[3][3] = {{13.0 / 3 + 7 * S6 / 3, -23.0 / 3 - 22 * S6 / 3, 10.0 / 3 + 5 * S6},
                        {13.0 / 3 - 7 * S6 / 3, -23.0 / 3 + 22 * S6 / 3, 10.0 / 3 - 5 * S6},
                        {1.0 / 3, -8.0 / 3, 10.0 / 3}};
constexpr int NEWTON_MAXITER = 6;
constexpr double MIN_FACTOR = 0.2, MAX_FACTOR = 10;
const double EPS = std::numeric_limits<double>::epsilon();

double rms(const VectorXd& v) { return v.norm() / std::sqrt(double(v.size())); }

// predict_factor of scipy's radau.py; old < 0 stands for None.
double predict_factor(double h, double h_old, double err, double err_old) {
  double multiplier = 1;
  if (!(err_old < 0 || h_old < 0 || err == 0)) multiplier = h / h_old * std::pow(err_old / err, 0.25);
  return std::min(1.0, multiplier) * std::pow(err, -0.25);
}

class Radau5 final : public Integrator {
 public:
  Radau5(OdeSystem& sys, Index n, double rtol, double atol)
      : sys_(sys), n_(n), rtol_(rtol), atol_(atol), newton_tol_(std::max(10 * EPS / rtol, std::min(0.03, std::sqrt(rtol)))),
        f_(n), f_new_(n), y_new_(n), y_old_(n), scale_(n), J_(n, n), Z_(3, n), Z0_(3, n), W_(3, n), F_(3, n),
        dW_(3, n), Q_(n, 3), tmp_(n), err_(n), Mr_(n, n), Mc_(n, n), fr_(n), fc_(n), dWr_(n), dWc_(n) {
    y.resize(n);
  }

  void start(double t0, const VectorXd& y0, double t_bound) override {
    t = t_old = t0;
    y = y0;
    t_bound_ = t_bound;
    sys_.rhs(t, y, f_);
    h_abs_ = initial_step();
    h_abs_old_ = err_old_ = -1;
    have_sol_ = false;
    sys_.jacobian(t, y, J_);
    current_jac_ = true;
    have_lu_ = false;
  }

  bool step(std::string& why) override {
    const double min_step = 10 * std::abs(std::nextafter(t, std::numeric_limits<double>::infinity()) - t);
    double h_abs = h_abs_, h_abs_old = h_abs_old_, err_old = err_old_;
    if (h_abs_ < min_step) { h_abs = min_step; h_abs_old = err_old = -1; }
    bool rejected = false, accepted = false;
    double h = 0, t_new = 0, error_norm = 0, rate = -1, safety = 0;
    int n_iter = 0;
    while (!accepted) {
      if (h_abs < min_step) { why = "Required step size is less than spacing between numbers."; return false; }
      h = h_abs;
      t_new = t + h;
      if (t_new - t_bound_ > 0) t_new = t_bound_;
      h = t_new - t;
      h_abs = std::abs(h);
      if (!have_sol_) Z0_.setZero();
      else
        for (int i = 0; i < 3; ++i) {
          dense(t + h * C[i], tmp_);
          Z0_.row(i) = (tmp_ - y).transpose();
        }
      scale_ = atol_ + y.array().abs() * rtol_;
      bool converged = false;
      while (!converged) {
        if (!have_lu_) factorize(h);
        converged = collocation(h, n_iter, rate);
        if (!converged) {
          if (current_jac_) break;
          sys_.jacobian(t, y, J_);
          current_jac_ = true;
          have_lu_ = false;
        }
      }
      if (!converged) {
        h_abs *= 0.5;
        have_lu_ = false;
        continue;
      }
      y_new_ = y + Z_.row(2).transpose();
      // ZE = Z^T E / h; error = LU_real \ (f + ZE)
      tmp_ = (E[0] * Z_.row(0) + E[1] * Z_.row(1) + E[2] * Z_.row(2)).transpose() / h;
      err_ = lu_real_.solve(f_ + tmp_);
      scale_ = atol_ + y.array().abs().max(y_new_.array().abs()) * rtol_;
      error_norm = rms((err_.array() / scale_.array()).matrix());
      safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter);
      if (rejected && error_norm > 1) {
        VectorXd ye = y + err_;
        sys_.rhs(t, ye, f_new_);
        err_ = lu_real_.solve(f_new_ + tmp_);
        error_norm = rms((err_.array() / scale_.array()).matrix());
      }
      if (error_norm > 1) {
        const double factor = predict_factor(h_abs, h_abs_old, error_norm, err_old);
        h_abs *= std::max(MIN_FACTOR, safety * factor);
        have_lu_ = false;
        rejected = true;
      } else {
        accepted = true;
      }
    }
    const bool recompute_jac = n_iter > 2 && rate > 1e-3;
    double factor = predict_factor(h_abs, h_abs_old, error_norm, err_old);
    factor = std::min(MAX_FACTOR, safety * factor);
    if (!recompute_jac && factor < 1.2) factor = 1;
    else have_lu_ = false;
    sys_.rhs(t_new, y_new_, f_new_);
    if (recompute_jac) {
      sys_.jacobian(t_new, y_new_, J_);
      current_jac_ = true;
    } else {
      current_jac_ = false;
    }
    h_abs_old_ = h_abs_;
    err_old_ = error_norm;
    h_abs_ = h_abs * factor;
    y_old_ = y;
    t_old = t;
    t = t_new;
    y = y_new_;
    f_ = f_new_;
    // Dense output: Q = Z^T P
    for (int j = 0; j < 3; ++j) Q_.col(j) = (Z_.row(0) * P[0][j] + Z_.row(1) * P[1][j] + Z_.row(2) * P[2][j]).transpose();
    h_sol_ = t - t_old;
    have_sol_ = true;
    return true;
  }

  void dense(double tq, VectorXd& out) override {
    const double x = (tq - t_old) / h_sol_;
    out = y_old_ + Q_.col(0) * x + Q_.col(1) * (x * x) + Q_.col(2) * (x * x * x);
  }

 private:
  double initial_step() {
    const double interval = std::abs(t_bound_ - t);
    if (interval == 0.0) return 0.0;
    VectorXd sc = atol_ + y.array().abs() * rtol_;
    const double d0 = rms((y.array() / sc.array()).matrix());
    const double d1 = rms((f_.array() / sc.array()).matrix());
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    h0 = std::min(h0, interval);
    VectorXd y1 = y + h0 * f_, f1(n_);
    sys_.rhs(t + h0, y1, f1);
    const double d2 = rms(((f1 - f_).array() / sc.array()).matrix()) / h0;
    double h1;
    if (d1 <= 1e-15 && d2 <= 1e-15) h1 = std::max(1e-6, h0 * 1e-3);
    else h1 = std::pow(0.01 / std::max(d1, d2), 1.0 / 4);
    return std::min({100 * h0, h1, interval});
  }

  void factorize(double h) {
    Mr_ = -J_;
    Mr_.diagonal().array() += MU_REAL / h;
    lu_real_.compute(Mr_);
    Mc_ = -J_.cast<cd>();
    Mc_.diagonal().array() += MU_COMPLEX / h;
    lu_complex_.compute(Mc_);
    have_lu_ = true;
  }

  // solve_collocation_system of scipy's radau.py.
  bool collocation(double h, int& n_iter, double& rate) {
    const double M_real = MU_REAL / h;
    const cd M_complex = MU_COMPLEX / h;
    for (int i = 0; i < 3; ++i) W_.row(i) = TI[i][0] * Z0_.row(0) + TI[i][1] * Z0_.row(1) + TI[i][2] * Z0_.row(2);
    Z_ = Z0_;
    double dW_norm_old = -1;
    rate = -1;
    bool converged = false;
    int k = 0;
    for (; k < NEWTON_MAXITER; ++k) {
      for (int i = 0; i < 3; ++i) {
        tmp_ = y + Z_.row(i).transpose();
        sys_.rhs(t + h * C[i], tmp_, fr_);
        F_.row(i) = fr_.transpose();
      }
      if (!F_.allFinite()) break;
      fr_ = (TI[0][0] * F_.row(0) + TI[0][1] * F_.row(1) + TI[0][2] * F_.row(2)).transpose() - M_real * W_.row(0).transpose();
      for (Index j = 0; j < n_; ++j) {
        const cd fj = cd(TI[1][0], TI[2][0]) * F_(0, j) + cd(TI[1][1], TI[2][1]) * F_(1, j) + cd(TI[1][2], TI[2][2]) * F_(2, j);
        fc_[j] = fj - M_complex * cd(W_(1, j), W_(2, j));
      }
      dWr_ = lu_real_.solve(fr_);
      dWc_ = lu_complex_.solve(fc_);
      dW_.row(0) = dWr_.transpose();
      dW_.row(1) = dWc_.real().transpose();
      dW_.row(2) = dWc_.imag().transpose();
      double ss = 0;
      for (int i = 0; i < 3; ++i) ss += (dW_.row(i).array() / scale_.transpose().array()).square().sum();
      const double dW_norm = std::sqrt(ss / (3.0 * n_));
      if (dW_norm_old >= 0) rate = dW_norm / dW_norm_old;
      if (rate >= 0 && (rate >= 1 || std::pow(rate, NEWTON_MAXITER - k) / (1 - rate) * dW_norm > newton_tol_)) break;
      W_ += dW_;
      for (int i = 0; i < 3; ++i) Z_.row(i) = T[i][0] * W_.row(0) + T[i][1] * W_.row(1) + T[i][2] * W_.row(2);
      if (dW_norm == 0 || (rate >= 0 && rate / (1 - rate) * dW_norm < newton_tol_)) {
        converged = true;
        break;
      }
      dW_norm_old = dW_norm;
    }
    n_iter = k + 1;
    return converged;
  }

  OdeSystem& sys_;
  Index n_;
  double rtol_, atol_, newton_tol_, t_bound_ = 0;
  double h_abs_ = 0, h_abs_old_ = -1, err_old_ = -1, h_sol_ = 1;
  bool have_sol_ = false, current_jac_ = true, have_lu_ = false;
  VectorXd f_, f_new_, y_new_, y_old_, scale_;
  MatrixXd J_, Z_, Z0_, W_, F_, dW_, Q_;
  VectorXd tmp_, err_;
  MatrixXd Mr_;
  MatrixXcd Mc_;
  Eigen::PartialPivLU<MatrixXd> lu_real_;
  Eigen::PartialPivLU<MatrixXcd> lu_complex_;
  VectorXd fr_;
  VectorXcd fc_, dWc_;
  VectorXd dWr_;
};

}  // namespace

std::unique_ptr<Integrator> make_radau5(OdeSystem& sys, Index n, double rtol, double atol) {
  return std::make_unique<Radau5>(sys, n, rtol, atol);
}

}  // namespace pdsc
