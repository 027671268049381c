// The plant on Pinocchio's C++ API and the controller (see closed_loop.hpp).
#include "pdsc/sim/closed_loop.hpp"

#include <stdexcept>

#include <pinocchio/algorithm/aba-derivatives.hpp>
#include <pinocchio/algorithm/aba.hpp>

#include "pdsc/model/robot.hpp"
#include "pdsc/sim/perturbations.hpp"

namespace pdsc {

namespace {
// The runs of a sweep come many on one plant: the model last parsed is kept (per thread)
// with its text, and a run on the same text copies it instead of parsing it again.
const pinocchio::Model& load(const std::string& text) {
  thread_local std::string last_text;
  thread_local pinocchio::Model last;
  if (text != last_text) {
    pinocchio::Model m;
    load_model(text, m);
    last = std::move(m);
    last_text = text;
  }
  return last;
}
}  // namespace

struct ClosedLoop::Impl : LoadedModel {
  explicit Impl(const RunSpec& s)
      : LoadedModel(load(s.model)), spec(s), nv(model.nv),
        ctrl(s.law, s.perturbation, s.trajectory, s.reference.segments.empty() ? nullptr : &s.reference, model.nv),
        nz(ctrl.n_internal()), nx(2 * nv + nz), tau(nv), u(nv), F(nv), dF(nv), A(nv, nv), D(nv, nv), Z(nv, nz),
        zq(nz, nv), zv(nz, nv), zz(nz, nz), Minv(nv, nv), zrate(nz) {}

  // The plant's input at (t, x), shared by rhs and jacobian: tau (held, or the law's,
  // with its partials A, D, Z when asked), q from th, friction F, and u = tau - F.
  template <class Th, class Thd, class Zs>
  void plant_input(double t, const Th& th, const Thd& thd, const Zs& z, const Eigen::VectorXd* held,
                   bool partials) {
    if (held) tau = *held;
    else if (partials) ctrl.torque(t, th, thd, z, tau, &A, &D, &Z);
    else ctrl.torque(t, th, thd, z, tau);
    configuration(th);
    spec.friction.torque(thd, F);
    u = tau - F;
  }

  const RunSpec& spec;
  Eigen::Index nv;
  Controller ctrl;
  Eigen::Index nz, nx;
  Eigen::VectorXd tau, u, F, dF;
  Eigen::MatrixXd A, D, Z, zq, zv, zz, Minv;
  Eigen::VectorXd zrate;
};

ClosedLoop::ClosedLoop(const RunSpec& spec) : impl_(std::make_unique<Impl>(spec)) {}
ClosedLoop::~ClosedLoop() = default;

Eigen::Index ClosedLoop::nv() const { return impl_->nv; }
Eigen::Index ClosedLoop::nx() const { return impl_->nx; }

void ClosedLoop::rhs(double t, const Eigen::VectorXd& x, Eigen::VectorXd& dx) {
  ++nfev;
  Impl& m = *impl_;
  const Eigen::Index nv = m.nv, nz = m.nz;
  const auto th = x.head(nv), thd = x.segment(nv, nv), z = x.tail(nz);
  m.plant_input(t, th, thd, z, held_, false);
  pinocchio::aba(m.model, m.data, ConstRef(m.q), ConstRef(thd), ConstRef(m.u), pinocchio::Convention::LOCAL);
  dx.resize(m.nx);
  dx.head(nv) = thd;
  dx.segment(nv, nv) = m.data.ddq;
  if (nz) m.ctrl.internal_rate(t, th, thd, z, dx.tail(nz));
}

void ClosedLoop::jacobian(double t, const Eigen::VectorXd& x, Eigen::MatrixXd& J) {
  ++njev;
  Impl& m = *impl_;
  const Eigen::Index nv = m.nv, nz = m.nz;
  const auto th = x.head(nv), thd = x.segment(nv, nv), z = x.tail(nz);
  m.plant_input(t, th, thd, z, held_, true);
  m.spec.friction.derivative(thd, m.dF);
  pinocchio::computeABADerivatives(m.model, m.data, m.q, thd, m.u);
  m.Minv = m.data.Minv.triangularView<Eigen::Upper>();
  m.Minv.triangularView<Eigen::StrictlyLower>() = m.Minv.transpose();
  J.setZero(m.nx, m.nx);
  J.block(0, nv, nv, nv).setIdentity();
  J.block(nv, 0, nv, nv) = m.data.ddq_dq;
  J.block(nv, nv, nv, nv) = m.data.ddq_dv - m.Minv * m.dF.asDiagonal();
  if (!held_) {
    J.block(nv, 0, nv, nv).noalias() += m.Minv * m.A;
    J.block(nv, nv, nv, nv).noalias() += m.Minv * m.D;
    if (nz) J.block(nv, 2 * nv, nv, nz).noalias() = m.Minv * m.Z;
  }
  if (nz) {
    m.ctrl.internal_rate(t, th, thd, z, m.zrate, &m.zq, &m.zv, &m.zz);
    J.block(2 * nv, 0, nz, nv) = m.zq;
    J.block(2 * nv, nv, nz, nv) = m.zv;
    J.block(2 * nv, 2 * nv, nz, nz) = m.zz;
  }
}

void ClosedLoop::torque(double t, const Eigen::VectorXd& x, Eigen::VectorXd& tau) {
  Impl& m = *impl_;
  tau.resize(m.nv);
  m.ctrl.torque(t, x.head(m.nv), x.segment(m.nv, m.nv), x.tail(m.nz), tau);
}

bool ClosedLoop::switching_surface(double t, const Eigen::VectorXd& x, double& g) {
  return impl_->ctrl.switching_surface(t, x.head(impl_->nv), g);
}

void ClosedLoop::do_switch(double t) { impl_->ctrl.do_switch(t); }

bool ClosedLoop::settle(double t, const Eigen::VectorXd& x, double& g) {
  impl_->ctrl.start(t);
  while (switching_surface(t, x, g) && g >= 0) do_switch(t);
  return switching_surface(t, x, g);
}

// ------------------------------------------------------------------ Probe
struct Probe::Impl {
  explicit Impl(const RunSpec& s) : loop(s) {}
  ClosedLoop loop;
};

Probe::Probe(const RunSpec& spec) : impl(new Impl(spec)) {}
Probe::~Probe() { delete impl; }

Eigen::VectorXd Probe::rhs(double t, const Eigen::VectorXd& x) {
  Eigen::VectorXd dx(impl->loop.nx());
  impl->loop.rhs(t, x, dx);
  return dx;
}

Eigen::MatrixXd Probe::jacobian(double t, const Eigen::VectorXd& x) {
  Eigen::MatrixXd J(impl->loop.nx(), impl->loop.nx());
  impl->loop.jacobian(t, x, J);
  return J;
}

Eigen::VectorXd Probe::torque(double t, const Eigen::VectorXd& x) {
  Eigen::VectorXd tau(impl->loop.nv());
  impl->loop.torque(t, x, tau);
  return tau;
}

void Probe::set_pieces(double t, int n_switches) {
  for (int i = 0; i < n_switches; ++i) impl->loop.do_switch(t);
}

}  // namespace pdsc
