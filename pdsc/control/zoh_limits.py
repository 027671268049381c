"""Where PD gains are stable when the controller is sampled behind a zero-order hold.

A joint of effective inertia m under a PD law sampled every h seconds and held
(``SolverOptions.zoh_rate``: the torque is computed from the measured angle and
velocity at each sample and held until the next) is the double integrator
m q'' = -Kp q - Kd q' in discrete time. With a = Kp h**2 / m and b = Kd h / m
its characteristic polynomial is z**2 - (2 - b - a/2) z + (1 - b + a/2), and
Jury's test gives: stable if and only if a > 0, b < 2 and b > a/2, so

    Kd < 2 m / h,    Kp < 2 Kd / h < 4 m / h**2.

At 1 kHz that caps the paper's arm's joint-3 derivative gain near 74 N m s/rad,
about 1 % of the paper's 7475: the paper's gains diverge there within
milliseconds, and a search box around them (:class:`pdsc.experiments.tune.space.SearchSpace`
in continuous time) holds the stable gains only in a thin band at its bottom.
:class:`ZohLimits` gives the caps per joint of the arm along the desired motion;
the gain search, at a sample rate, searches each gain as a fraction of its cap.

**Reading** (``docs/readings.md#zoh-caps``; the caps of the full arm; these are bounds for one joint at a time,
not a proof of stability of the coupled arm):

- m_j is the *effective* inertia 1 / (M^-1)_jj, the joint's acceleration per unit of
  its own torque with the other joints free, at its minimum over the desired motions
  (the smallest inertia needs the smallest gains);
- where (I + B T) multiplies the gains (PSC: every joint; PDSC: the slaves; Eq. 12)
  a joint's gains reach it times up to 1 + 2 b_j, the sum of the absolute values of
  its row of I + B T (each row of T holds a 1 and a -1), so its caps are divided by
  1 + 2 b_j; for PSC's integral coupling form this is conservative;
- the position-domain laws (PDC-PD, PDSC) divide the slaves' derivative error by the
  master's rate of progress with the floor v_min (Eq. 13), so at a master stop a slave's
  effective derivative gain is Kds / v_min; its Kd cap is multiplied by v_min.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pdsc.model.dynamics import mass_matrix
from pdsc.errors import PdscError

__all__ = ["COUPLED", "RATE_DIVIDED", "effective_inertias", "ZohLimits"]

#: Controllers whose gains (I + B T) multiplies, by joint set ("all" or "slaves").
COUPLED = {"PSC": "all", "PDSC": "slaves"}
#: Controllers whose slaves' derivative gain is divided by the master's rate (floor v_min).
RATE_DIVIDED = ("PDC-PD", "PDSC")


def effective_inertias(robot, trajectories, n_samples=400) -> np.ndarray:
    """min over ``n_samples`` times of each desired motion of 1 / (M^-1)_jj, per joint (kg m^2)."""
    out = np.full(robot.nv, np.inf)
    for trajectory in trajectories:
        theta, _, _ = trajectory.sample(np.linspace(0.0, trajectory.duration, n_samples))
        inv_diag = np.array([np.diag(np.linalg.inv(mass_matrix(robot, th))) for th in theta])
        out = np.minimum(out, (1.0 / inv_diag).min(axis=0))
    return out


@dataclass(frozen=True)
class ZohLimits:
    """Caps on Kp and Kd per joint of one controller sampled at ``rate`` Hz (see the module's Reading).

    Parameters
    ----------
    rate : float
        Sample rate (Hz); h = 1 / rate.
    inertia : tuple of float
        Effective inertia m_j of every joint (kg m^2), :func:`effective_inertias`.
    coupled : tuple of int
        Joints (0-based) whose gains (I + B T) multiplies.
    rate_divided : tuple of int
        Joints (0-based) whose derivative gain is divided by the master's rate, floored at v_min.
    v_min : float
        The floor v_min (rad/s) when the trial does not set its own.
    """

    rate: float
    inertia: tuple
    coupled: tuple = ()
    rate_divided: tuple = ()
    v_min: float = 0.05

    def __post_init__(self):
        if not (np.isfinite(self.rate) and self.rate > 0):
            raise PdscError(f"sample rate {self.rate} Hz must be finite and > 0")
        inertia = tuple(float(m) for m in self.inertia)
        if not all(np.isfinite(m) and m > 0 for m in inertia):
            raise PdscError(f"effective inertias {inertia} kg m^2 must be finite and > 0")
        object.__setattr__(self, "inertia", inertia)
        object.__setattr__(self, "coupled", tuple(int(j) for j in self.coupled))
        object.__setattr__(self, "rate_divided", tuple(int(j) for j in self.rate_divided))

    @classmethod
    def along(cls, rate, controller, robot, trajectories, v_min, n_samples=400) -> "ZohLimits":
        """The caps of ``controller`` on ``robot`` along the desired ``trajectories``."""
        slaves = tuple(robot.slaves)
        coupled = {"all": tuple(range(robot.nv)), "slaves": slaves}.get(COUPLED.get(controller), ())
        return cls(float(rate), tuple(effective_inertias(robot, trajectories, n_samples)), coupled,
                   slaves if controller in RATE_DIVIDED else (), float(v_min))

    @property
    def h(self) -> float:
        return 1.0 / self.rate

    def coupling(self, B) -> np.ndarray:
        """1 + 2 b_j on the coupled joints, 1 elsewhere."""
        c = np.ones(len(self.inertia))
        for j in self.coupled:
            c[j] += 2.0 * float(B[j])
        return c

    def kd_limit(self, B, v_min=None) -> np.ndarray:
        """2 m_j / (h (1 + 2 b_j)), times v_min on the rate-divided joints (N m s/rad; slaves: N m/rad)."""
        s = np.ones(len(self.inertia))
        s[list(self.rate_divided)] = self.v_min if v_min is None else float(v_min)
        return 2.0 * np.asarray(self.inertia) * s / (self.h * self.coupling(B))

    def kp_limit(self, B) -> np.ndarray:
        """4 m_j / (h**2 (1 + 2 b_j)) (N m/rad)."""
        return 4.0 * np.asarray(self.inertia) / (self.h ** 2 * self.coupling(B))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d) -> "ZohLimits":
        return cls(d["rate"], tuple(d["inertia"]), tuple(d["coupled"]), tuple(d["rate_divided"]), d["v_min"])
