"""The four controllers of the study behind one interface.

- :class:`TimeDomainPD` (TDC-PD): tau = Kp e + Kd ed on every joint.
- :class:`PositionSynchronizationControl` (PSC, after D. Sun): model-free,
  time-domain, coupled over all joints, the only one using Ks.
- :class:`PositionDomainSynchronizationControl` (PDSC, Eqs. 11-13): master on a
  time-domain PD, slaves on a PD in the position domain on the coupled error.
- PDC-PD is PDSC with B = 0: :func:`position_domain_pd`.

Every controller maps a plant state (theta, theta_dot) and its own internal
state z (PSC's integral coupling; empty otherwise) at time t to joint torques,
and supplies the partial derivatives of that map so that the simulator can
hand an analytic Jacobian to a stiff solver.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pdsc.errors import GainError
from pdsc.util.validation import MAX_MAGNITUDE

__all__ = [
    "synchronization_matrix",
    "gain_values",
    "Gains",
    "GAIN_PRESETS",
    "gain_preset",
    "Controller",
    "TimeDomainPD",
    "PSC_COUPLINGS",
    "PositionSynchronizationControl",
    "MasterRateFloor",
    "PositionDomainSynchronizationControl",
    "position_domain_pd",
    "CONTROLLERS",
    "make_controller",
]


def synchronization_matrix(n: int) -> np.ndarray:
    """The n x n cyclic synchronization matrix T of Eq. (9).

    T[i, i] = 1, T[i, i+1] = -1, T[n-1, 0] = -1, so that eps_i = e_i - e_(i+1)
    and eps_n = e_n - e_1. For n = 1 there is nothing to synchronise and T = [[0]].
    """
    if n < 1:
        raise ValueError(f"synchronization matrix needs n >= 1, got {n}")
    if n == 1:
        return np.zeros((1, 1))
    return np.eye(n) - np.roll(np.eye(n), 1, axis=1)


def gain_values(name, value) -> np.ndarray:
    """The gain ``name`` as a 1-D float array: a number (every joint) or one number per joint.

    Raises :class:`~pdsc.errors.GainError` naming the gain for anything else (a
    string, a nested list, a number past :data:`pdsc.util.validation.MAX_MAGNITUDE`).
    """
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim != 1 or isinstance(value, (str, bytes, dict)):
        raise GainError(f"gain {name} must be a number or a list of one number per joint, got {value!r}")
    if np.isfinite(arr).all() and np.abs(arr).max(initial=0.0) > MAX_MAGNITUDE:
        raise GainError(f"gain {name} = {value!r} is past {MAX_MAGNITUDE:g} (its square must stay finite)")
    return arr


@dataclass(frozen=True)
class Gains:
    """Diagonal gains per joint (index 0 = the master for the position-domain laws).

    The position-domain controllers use entry ``master`` of Kp, Kd for the master's
    PD and the others for the slaves' Kps, Kds, B; PSC uses every entry of
    Kp, Kd, Ks and B (Sec. 5.1.4).
    """

    Kp: tuple
    Kd: tuple
    Ks: tuple
    B: tuple

    def __post_init__(self):
        n = len(gain_values("Kp", self.Kp))
        for name in ("Kp", "Kd", "Ks", "B"):
            v = gain_values(name, getattr(self, name))
            object.__setattr__(self, name, tuple(float(x) for x in v))
            if len(getattr(self, name)) != n:
                raise GainError(f"gain {name} has {len(getattr(self, name))} entries; Kp has {n}")
            # PD gains must be positive; Ks and B may be 0 (no coupling: PDC-PD is PDSC with B = 0).
            positive = name in ("Kp", "Kd")
            bad = [i for i, x in enumerate(getattr(self, name))
                   if not (np.isfinite(x) and (x > 0 if positive else x >= 0))]
            if bad:
                raise GainError(f"gain {name}[{bad[0] + 1}] = {getattr(self, name)[bad[0]]} must be "
                                f"{'> 0' if positive else '>= 0'} and finite")

    @property
    def n(self) -> int:
        return len(self.Kp)

    def with_B(self, value) -> "Gains":
        """A copy with B replaced (a scalar broadcast to every joint)."""
        return replace(self, B=tuple(np.broadcast_to(np.asarray(value, dtype=float), (self.n,))))

    def check_size(self, nv: int):
        if self.n != nv:
            raise GainError(f"gains are given for {self.n} joints, the robot has {nv}")

    def to_dict(self) -> dict:
        return {"Kp": list(self.Kp), "Kd": list(self.Kd), "Ks": list(self.Ks), "B": list(self.B)}


#: The paper's gains (Sec. 5.1.4), by contour type.
GAIN_PRESETS = {
    "linear": Gains(Kp=(9090, 8300, 6720), Kd=(9870, 7900, 7475), Ks=(9.6, 4.9, 1.2), B=(6.5, 6.7, 8.5)),
    "nonlinear": Gains(Kp=(6895, 7500, 7530), Kd=(4850, 7350, 8580), Ks=(580, 765, 690), B=(13.1, 13.4, 12.9)),
}


def gain_preset(name: str) -> Gains:
    """The paper's gains for ``"linear"`` or ``"nonlinear"`` contours."""
    if name not in GAIN_PRESETS:
        raise GainError(f"unknown gain preset {name!r}; choose one of {', '.join(GAIN_PRESETS)}")
    return GAIN_PRESETS[name]


class Controller:
    """Interface of the study's controllers, and the public base class of a user's own.

    A subclass defines :meth:`torque`; :meth:`partials` is optional (without it the
    stiff solver's Jacobian takes the torque's partial derivatives by central
    differences, and a run's ``stats["controller_jacobian"]`` says so). A controller
    written in Python runs on the Python engine (:func:`pdsc.sim.engine.simulate`).

    Attributes
    ----------
    name : str
    n_internal : int
        Size of the controller's own state z.
    sync_over : {"all", "slaves"}
        Which joints its synchronization errors are taken over.
    """

    name = "controller"
    n_internal = 0
    sync_over = "all"

    def torque(self, t, theta, theta_dot, z):
        """Joint torques (nv,)."""
        raise NotImplementedError

    @property
    def analytic_partials(self) -> bool:
        """Whether the class gives its own :meth:`partials` (else they are central differences)."""
        return type(self).partials is not Controller.partials

    def partials(self, t, theta, theta_dot, z):
        """(dtau/dtheta, dtau/dtheta_dot, dtau/dz), shapes (nv, nv), (nv, nv), (nv, n_internal).

        By default central differences of :meth:`torque`, with the step
        ``1e-7 (1 + |x_i|)`` for each state entry x_i.
        """
        theta, theta_dot, z = (np.asarray(a, dtype=float) for a in (theta, theta_dot, z))
        out = []
        for k, x in enumerate((theta, theta_dot, z)):
            cols = []
            for i in range(x.size):
                h = 1e-7 * (1.0 + abs(x[i]))
                args = [theta, theta_dot, z]
                plus, minus = x.copy(), x.copy()
                plus[i] += h
                minus[i] -= h
                args[k] = plus
                tau_p = np.asarray(self.torque(t, *args), dtype=float)
                args[k] = minus
                tau_m = np.asarray(self.torque(t, *args), dtype=float)
                cols.append((tau_p - tau_m) / (2 * h))
            out.append(np.stack(cols, axis=1) if cols else np.zeros((theta.size, 0)))
        return tuple(out)

    def internal_rate(self, t, theta, theta_dot, z):
        """dz/dt and its partials (dz/dtheta, dz/dtheta_dot, dz/dz); empty by default."""
        nv = len(theta)
        e = np.zeros((0,))
        return e, np.zeros((0, nv)), np.zeros((0, nv)), np.zeros((0, 0))

    def describe(self) -> dict:
        """The readings and gains this controller uses, for metadata (by default its name and class)."""
        kind = type(self)
        return {"controller": self.name, "class": f"{kind.__module__}.{kind.__qualname__}",
                "partials": "analytic" if self.analytic_partials else "central differences"}

    # A controller may have a discrete mode that switches when the state crosses a
    # surface (PDSC's pieces of a merged segment). The simulator locates the crossing
    # and restarts the solver there instead of stepping across the discontinuity.
    def reset(self):
        """Return to the initial discrete mode (called at the start of every run)."""

    def start(self, t):
        """A solver run starts at ``t``: fix the modes the schedule decides, for the whole run."""

    def switching_surface(self, t, theta):
        """g(t, theta), whose crossing from g < 0 to g >= 0 calls :meth:`switch`; None if there is none."""
        return None

    def switch(self, t):
        """Advance the discrete mode after a crossing located at time ``t``."""


class TimeDomainPD(Controller):
    """TDC-PD: tau = Kp e + Kd ed with e = q_d(t) - q(t), every joint."""

    name = "TDC-PD"

    def __init__(self, gains: Gains, trajectory):
        gains.check_size(trajectory.robot.nv)
        self.gains = gains
        self.trajectory = trajectory
        self.Kp = np.asarray(gains.Kp)
        self.Kd = np.asarray(gains.Kd)

    def torque(self, t, theta, theta_dot, z):
        qd, vd, _ = self.trajectory.at(t)
        return self.Kp * (qd - theta) + self.Kd * (vd - theta_dot)

    def partials(self, t, theta, theta_dot, z):
        return -np.diag(self.Kp), -np.diag(self.Kd), np.zeros((len(theta), 0))

    def describe(self):
        return {"controller": self.name, "law": "tau = Kp e + Kd ed", "gains": self.gains.to_dict()}


PSC_COUPLINGS = ("proportional", "integral")


class PositionSynchronizationControl(Controller):
    """PSC, the time-domain position synchronization controller (after Sun et al. 2007).

    **Reading** (``docs/readings.md#psc-coupling``: the paper cites the law without
    printing it), selected by ``coupling``:

    - ``"proportional"`` (default)::

          eps = T e,  e* = e + B eps,  ed* = ed + B epsd,  tau = Kp e* + Kd ed* + Ks eps

    - ``"integral"`` (Sun's integral coupling)::

          e* = e + B z,  z = integral_0^t T^T eps dt,  ed* = de*/dt = ed + B T^T eps,
          tau = Kp e* + Kd ed* + Ks eps

    with T the cyclic matrix over **all** joints, master included.
    """

    name = "PSC"

    def __init__(self, gains: Gains, trajectory, coupling="proportional"):
        nv = trajectory.robot.nv
        gains.check_size(nv)
        if coupling not in PSC_COUPLINGS:
            raise GainError(f"unknown PSC coupling {coupling!r}; choose one of {', '.join(PSC_COUPLINGS)}")
        self.gains = gains
        self.trajectory = trajectory
        self.coupling = coupling
        self.n_internal = nv if coupling == "integral" else 0
        self.T = synchronization_matrix(nv)
        Kp, Kd, Ks, B = (np.diag(getattr(gains, k)) for k in ("Kp", "Kd", "Ks", "B"))
        self.Kp, self.Kd, self.Ks, self.B = Kp, Kd, Ks, B
        if coupling == "proportional":
            # tau = (Kp (I + B T) + Ks T) e + Kd (I + B T) ed: linear in e and ed.
            self.Ge = Kp @ (np.eye(nv) + B @ self.T) + Ks @ self.T
            self.Ged = Kd @ (np.eye(nv) + B @ self.T)
        else:
            self.Ge = Kp + Ks @ self.T + Kd @ B @ self.T.T @ self.T
            self.Ged = Kd
            self.Gz = Kp @ B

    def torque(self, t, theta, theta_dot, z):
        qd, vd, _ = self.trajectory.at(t)
        tau = self.Ge @ (qd - theta) + self.Ged @ (vd - theta_dot)
        if self.coupling == "integral":
            tau = tau + self.Gz @ z
        return tau

    def partials(self, t, theta, theta_dot, z):
        dz = self.Gz if self.coupling == "integral" else np.zeros((len(theta), 0))
        return -self.Ge, -self.Ged, dz

    def internal_rate(self, t, theta, theta_dot, z):
        if self.coupling != "integral":
            return super().internal_rate(t, theta, theta_dot, z)
        qd, _, _ = self.trajectory.at(t)
        TT = self.T.T @ self.T
        nv = len(theta)
        return TT @ (qd - theta), -TT, np.zeros((nv, nv)), np.zeros((nv, nv))

    def describe(self):
        law = {"proportional": "tau = Kp (e + B T e) + Kd (ed + B T ed) + Ks T e",
               "integral": "tau = Kp (e + B int T^T T e dt) + Kd (ed + B T^T T e) + Ks T e"}[self.coupling]
        return {"controller": self.name, "coupling": self.coupling, "law": law, "gains": self.gains.to_dict()}


@dataclass(frozen=True)
class MasterRateFloor:
    """How the relative derivative is regularised where the master stops.

    **Reading** (``docs/readings.md#master-rate-floor``,
    ``docs/readings.md#relative-derivative-sign``). Relative derivatives are divided by the
    master's rate of *progress* along the current segment,

        w = max(sigma * qd_m, v_min),

    sigma = +-1 the segment's direction, v_min > 0 a floor (rad/s). Where the
    master progresses faster than ``v_min`` this is the paper's law for an
    increasing master (sigma = +1), and for a decreasing one the paper's e_s'
    times sigma: dividing by the signed qd_m would turn the slave damping
    negative whenever the master moves in its negative direction (or backwards
    under gravity at a start), and the loop diverges within a millisecond.
    ``form="smooth"`` uses ``hypot(max(sigma qd_m, 0), v_min)`` instead (C1,
    exact only asymptotically). During the lookup's hand-over at a reversal
    (``reversal_blend`` of :class:`pdsc.motion.reference.PositionDomainReference`) sigma
    passes from one direction to the other, and w = v_min about its middle.
    """

    v_min: float = 0.05
    form: str = "max"

    def __post_init__(self):
        if not (np.isfinite(self.v_min) and self.v_min > 0):
            raise GainError(f"the master-rate floor v_min = {self.v_min} must be > 0 and finite (rad/s)")
        if self.form not in ("max", "smooth"):
            raise GainError(f"unknown floor form {self.form!r}; choose 'max' or 'smooth'")

    def rate(self, sigma, qd_m):
        """The divisor w (> 0) and dw/dqd_m."""
        v = sigma * qd_m
        if self.form == "max":
            return (v, float(sigma)) if v > self.v_min else (self.v_min, 0.0)
        vp = max(v, 0.0)
        h = float(np.hypot(vp, self.v_min))
        return h, sigma * vp / h


class PositionDomainSynchronizationControl(Controller):
    """PDSC, Eqs. (11)-(13).

    Master: ``tau_m = Kp_m e_m(t) + Kd_m ed_m(t)``, time-domain PD.
    Slaves, at the measured master angle q_m::

        e_s  = q_sd(q_m) - q_s,     e_s' = (q_sd'(q_m) qd_m - qd_s) / w(sigma, qd_m)
        tau_s = Kps (I + B T) e_s + Kds (I + B T) e_s'                     (12)

    with T the cyclic matrix over the slaves and w the regularised master rate
    (:class:`MasterRateFloor`). Where the master progresses faster than the floor,
    w = sigma qd_m and e_s' = sigma (q_sd' - qd_s / qd_m): for an increasing master
    exactly Eq. (13),
    ``tau_s = Kps e*_s + Kds ed*_s / qd_m``. The whole quotient ed_s / qd_m is
    regularised, not only qd_s / qd_m: the latter would leave a torque kick of
    order Kds q_sd' wherever the master stands still (``docs/readings.md#master-rate-floor``).
    """

    name = "PDSC"
    sync_over = "slaves"

    def __init__(self, gains: Gains, trajectory, reference, floor: MasterRateFloor = MasterRateFloor(), name=None):
        robot = trajectory.robot
        gains.check_size(robot.nv)
        self.gains = gains
        self.trajectory = trajectory
        self.reference = reference
        self.floor = floor
        self.name = name or self.name
        m, s = robot.master, robot.slaves
        self.m, self.s = m, s
        ns = len(s)
        self.T = synchronization_matrix(ns)
        IBT = np.eye(ns) + np.diag(np.asarray(gains.B)[s]) @ self.T
        self.Kps_bar = np.diag(np.asarray(gains.Kp)[s]) @ IBT
        self.Kds_bar = np.diag(np.asarray(gains.Kd)[s]) @ IBT
        self.Kp_m = gains.Kp[m]
        self.Kd_m = gains.Kd[m]
        self.reset()

    def reset(self):
        # Active piece of each master segment (see pdsc.motion.reference): segments are met in
        # time order, and each starts on its first piece. The active segment is the
        # schedule's at t until a solver run fixes it (start).
        self.pieces = [0] * len(self.reference.segments)
        self.segment = None

    def start(self, t):
        # The segment scheduled at the run's start, held to the run's end: a run ends at a
        # segment's end, which is still that segment's (pdsc.motion.reference).
        self.segment = self.reference.segment_at(t)

    def _segment(self, t):
        return self.reference.segment_at(t) if self.segment is None else self.segment

    def switching_surface(self, t, theta):
        k = self._segment(t)
        x_j, sigma = self.reference.junction(t, self.pieces[k], k)
        return None if x_j is None else sigma * (theta[self.m] - x_j)

    def switch(self, t):
        self.pieces[self._segment(t)] += 1

    def slave_errors(self, t, theta, theta_dot):
        """Position-domain slave errors (e_s, e_s') and the lookup, at one state.

        During a hand-over between segments (:meth:`PositionDomainReference.evaluate`)
        the reference depends on t too, and e_s' is the relative derivative of the
        desired motion along the run, ``(r' qd_m + r_t - qd_s) / w``.
        """
        sigma, q_sd, dq_sd, ddq_sd, r_t, r_tq = self.reference.evaluate(t, theta[self.m], self.pieces,
                                                                         self._segment(t))
        w, dw = self.floor.rate(sigma, theta_dot[self.m])
        qd_s = theta_dot[self.s]
        qd_m = theta_dot[self.m]
        ed_s = dq_sd * qd_m + r_t - qd_s
        return q_sd - theta[self.s], ed_s / w, (dq_sd, ddq_sd, r_tq, w, dw, qd_m, ed_s)

    def torque(self, t, theta, theta_dot, z):
        q_md, v_md, _ = self.trajectory.at(t)
        tau = np.empty(len(theta))
        tau[self.m] = self.Kp_m * (q_md[self.m] - theta[self.m]) + self.Kd_m * (v_md[self.m] - theta_dot[self.m])
        e_s, de_s, _ = self.slave_errors(t, theta, theta_dot)
        tau[self.s] = self.Kps_bar @ e_s + self.Kds_bar @ de_s
        return tau

    def partials(self, t, theta, theta_dot, z):
        nv = len(theta)
        m, s = self.m, self.s
        _, _, (dq_sd, ddq_sd, r_tq, w, dw, qd_m, ed_s) = self.slave_errors(t, theta, theta_dot)
        A = np.zeros((nv, nv))
        D = np.zeros((nv, nv))
        A[m, m] = -self.Kp_m
        D[m, m] = -self.Kd_m
        A[np.ix_(s, s)] = -self.Kps_bar
        A[s, m] = self.Kps_bar @ dq_sd + self.Kds_bar @ (ddq_sd * qd_m + r_tq) / w
        D[np.ix_(s, s)] = -self.Kds_bar / w
        D[s, m] = self.Kds_bar @ (dq_sd / w - ed_s * dw / w**2)
        return A, D, np.zeros((nv, 0))

    def describe(self):
        return {"controller": self.name, "law": "tau_s = Kps (I + B T) e_s + Kds (I + B T) e_s' (Eq. 12); "
                "master: time-domain PD", "master_rate_floor": {"v_min": self.floor.v_min, "form": self.floor.form},
                "lookup_margin": self.reference.margin,
                "reversal_blend": self.reference.reversal_blend, "gains": self.gains.to_dict()}


def position_domain_pd(gains: Gains, trajectory, reference, floor: MasterRateFloor = MasterRateFloor()):
    """PDC-PD: PDSC without synchronization coupling (B = 0)."""
    return PositionDomainSynchronizationControl(gains.with_B(0.0), trajectory, reference, floor, name="PDC-PD")


CONTROLLERS = ("TDC-PD", "PSC", "PDC-PD", "PDSC")


def make_controller(name, gains, trajectory, reference=None, floor=MasterRateFloor(), psc_coupling="proportional"):
    """Build one of :data:`CONTROLLERS` by name."""
    if name == "TDC-PD":
        return TimeDomainPD(gains, trajectory)
    if name == "PSC":
        return PositionSynchronizationControl(gains, trajectory, psc_coupling)
    if name == "PDC-PD":
        return position_domain_pd(gains, trajectory, reference, floor)
    if name == "PDSC":
        return PositionDomainSynchronizationControl(gains, trajectory, reference, floor)
    raise GainError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
