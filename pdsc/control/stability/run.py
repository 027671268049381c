"""The Lyapunov analysis along a simulated PDSC run, and the theorem on the study's objects
(:mod:`pdsc.control.stability`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pdsc.model.dynamics import stacked_accelerations, stacked_terms, to_relative
from pdsc.errors import PdscError
from pdsc.control.stability._common import _check_reading, _finite_or_none, _json_list, _json_text, _readonly
from pdsc.control.stability.conditions import StabilityReport, theorem_margins
from pdsc.control.stability.gains import TheoremGains
from pdsc.control.stability.lyapunov import (disturbance_from_errors, disturbance_from_model, lyapunov, lyapunov_derivative,
                       lyapunov_derivative_bound, ultimate_bounds)
from pdsc.control.stability.samples import TheoremSamples

__all__ = ["RHO_SOURCES", "RunStability", "analyse_run", "conditions_along", "analyse_simulation"]


# ------------------------------------------------------------------ along a run
RHO_SOURCES = ("model", "errors")


@dataclass(frozen=True)
class RunStability:
    """The Lyapunov analysis along a simulated PDSC run.

    Samples where ``|qd_m| < qd_m_min`` (the position domain is singular) are NaN.

    Attributes
    ----------
    t, q_m, qd_m, qdd_m : (N,) arrays
        Actual master motion.
    e_s, de_s, dde_s : (N, n) arrays
        Tracking error (8) and its first and second relative derivatives.
    rho : (N, n) array
        Lumped disturbance, from ``rho_from``.
    V : (N,) array
        Eq. (28).
    dV_dqm : (N,) array
        The identity (34) with this rho.
    dV_dqm_numeric : (N,) array
        ``(dV/dt) / qd_m`` by central differences of V in time.
    dV_dqm_bound : (N,) array
        Right-hand side of the bound (34) with the margins of ``report``.
    bound_e, bound_de : (N,) arrays
        Eq. (39) with the pointwise margins and ||rho(t)|| (a diagnostic).
    bound_e_uniform, bound_de_uniform : float
        Eq. (39) with the infimum of the margins and the supremum of ||rho|| over
        the evaluated samples: the theorem's ultimate bounds.
    report : StabilityReport
        The conditions at the actual states.
    rho_from : str
    qd_m_min : float
    """

    t: np.ndarray
    q_m: np.ndarray
    qd_m: np.ndarray
    qdd_m: np.ndarray
    e_s: np.ndarray
    de_s: np.ndarray
    dde_s: np.ndarray
    rho: np.ndarray
    V: np.ndarray
    dV_dqm: np.ndarray
    dV_dqm_numeric: np.ndarray
    dV_dqm_bound: np.ndarray
    bound_e: np.ndarray
    bound_de: np.ndarray
    bound_e_uniform: float
    bound_de_uniform: float
    report: StabilityReport = field(repr=False)
    rho_from: str = "model"
    qd_m_min: float = 1e-3

    @property
    def e_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e_s, axis=1)

    @property
    def de_norm(self) -> np.ndarray:
        return np.linalg.norm(self.de_s, axis=1)

    @property
    def rho_norm(self) -> np.ndarray:
        return np.linalg.norm(self.rho, axis=1)

    @property
    def evaluated(self) -> np.ndarray:
        """Mask of the samples where |qd_m| >= qd_m_min."""
        return np.abs(self.qd_m) >= self.qd_m_min

    @property
    def within_bounds(self) -> dict:
        """Whether the measured ||e_s||, ||e_s'|| stay within the uniform bounds (evaluated samples)."""
        m = self.evaluated
        return {"e_s": bool(np.all(self.e_norm[m] <= self.bound_e_uniform)),
                "de_s": bool(np.all(self.de_norm[m] <= self.bound_de_uniform))}

    def to_frame(self):
        """A pandas DataFrame, one row per sample."""
        import pandas as pd

        cols = {"t": self.t, "q_m": self.q_m, "qd_m": self.qd_m, "qdd_m": self.qdd_m,
                "e_norm": self.e_norm, "de_norm": self.de_norm, "rho_norm": self.rho_norm,
                "bound_e": self.bound_e, "bound_de": self.bound_de, "V": self.V, "dV_dqm": self.dV_dqm,
                "dV_dqm_numeric": self.dV_dqm_numeric, "dV_dqm_bound": self.dV_dqm_bound,
                "rho_e": self.report.rho_e, "rho_de": self.report.rho_de}
        for i in range(self.e_s.shape[1]):
            cols[f"e_s{i}"] = self.e_s[:, i]
            cols[f"de_s{i}"] = self.de_s[:, i]
            cols[f"rho{i}"] = self.rho[:, i]
        return pd.DataFrame(cols)

    def to_dict(self, arrays=True) -> dict:
        m = self.evaluated
        out = {
            "rho_from": self.rho_from,
            "qd_m_min": self.qd_m_min,
            "samples_evaluated": int(m.sum()),
            "samples_total": int(m.size),
            "bound_e_uniform": _finite_or_none(self.bound_e_uniform),
            "bound_de_uniform": _finite_or_none(self.bound_de_uniform),
            "max_e_norm": float(np.nanmax(self.e_norm[m])) if m.any() else None,
            "max_de_norm": float(np.nanmax(self.de_norm[m])) if m.any() else None,
            "max_rho_norm": float(np.nanmax(self.rho_norm[m])) if m.any() else None,
            "within_bounds": self.within_bounds,
            "conditions": self.report.to_dict(arrays=False),
        }
        if arrays:
            out["samples"] = {k: _json_list(v) for k, v in self.to_frame().items()}
        return out

    def to_json(self, path=None, arrays=True) -> str:
        """JSON text of :meth:`to_dict`; written to ``path`` if given."""
        return _json_text(self.to_dict(arrays), path)

    def plot(self, title=None, fig=None):
        """Measured errors beside the bounds (39), V, dV/dq_m and ||rho|| over time.

        ``fig``: an empty figure of :func:`pdsc.plotting.stability_axes` to draw into (default: a new one).
        """
        from pdsc.plotting import stability_axes
        fig = fig if fig is not None else stability_axes()
        axes = fig.axes
        for ax, norm, pw, uni, name in ((axes[0], self.e_norm, self.bound_e, self.bound_e_uniform, "||e_s|| [rad]"),
                                        (axes[1], self.de_norm, self.bound_de, self.bound_de_uniform,
                                         "||e_s'|| [-]")):
            ax.semilogy(self.t, norm, label="measured")
            ax.semilogy(self.t, pw, lw=0.8, label="Eq. (39), pointwise")
            if np.isfinite(uni):
                ax.axhline(uni, color="tab:red", lw=0.8, label="Eq. (39), uniform")
            ax.set_ylabel(name)
            ax.legend(fontsize=7)
        axes[2].plot(self.t, self.V)
        axes[2].set_ylabel("V, Eq. (28)")
        axes[3].plot(self.t, self.dV_dqm, label="dV/dq_m, Eq. (34) identity")
        axes[3].plot(self.t, self.dV_dqm_numeric, "--", lw=0.8, label="(dV/dt)/qd_m, numeric")
        axes[3].plot(self.t, self.dV_dqm_bound, lw=0.8, label="bound (34)")
        axes[3].set_ylabel("dV/dq_m")
        axes[3].legend(fontsize=7)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(title or f"Lyapunov analysis along the run (rho from {self.rho_from})", fontsize=10)
        return fig

    def summary_text(self) -> str:
        d = self.to_dict(arrays=False)

        def f(v):
            return "inf" if v is None else f"{v:.4g}"

        lines = [self.report.summary_text(),
                 f"rho from {self.rho_from}; {d['samples_evaluated']} of {d['samples_total']} samples evaluated "
                 f"(|qd_m| >= {self.qd_m_min:g} rad/s)",
                 f"max ||rho|| = {f(d['max_rho_norm'])} N m",
                 f"||e_s||:  measured max {f(d['max_e_norm'])} rad, Eq. (39) uniform bound {f(d['bound_e_uniform'])}",
                 f"||e_s'||: measured max {f(d['max_de_norm'])}, Eq. (39) uniform bound {f(d['bound_de_uniform'])}"]
        return "\n".join(lines)


def analyse_run(robot, t, theta, theta_dot, theta_ddot, q_sd, dq_sd, ddq_sd, Kps, Kds, B, K, *,
                friction_s=None, rho_from="model", reading="derived", qd_m_min=1e-3) -> RunStability:
    """V, dV/dq_m, rho and the bounds of Eq. (39) along a logged PDSC run.

    Parameters
    ----------
    robot : pdsc.model.robot.Robot
    t : (N,) array
    theta, theta_dot, theta_ddot : (N, nv) arrays
        Actual joint angles, velocities and accelerations. ``theta_ddot`` may be
        None: it is then taken by central differences of ``theta_dot`` in time
        (less accurate than the accelerations of the plant's right-hand side).
    q_sd, dq_sd, ddq_sd : (N, n) arrays
        Desired slave angles and their first and second relative derivatives,
        evaluated at the measured master angle (what the controller looks up).
    Kps, Kds, B, K :
        As in :func:`check_stability`.
    friction_s : (N, n) array or 0
        Slave friction torques F_s at the actual velocities; required for
        ``rho_from="model"`` (pass 0 for a frictionless plant).
    rho_from : {"model", "errors"}
        ``"model"``: rho by its definition (27) (independent of the control law);
        ``"errors"``: the left-hand side of (26) from e_s, e_s', e_s'' (equal to it
        only where the applied law is exactly (12)). **Reading**: the run is
        analysed with the true relative derivatives ``qd_s / qd_m``, not the
        regularised ones of the controller.
    reading : {"derived", "printed"}
        Form of conditions 2, 4, 5 and hence of the margins in Eq. (39).
    qd_m_min : float
        Samples with ``|qd_m| < qd_m_min`` (rad/s) are excluded (NaN): there the
        relative derivatives are singular.

    Returns
    -------
    RunStability
    """
    if rho_from not in RHO_SOURCES:
        raise PdscError(f"unknown rho_from {rho_from!r}; choose one of {', '.join(RHO_SOURCES)}")
    if rho_from == "model" and friction_s is None:
        raise PdscError("rho_from='model' needs the slaves' friction torques friction_s "
                        "(pass 0 for a frictionless plant)")
    _check_reading(reading)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    N, nv, n = t.shape[0], robot.nv, robot.n_slaves
    theta = np.asarray(theta, dtype=float)
    theta_dot = np.asarray(theta_dot, dtype=float)
    if theta_ddot is None:
        theta_ddot = np.gradient(theta_dot, t, axis=0)
    theta_ddot = np.asarray(theta_ddot, dtype=float)
    for name, arr in (("theta", theta), ("theta_dot", theta_dot), ("theta_ddot", theta_ddot)):
        if arr.shape != (N, nv):
            raise PdscError(f"{name}: expected shape ({N}, {nv}) (samples x joints of {robot.name}), got {arr.shape}")
    desired = []
    for name, arr in (("q_sd", q_sd), ("dq_sd", dq_sd), ("ddq_sd", ddq_sd)):
        arr = np.asarray(arr, dtype=float)
        if arr.shape != (N, n):
            raise PdscError(f"{name}: expected shape ({N}, {n}) (samples x slaves), got {arr.shape}")
        desired.append(arr)
    q_sd, dq_sd, ddq_sd = desired
    gains = TheoremGains.from_values(Kps, Kds, B, K, n)
    m, s = robot.master, robot.slaves
    qd_m, qdd_m = theta_dot[:, m], theta_ddot[:, m]
    ok = np.abs(qd_m) >= qd_m_min

    M_ss = np.full((N, n, n), np.nan)
    C_ss = np.full((N, n, n), np.nan)
    M_sm = np.full((N, n), np.nan)
    C_sm = np.full((N, n), np.nan)
    G_s = np.full((N, n), np.nan)
    M, C, G = stacked_terms(robot, theta[ok], theta_dot[ok], gravity_too=True)
    ss = np.ix_(s, s)
    M_ss[ok], C_ss[ok] = M[:, ss[0], ss[1]], C[:, ss[0], ss[1]]
    M_sm[ok], C_sm[ok], G_s[ok] = M[:, s, m], C[:, s, m], G[:, s]

    nan = np.where(ok, 1.0, np.nan)[:, None]
    safe_qd = np.where(ok, qd_m, 1.0)
    dq_s, ddq_s = to_relative(safe_qd[:, None], qdd_m[:, None], theta_dot[:, s], theta_ddot[:, s])
    e = (q_sd - theta[:, s]) * nan
    de = (dq_sd - dq_s) * nan
    dde = (ddq_sd - ddq_s) * nan
    if rho_from == "model":
        F_s = np.broadcast_to(np.asarray(friction_s, dtype=float), (N, n))
        rho = disturbance_from_model(qd_m, qdd_m, M_ss, C_ss, M_sm, C_sm, G_s, F_s, dq_sd, ddq_sd)
    else:
        rho = disturbance_from_errors(e, de, dde, qd_m, qdd_m, M_ss, C_ss, gains)

    report = theorem_margins(t, qd_m, qdd_m, M_ss, C_ss, gains, reading)
    V = lyapunov(e, de, qd_m, M_ss, gains)
    dV = lyapunov_derivative(e, de, rho, qd_m, qdd_m, M_ss, C_ss, gains)
    dV_numeric = np.gradient(V, t) / safe_qd * nan[:, 0]
    e_norm, de_norm, rho_norm = (np.linalg.norm(x, axis=1) for x in (e, de, rho))
    bound = lyapunov_derivative_bound(e_norm, de_norm, rho_norm, report.rho_e, report.rho_de)
    bound_e, bound_de = ultimate_bounds(report.rho_e, report.rho_de, rho_norm)
    if ok.any():
        bu_e, bu_de = ultimate_bounds(np.nanmin(report.rho_e), np.nanmin(report.rho_de), np.nanmax(rho_norm))
    else:
        bu_e = bu_de = np.inf
    bound_e = np.where(ok, bound_e, np.nan)
    bound_de = np.where(ok, bound_de, np.nan)
    return RunStability(_readonly(t), _readonly(theta[:, m]), _readonly(qd_m), _readonly(qdd_m), _readonly(e),
                        _readonly(de), _readonly(dde), _readonly(rho), _readonly(V), _readonly(dV),
                        _readonly(dV_numeric), _readonly(bound), _readonly(bound_e), _readonly(bound_de),
                        float(bu_e), float(bu_de), report, rho_from, float(qd_m_min))


# ------------------------------------------------------------------ on the study's objects
def conditions_along(trajectory, gains, K="auto", reading="derived", rate=1000.0):
    """The theorem's conditions along a :class:`~pdsc.motion.trajectory.JointTrajectory`.

    Parameters
    ----------
    trajectory : JointTrajectory
        The desired motion, sampled at ``rate`` Hz.
    gains : pdsc.control.laws.Gains
        Full-arm gains; the slave entries give Kps, Kds, B.
    K : float or "auto"
        K = K I, or the K = k I that :func:`suggest_K` picks.

    Returns
    -------
    report : StabilityReport
    k : float
    suggestion : KSuggestion or None
    """
    robot = trajectory.robot
    gains.check_size(robot.nv)
    s = robot.slaves
    t = np.arange(0.0, trajectory.duration + 0.5 / rate, 1.0 / rate)
    t[-1] = min(t[-1], trajectory.duration)
    theta, theta_dot, theta_ddot = trajectory.sample(t)
    samples = TheoremSamples.from_robot(robot, t, theta, theta_dot, theta_ddot[:, robot.master])
    theorem_gains = TheoremGains.from_values(np.take(gains.Kp, s), np.take(gains.Kd, s), np.take(gains.B, s), 1.0,
                                             robot.n_slaves)
    if K == "auto":
        suggestion = samples.suggest_K(theorem_gains, reading)
        return suggestion.report, suggestion.k, suggestion
    return samples.check(theorem_gains.with_K(K), reading), float(K), None


def analyse_simulation(sim, trajectory, reference, gains, friction, K, reading="derived", qd_m_min=0.1):
    """:func:`analyse_run` on a logged :class:`~pdsc.sim.engine.SimulationResult` of PDSC.

    Accelerations are the plant's own (ABA at the logged torques and friction),
    the desired slave values are looked up at the measured master angle, and
    samples with ``|qd_m| < qd_m_min`` (rad/s) are excluded: near the master's
    stops the position domain is singular and the applied law is the regularised
    one, not Eq. (12) (see :class:`pdsc.control.laws.MasterRateFloor`).
    """
    robot = trajectory.robot
    s = robot.slaves
    F = friction.torque(sim.theta_dot)
    theta_ddot = stacked_accelerations(robot, sim.theta, sim.theta_dot, sim.tau - F)
    q_sd, dq_sd, ddq_sd, _ = reference.sample(sim.t, sim.theta[:, robot.master])
    return analyse_run(robot, sim.t, sim.theta, sim.theta_dot, theta_ddot, q_sd, dq_sd, ddq_sd,
                       np.take(gains.Kp, s), np.take(gains.Kd, s), np.take(gains.B, s), K,
                       friction_s=F[:, s], reading=reading, qd_m_min=qd_m_min)
