// Perturbations of a run (PerturbedController): the law sees
// measured states (band-limited noise, smoothed encoder quantisation, direct or filtered
// velocity), its torque is limited, and disturbances are added. With the defaults
// (nothing set) the chain is the identity and the law sees the true state.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <complex>
#include <vector>

#include "pdsc/control/laws.hpp"

namespace pdsc {

// NoiseSignal: Re sum_j c_j w^j, w = exp(i omega0 t), j = 1..N, and its time derivative.
struct NoiseSpec {
  MatrixXd re, im;  // (channels, N): c_j
  double omega0 = 0;
  bool active() const { return re.size() > 0; }
};

class Noise {
 public:
  explicit Noise(const NoiseSpec& s) : s_(s), z_(s.re.cols()) {}

  template <class V, class R>
  void value_and_rate(double t, V&& v, R* rate) {
    const Index N = s_.re.cols();
    const std::complex<double> w = std::exp(std::complex<double>(0.0, s_.omega0 * t));
    std::complex<double> p(1.0, 0.0);
    for (Index j = 0; j < N; ++j) z_[j] = (p *= w);
    for (Index c = 0; c < s_.re.rows(); ++c) {
      double val = 0, dval = 0;
      for (Index j = 0; j < N; ++j) {
        // Re(c z) and Re(i omega_j c z)
        const double cr = s_.re(c, j), ci = s_.im(c, j), zr = z_[j].real(), zi = z_[j].imag();
        const double re = cr * zr - ci * zi, im = cr * zi + ci * zr;
        val += re;
        dval -= s_.omega0 * (j + 1) * im;
      }
      v[c] = val;
      if (rate) (*rate)[c] = dval;
    }
  }

 private:
  const NoiseSpec& s_;
  std::vector<std::complex<double>> z_;
};

struct PerturbationSpec {
  NoiseSpec noise;               // measurement noise (angles), empty if none
  double q_step = 0;             // encoder step; 0: no quantiser
  double q_smoothing = 0.1;
  bool filtered = false;         // velocity estimate "filtered"
  double wc = 0;                 // its cutoff (rad/s)
  VectorXd q_meas0;              // filter's initial measured angle
  VectorXd limit;                // torque limits; empty: none
  int limit_tanh = 0;            // 0 "clip", 1 "tanh"
  // disturbances: steps (torque, t_on, rise_time), sines (amplitude, frequency, phase), noise
  std::vector<VectorXd> step_torque;
  std::vector<double> step_t_on, step_rise;
  std::vector<VectorXd> sine_amplitude;
  std::vector<double> sine_frequency, sine_phase;
  NoiseSpec disturbance_noise;
};

// The law behind the measurement chain: what the plant sees as "the controller".
class Controller {
 public:
  Controller(const LawSpec& law, const PerturbationSpec& p, const Trajectory& traj, const Reference* ref, Index nv)
      : law_(law, traj, ref, nv), p_(p), noise_(p.noise), dnoise_(p.disturbance_noise), nv_(nv),
        n_in_(law_.n_internal()), qm_(nv), vm_(nv), dq_(nv), dvth_(nv), dvthd_(nv), n_(nv), dn_(nv),
        tau_in_(nv), slope_(nv), dist_(nv), nd_(nv), A_(nv, nv), D_(nv, nv), Z_(nv, n_in_), rin_(n_in_), zq_in_(n_in_, nv) {}

  Index n_internal() const { return n_in_ + (p_.filtered ? nv_ : 0); }
  void reset() { law_.reset(); }
  void start(double t) { law_.start(t); }
  void do_switch(double t) { law_.do_switch(t); }

  template <class Th>
  bool switching_surface(double t, const Th& th, double& g) {
    angles(t, th);
    return law_.switching_surface(t, qm_, g);
  }

  // tau at a state; with A given also dtau/dtheta, dtau/dtheta_dot, dtau/dz.
  template <class Th, class Thd, class Z, class Tau>
  void torque(double t, const Th& th, const Thd& thd, const Z& z, Tau&& tau, MatrixXd* A = nullptr,
              MatrixXd* D = nullptr, MatrixXd* Zp = nullptr) {
    double dv_dx = measure(t, th, thd, z);
    const auto z_in = z.head(n_in_);
    if (A) law_.torque(t, qm_, vm_, z_in, tau_in_, &A_, &D_, &Z_);
    else law_.torque(t, qm_, vm_, z_in, tau_in_);
    saturate();
    disturbance(t);
    tau = tau_in_ + dist_;
    if (!A) return;
    for (Index i = 0; i < nv_; ++i)
      for (Index j = 0; j < nv_; ++j) {
        (*A)(i, j) = slope_[i] * (A_(i, j) * dq_[j] + D_(i, j) * dvth_[j]);
        (*D)(i, j) = slope_[i] * D_(i, j) * dvthd_[j];
      }
    Zp->setZero();
    for (Index i = 0; i < nv_; ++i) {
      for (Index k = 0; k < n_in_; ++k) (*Zp)(i, k) = slope_[i] * Z_(i, k);
      if (p_.filtered)
        for (Index k = 0; k < nv_; ++k) (*Zp)(i, n_in_ + k) = slope_[i] * D_(i, k) * dv_dx;
    }
  }

  // dz/dt and, if zq is given, dz/dtheta, dz/dtheta_dot, dz/dz.
  template <class Th, class Thd, class Z, class R>
  void internal_rate(double t, const Th& th, const Thd& thd, const Z& z, R&& rate, MatrixXd* zq = nullptr,
                     MatrixXd* zv = nullptr, MatrixXd* zz = nullptr) {
    if (!n_internal()) return;
    const double dv_dx = measure(t, th, thd, z);
    if (zq) { zq->setZero(); zv->setZero(); zz->setZero(); }
    if (n_in_) {
      law_.internal_rate(t, qm_, rin_, zq ? &zq_in_ : nullptr);
      rate.head(n_in_) = rin_;
      // The inner rate depends on the measured angle only (PSC's integral coupling).
      if (zq) zq->topRows(n_in_) = zq_in_ * dq_.asDiagonal();
    }
    if (p_.filtered) {
      rate.tail(nv_) = vm_;
      if (zq) {
        zq->bottomRows(nv_) = dvth_.asDiagonal();
        zz->bottomRightCorner(nv_, nv_).diagonal().setConstant(dv_dx);
      }
    }
  }

 private:
  template <class Th>
  void angles(double t, const Th& th) {
    if (noise_active()) { noise_.value_and_rate(t, n_, &dn_); qm_ = th + n_; }
    else { qm_ = th; dn_.setZero(); }
    if (p_.q_step > 0) {
      const double r = 1.0 - p_.q_smoothing;
      for (Index j = 0; j < nv_; ++j) {
        const double a = 2 * M_PI * qm_[j] / p_.q_step, s = std::sin(a), c = std::cos(a);
        qm_[j] -= p_.q_step / M_PI * std::atan2(r * s, 1 + r * c);
        dq_[j] = (1 - r * r) / (1 + 2 * r * c + r * r);
      }
    } else {
      dq_.setOnes();
    }
  }

  // Measured angle and velocity into qm_, vm_ and their diagonal partials; dv/dx_filter.
  template <class Th, class Thd, class Z>
  double measure(double t, const Th& th, const Thd& thd, const Z& z) {
    angles(t, th);
    if (p_.filtered) {
      vm_ = p_.wc * (qm_ - p_.q_meas0 - z.segment(n_in_, nv_));
      dvth_ = p_.wc * dq_;
      dvthd_.setZero();
      return -p_.wc;
    }
    vm_ = thd + dn_;
    dvth_.setZero();
    dvthd_.setOnes();
    return 0.0;
  }

  bool noise_active() const { return p_.noise.active(); }

  void saturate() {
    if (!p_.limit.size()) { slope_.setOnes(); return; }
    for (Index j = 0; j < nv_; ++j) {
      const double L = p_.limit[j], u = tau_in_[j];
      if (p_.limit_tanh) {
        const double th = std::tanh(u / L);
        tau_in_[j] = L * th;
        slope_[j] = 1.0 - th * th;
      } else {
        slope_[j] = std::abs(u) <= L ? 1.0 : 0.0;
        tau_in_[j] = std::min(std::max(u, -L), L);
      }
    }
  }

  void disturbance(double t) {
    dist_.setZero();
    for (std::size_t k = 0; k < p_.step_torque.size(); ++k) {
      const double tau = std::min(std::max((t - p_.step_t_on[k]) / p_.step_rise[k], 0.0), 1.0);
      dist_ += tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)) * p_.step_torque[k];
    }
    for (std::size_t k = 0; k < p_.sine_amplitude.size(); ++k)
      dist_ += p_.sine_amplitude[k] * std::sin(2 * M_PI * p_.sine_frequency[k] * t + p_.sine_phase[k]);
    if (p_.disturbance_noise.active()) {
      dnoise_.value_and_rate(t, nd_, static_cast<VectorXd*>(nullptr));
      dist_ += nd_;
    }
  }

  Law law_;
  const PerturbationSpec& p_;
  Noise noise_, dnoise_;
  Index nv_, n_in_;
  VectorXd qm_, vm_, dq_, dvth_, dvthd_, n_, dn_, tau_in_, slope_, dist_, nd_;
  MatrixXd A_, D_, Z_;
  VectorXd rin_;
  MatrixXd zq_in_;
};

}  // namespace pdsc
