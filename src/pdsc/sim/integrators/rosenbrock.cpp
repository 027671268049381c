// Boost.Odeint's controlled rosenbrock4 with dense output behind the Integrator interface.
#include <boost/numeric/odeint.hpp>
#include <cmath>

#include "pdsc/sim/integrators/integrator.hpp"

namespace pdsc {
namespace {

namespace odeint = boost::numeric::odeint;
using state_type = boost::numeric::ublas::vector<double>;
using matrix_type = boost::numeric::ublas::matrix<double>;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Controller = odeint::rosenbrock4_controller<odeint::rosenbrock4<double>>;
using Stepper = odeint::rosenbrock4_dense_output<Controller>;

class Rosenbrock4 final : public Integrator {
 public:
  Rosenbrock4(OdeSystem& sys, Eigen::Index n, double rtol, double atol)
      : sys_(sys), n_(n), rtol_(rtol), atol_(atol), xs_(n), xd_(n), x_(n), f0_(n), f1_(n), J_(n, n) {
    y.resize(n);
  }

  void start(double t0, const Eigen::VectorXd& y0, double t_bound) override {
    t = t_old = t0;
    y = y0;
    t_bound_ = t_bound;
    stepper_ = std::make_unique<Stepper>(Controller(atol_, rtol_));
    std::copy(y0.data(), y0.data() + n_, xs_.begin());
    stepper_->initialize(xs_, t0, std::min(dt_, t_bound - t0));
  }

  bool step(std::string& why) override {
    const double tc = stepper_->current_time();
    if (tc + stepper_->current_time_step() > t_bound_)
      stepper_->initialize(stepper_->current_state(), tc, t_bound_ - tc);
    try {
      stepper_->do_step(std::make_pair(std::ref(*this), Jacobi{this}));
    } catch (const odeint::step_adjustment_error& e) {
      why = e.what();
      return false;
    }
    t_old = stepper_->previous_time();
    t = stepper_->current_time();
    const auto& s = stepper_->current_state();
    std::copy(s.begin(), s.end(), y.data());
    dt_ = stepper_->current_time_step();
    return true;
  }

  void dense(double tq, Eigen::VectorXd& out) override {
    stepper_->calc_state(tq, xd_);
    out.resize(n_);
    std::copy(xd_.begin(), xd_.end(), out.data());
  }

  // The odeint system: the right-hand side ...
  void operator()(const state_type& x, state_type& dx, double tt) {
    std::copy(x.begin(), x.end(), x_.data());
    sys_.rhs(tt, x_, f0_);
    std::copy(f0_.data(), f0_.data() + n_, dx.begin());
  }

  // ... and its Jacobian with df/dt, one-sided inside [t, t_bound] (the references switch there).
  struct Jacobi {
    Rosenbrock4* self;
    void operator()(const state_type& x, matrix_type& J, double tt, state_type& dfdt) const {
      Rosenbrock4& r = *self;
      std::copy(x.begin(), x.end(), r.x_.data());
      r.sys_.rhs(tt, r.x_, r.f0_);
      double h = 1e-7 * std::max(1.0, std::abs(tt));
      if (tt + h > r.t_bound_) h = -h;
      r.sys_.rhs(tt + h, r.x_, r.f1_);
      for (Eigen::Index i = 0; i < r.n_; ++i) dfdt[i] = (r.f1_[i] - r.f0_[i]) / h;
      r.sys_.jacobian(tt, r.x_, r.J_);
      Eigen::Map<RowMatrix>(&J.data()[0], r.n_, r.n_) = r.J_;
    }
  };

 private:
  OdeSystem& sys_;
  Eigen::Index n_;
  double rtol_, atol_, t_bound_ = 0, dt_ = 1e-6;
  std::unique_ptr<Stepper> stepper_;
  state_type xs_, xd_;
  Eigen::VectorXd x_, f0_, f1_;
  Eigen::MatrixXd J_;
};

}  // namespace

std::unique_ptr<Integrator> make_rosenbrock4(OdeSystem& sys, Eigen::Index n, double rtol, double atol) {
  return std::make_unique<Rosenbrock4>(sys, n, rtol, atol);
}

}  // namespace pdsc
