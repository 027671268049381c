// The event loop of a run (see engine.hpp), the same as the Python engine's.
#include "pdsc/sim/engine.hpp"

#include <algorithm>
#include <boost/math/tools/roots.hpp>
#include <cstdint>
#include <stdexcept>
#include <cmath>

#include "pdsc/sim/closed_loop.hpp"
#include "pdsc/sim/integrators/integrator.hpp"

namespace pdsc {
namespace {

class Runner {
 public:
  Runner(const RunSpec& s, const Poll& p)
      : spec(s), poll(p), loop(s), nv(loop.nv()), nx(loop.nx()), xd(nx), tau_log(nv), held(nv), qd(nv), vd(nv), ad(nv) {
    if (s.x0.size() != nx) throw std::invalid_argument("x0 has the wrong size for this model and controller");
    integ = s.integrator == IntegratorKind::Rosenbrock4 ? make_rosenbrock4(loop, nx, s.rtol, s.atol) : make_radau5(loop, nx, s.rtol, s.atol);
    const Eigen::Index N = s.t_log.size();
    res.X.setConstant(N, nx, NAN);
    res.tau.setConstant(N, nv, NAN);
  }

  RunResult run() {
    x = spec.x0;
    log_first();
    if (spec.zoh_rate > 0) run_zoh();
    else run_continuous();
    res.t_last = t;
    res.x_last = x;
    res.steps = steps;
    res.rhs_evaluations = loop.nfev;
    res.jacobian_evaluations = loop.njev;
    return std::move(res);
  }

 private:
  void log_first() {
    res.X.row(0) = spec.x0.transpose();
    loop.torque(spec.t_log[0], spec.x0, tau_log);
    res.tau.row(0) = tau_log.transpose();
    res.n_logged = 1;
  }

  void log_until(double t_hi, bool hold) {
    const Eigen::Index N = spec.t_log.size();
    while (res.n_logged < N && spec.t_log[res.n_logged] <= t_hi + 1e-12) {
      const double tl = spec.t_log[res.n_logged];
      integ->dense(tl, xd);
      res.X.row(res.n_logged) = xd.transpose();
      if (hold) res.tau.row(res.n_logged) = held.transpose();
      else {
        loop.torque(tl, xd, tau_log);
        res.tau.row(res.n_logged) = tau_log.transpose();
      }
      ++res.n_logged;
    }
  }

  // One solver step more; every POLL_STEPS steps, the caller's poll (which may throw).
  void count_step() {
    if (++steps % POLL_STEPS == 0 && poll) poll();
  }

  void fail(Failure f, double tf, const Eigen::VectorXd& xf, int joint = -1, double value = 0) {
    res.failure = f;
    res.t_fail = tf;
    res.x_fail = xf;
    res.joint = joint;
    res.value = value;
  }

  // The divergence checks of the Python loop; true if the run must stop.
  bool check(double tc, const Eigen::VectorXd& xc) {
    if (!xc.allFinite()) { fail(Failure::NotFinite, tc, xc); return true; }
    Eigen::Index j;
    const double vmax = xc.segment(nv, nv).cwiseAbs().maxCoeff(&j);
    if (vmax > spec.max_velocity) { fail(Failure::Velocity, tc, xc, (int)j, xc[nv + j]); return true; }
    spec.trajectory.at(tc, qd, vd, ad);
    qd -= xc.head(nv);
    const double emax = qd.cwiseAbs().maxCoeff(&j);
    if (emax > spec.max_error) { fail(Failure::Error, tc, xc, (int)j, qd[j]); return true; }
    return false;
  }

  // Where the switching surface is crossed inside the last step [t_old, t_new].
  double locate(double t_old, double t_new, double g_old, double g_new) {
    if (g_new == 0) return t_new;
    auto surface = [&](double tt) {
      integ->dense(tt, xd);
      double g = 0;
      loop.switching_surface(tt, xd, g);
      return g;
    };
    std::uintmax_t it = 200;
    auto r = boost::math::tools::toms748_solve(surface, t_old, t_new, g_old, g_new,
                                               [](double a, double b) { return std::abs(b - a) < 1e-12; }, it);
    return 0.5 * (r.first + r.second);
  }

  void run_continuous() {
    t = 0.0;
    for (std::size_t w = 1; w < spec.windows.size() && res.failure == Failure::None; ++w) {
      const double w_end = spec.windows[w];
      while (res.failure == Failure::None && t < w_end - 1e-12) {
        double g_prev = 0, g = 0;
        bool has_prev = loop.settle(t, x, g_prev);
        integ->start(t, x, w_end);
        bool switched = false;
        while (true) {
          std::string why;
          const bool ok = integ->step(why);
          count_step();
          if (!ok) {
            fail(Failure::SolverStalled, integ->t, integ->y);
            res.solver_message = why;
            break;
          }
          const bool has = loop.switching_surface(integ->t, integ->y, g);
          if (has_prev && has && g >= 0) {
            // A junction was crossed inside this step: locate it, restart there in the next piece.
            const double tc = locate(integ->t_old, integ->t, g_prev, g);
            integ->dense(tc, xd);
            x = xd;
            t = tc;
            log_until(tc, false);
            loop.do_switch(tc);
            ++res.events;
            switched = true;
            break;
          }
          has_prev = has;
          g_prev = g;
          log_until(integ->t, false);
          if (check(integ->t, integ->y)) break;
          if (steps >= spec.max_steps) { fail(Failure::MaxSteps, integ->t, integ->y); break; }
          if (integ->t >= w_end) break;
        }
        if (!switched) { t = integ->t; x = integ->y; }
      }
    }
  }

  void run_zoh() {
    const double h = 1.0 / spec.zoh_rate;
    const double t_end = spec.windows.back();
    t = 0.0;
    while (t < t_end - 1e-12 && res.failure == Failure::None) {
      const double t_next = std::min(t + h, t_end);
      double g;
      loop.settle(t, x, g);
      loop.torque(t, x, held);
      loop.hold(&held);
      integ->start(t, x, t_next);
      while (true) {
        std::string why;
        const bool ok = integ->step(why);
        count_step();
        if (ok) log_until(integ->t, true);
        if (!ok) { fail(Failure::ZohFailed, integ->t, integ->y); break; }
        if (check(integ->t, integ->y)) break;
        if (steps >= spec.max_steps) { fail(Failure::MaxSteps, integ->t, integ->y); break; }
        if (integ->t >= t_next) break;
      }
      loop.hold(nullptr);
      t = integ->t;
      x = integ->y;
    }
  }

  const RunSpec& spec;
  const Poll& poll;
  ClosedLoop loop;
  Eigen::Index nv, nx;
  std::unique_ptr<Integrator> integ;
  Eigen::VectorXd xd, tau_log, held, qd, vd, ad, x;
  double t = 0;
  long steps = 0;
  RunResult res;
};

}  // namespace

RunResult simulate(const RunSpec& spec, const Poll& poll) { return Runner(spec, poll).run(); }

}  // namespace pdsc
