// The study's four laws and their partial derivatives.
//
// TDC-PD and PSC (both couplings) are linear time-domain laws
//     tau = Ge e + Ged ed (+ Gz z),   dz/dt = TT e (PSC's integral coupling),
// with the gain matrices composed by the Python controller objects; PDC-PD and
// PDSC are the position-domain law of Eqs. (11)-(13) on the lookup.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <vector>

#include "pdsc/motion/reference.hpp"
#include "pdsc/motion/trajectory.hpp"

namespace pdsc {

using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::VectorXd;

enum class LawKind { TimeDomain = 0, PositionDomain = 1 };

struct LawSpec {
  LawKind kind = LawKind::TimeDomain;
  // time domain
  MatrixXd Ge, Ged, Gz, TT;  // Gz, TT empty unless the integral coupling
  // position domain
  int master = 0;
  std::vector<int> slaves;
  MatrixXd Kps_bar, Kds_bar;
  double Kp_m = 0, Kd_m = 0;
  double v_min = 0.05;
  int floor_smooth = 0;  // MasterRateFloor.form: 0 "max", 1 "smooth"

  Index n_internal() const { return kind == LawKind::TimeDomain ? Gz.cols() : 0; }
};

// One law with its working memory (sized at construction) and its discrete mode.
class Law {
 public:
  Law(const LawSpec& spec, const Trajectory& traj, const Reference* ref, Index nv)
      : s_(spec), traj_(traj), ref_(ref), nv_(nv), qd_(nv), vd_(nv), ad_(nv) {
    const Index ns = static_cast<Index>(spec.slaves.size());
    for (VectorXd* v : {&r_, &dr_, &ddr_, &ra_, &dra_, &ddra_, &rt_, &rtq_, &es_, &eds_, &tmp_, &a_sm_, &d_sm_})
      v->resize(ns);
    if (ref_) pieces_.assign(ref_->segments.size(), 0);
  }

  Index n_internal() const { return s_.n_internal(); }
  void reset() {
    std::fill(pieces_.begin(), pieces_.end(), 0);
    segment_ = -1;
  }
  // A solver run starts at t: the segment scheduled then is held to the run's end (as in pdsc/motion/reference.py).
  void start(double t) {
    if (ref_) segment_ = static_cast<long>(ref_->segment_at(t));
  }

  // tau (nv) and, if A is given, dtau/dtheta, dtau/dtheta_dot, dtau/dz.
  template <class Th, class Thd, class Z, class Tau>
  void torque(double t, const Th& th, const Thd& thd, const Z& z, Tau&& tau, MatrixXd* A = nullptr,
              MatrixXd* D = nullptr, MatrixXd* Zp = nullptr) {
    traj_.at(t, qd_, vd_, ad_);
    if (s_.kind == LawKind::TimeDomain) {
      tau = s_.Ge * (qd_ - th) + s_.Ged * (vd_ - thd);
      if (s_.Gz.cols()) tau += s_.Gz * z;
      if (A) { *A = -s_.Ge; *D = -s_.Ged; *Zp = s_.Gz; }
      return;
    }
    const int m = s_.master;
    const Index ns = static_cast<Index>(s_.slaves.size());
    tau[m] = s_.Kp_m * (qd_[m] - th[m]) + s_.Kd_m * (vd_[m] - thd[m]);
    const double sigma = evaluate(t, th[m]);
    double w, dw;
    rate(sigma, thd[m], w, dw);
    const double qd_m = thd[m];
    for (Index i = 0; i < ns; ++i) {
      const int j = s_.slaves[i];
      eds_[i] = dr_[i] * qd_m + rt_[i] - thd[j];
      es_[i] = r_[i] - th[j];
    }
    tmp_ = s_.Kps_bar * es_ + s_.Kds_bar * (eds_ / w);
    for (Index i = 0; i < ns; ++i) tau[s_.slaves[i]] = tmp_[i];
    if (!A) return;
    A->setZero(); D->setZero(); Zp->resize(nv_, 0);
    (*A)(m, m) = -s_.Kp_m;
    (*D)(m, m) = -s_.Kd_m;
    a_sm_.noalias() = s_.Kps_bar * dr_;
    tmp_ = (ddr_ * qd_m + rtq_) / w;
    a_sm_.noalias() += s_.Kds_bar * tmp_;
    tmp_ = dr_ / w - eds_ * (dw / (w * w));
    d_sm_.noalias() = s_.Kds_bar * tmp_;
    for (Index i = 0; i < ns; ++i) {
      const int si = s_.slaves[i];
      (*A)(si, m) = a_sm_[i];
      (*D)(si, m) = d_sm_[i];
      for (Index k = 0; k < ns; ++k) {
        (*A)(si, s_.slaves[k]) = -s_.Kps_bar(i, k);
        (*D)(si, s_.slaves[k]) = -s_.Kds_bar(i, k) / w;
      }
    }
  }

  // dz/dt = TT (q_d - theta) and its partial d/dtheta = -TT (the other partials vanish).
  template <class Th, class R>
  void internal_rate(double t, const Th& th, R&& rate_out, MatrixXd* zq = nullptr) {
    if (!n_internal()) return;
    traj_.at(t, qd_, vd_, ad_);
    rate_out = s_.TT * (qd_ - th);
    if (zq) *zq = -s_.TT;
  }

  // g(t, theta) whose crossing to g >= 0 switches pieces; false if there is none.
  template <class Th>
  bool switching_surface(double t, const Th& th, double& g) const {
    if (s_.kind != LawKind::PositionDomain) return false;
    const std::size_t k = segment(t);
    const MasterSegment& seg = ref_->segments[k];
    const int p = pieces_[k];
    if (p >= static_cast<int>(seg.junctions.size())) return false;
    g = seg.direction * (th[s_.master] - seg.junctions[p]);
    return true;
  }

  void do_switch(double t) { pieces_[segment(t)] += 1; }
  const std::vector<int>& pieces() const { return pieces_; }

 private:
  // The active segment: the run's (start), else the schedule's at t.
  std::size_t segment(double t) const {
    return segment_ < 0 ? ref_->segment_at(t) : static_cast<std::size_t>(segment_);
  }

  // PositionDomainReference.evaluate: r, r', r'' into r_, dr_, ddr_, r_t and r_tq into rt_, rtq_
  // (zero but during a hand-over); returns the blended direction sigma.
  double evaluate(double t, double q_m) {
    const std::size_t k = segment(t);
    const MasterSegment& seg = ref_->segments[k];
    ref_->table(seg, q_m, pieces_[k], r_, dr_, ddr_);
    double beta, dbeta;
    ref_->blend_weight(t, k, beta, dbeta);
    if (beta == 1.0) { rt_.setZero(); rtq_.setZero(); return seg.direction; }
    const MasterSegment& old = ref_->segments[k - 1];
    ref_->table(old, q_m, pieces_[k - 1], ra_, dra_, ddra_);
    rt_ = dbeta * (r_ - ra_);
    rtq_ = dbeta * (dr_ - dra_);
    r_ = ra_ + beta * (r_ - ra_);
    dr_ = dra_ + beta * (dr_ - dra_);
    ddr_ = ddra_ + beta * (ddr_ - ddra_);
    return old.direction + beta * (seg.direction - old.direction);
  }

  // MasterRateFloor.rate: the divisor w > 0 and dw/dqd_m.
  void rate(double sigma, double qd_m, double& w, double& dw) const {
    const double v = sigma * qd_m;
    if (!s_.floor_smooth) {
      if (v > s_.v_min) { w = v; dw = sigma; } else { w = s_.v_min; dw = 0.0; }
      return;
    }
    const double vp = std::max(v, 0.0);
    w = std::hypot(vp, s_.v_min);
    dw = sigma * vp / w;
  }

  const LawSpec& s_;
  const Trajectory& traj_;
  const Reference* ref_;
  Index nv_;
  VectorXd qd_, vd_, ad_, r_, dr_, ddr_, ra_, dra_, ddra_, rt_, rtq_, es_, eds_, tmp_, a_sm_, d_sm_;
  std::vector<int> pieces_;
  long segment_ = -1;
};

}  // namespace pdsc
