"""Controller gains for an arm other than the paper's: a rule from the arm's inertia.

The paper's gains (Sec. 5.1.4) are tuned for its 3R arm. For any other arm
:func:`derive_gains` gives every joint i the PD gains of a second-order loop

    m_i e'' + Kd_i e' + Kp_i e = 0,   Kp_i = m_i omega_n^2,   Kd_i = 2 zeta m_i omega_n,

with m_i the largest diagonal entry M_ii of the joint-space inertia along the
desired trajectory (the inertia the joint's loop sees at worst), so that every
joint gets the same closed-loop natural frequency omega_n and damping ratio
zeta, whatever its size.

**Reading** (the defaults; ``docs/readings.md#gain-rule``): the paper's gains are not a critically damped
design. Kd is close to Kp on every joint, i.e. one closed-loop pole near
Kp / Kd ~ 1 1/s and one near Kd / m ~ 1e4..1e5 1/s. Fitting omega_n and zeta
to the paper's gains on the paper's arm (geometric means over the joints of
Kp_i / m_i and Kd_i / m_i, m_i = max M_ii along the contour) gives
omega_n = 155..168 rad/s and zeta = 71..88 over the four contours and both
presets; the defaults are omega_n = 160 rad/s and zeta = 80, so that
Kd_i / Kp_i = 2 zeta / omega_n = 1 s as in the paper.

**Reading** (a disturbance floor): the controllers are model-free, so gravity
and friction set the error budget (``docs/readings.md#diagnostics``). A PD holds a constant
disturbance d_i with static error d_i / Kp_i; a light distal joint (a wrist)
would get a Kp too small to hold the paper's 5 N m of static friction. With
``max_static_error`` set (default 1e-3 rad), m_i is raised to
d_i / (max_static_error omega_n^2), d_i = max |G_i| + max |F_i| along the
trajectory (friction at the desired and at creeping speeds). On the paper's
arm along the zigzag the floor acts on joints 2 and 3 and the rule gives
Kp = (2.6e4, 1.1e4, 7.4e3) N m/rad and Kd = Kp x 1 s (the paper's Kp = (9090,
8300, 6720)); over the four contours the rule's Kp, Kd and Ks are 0.9 to 5.6
times the paper's, joint by joint (the largest: joint 1's Kd on the circle,
where the paper's 4850 is its smallest gain).

Synchronization gains: B_i = the mean of the paper's B for the contour kind
(B is dimensionless: e* = e + B T e); Ks_i = r Kp_i with r the geometric mean of
the paper's Ks_i / Kp_i for the contour kind. Every gain can be overridden
(:func:`override_gains`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from pdsc.control.laws import GAIN_PRESETS, Gains, gain_values
from pdsc.model.dynamics import gravity, mass_matrix
from pdsc.errors import GainError
from pdsc.model.friction import StribeckFriction
from pdsc.model.kinematics import ee_placement
from pdsc.model.robot import load_robot

__all__ = [
    "GAIN_NAMES",
    "SYNC_GAIN",
    "KS_RATIO",
    "GainRule",
    "GainDerivation",
    "joint_inertias",
    "CREEP_SPEEDS",
    "joint_disturbances",
    "derive_gains",
    "rule_gains",
    "override_gains",
    "is_paper_arm",
]

GAIN_NAMES = ("Kp", "Kd", "Ks", "B")


def _geometric_mean(x):
    return float(np.exp(np.mean(np.log(np.asarray(x, dtype=float)))))


#: Mean of the paper's synchronization gain B, per contour kind.
SYNC_GAIN = {kind: float(np.mean(g.B)) for kind, g in GAIN_PRESETS.items()}

#: Geometric mean of the paper's Ks_i / Kp_i, per contour kind.
KS_RATIO = {kind: _geometric_mean(np.asarray(g.Ks) / np.asarray(g.Kp)) for kind, g in GAIN_PRESETS.items()}


@dataclass(frozen=True)
class GainRule:
    """The rule's parameters (see the module docstring).

    Parameters
    ----------
    omega_n : float
        Closed-loop natural frequency (rad/s).
    zeta : float
        Damping ratio.
    max_static_error : float or None
        Static error (rad) the PD must keep under the largest gravity-plus-friction
        torque; None: no disturbance floor, inertia only.
    B : float or None
        Synchronization gain of every joint; None: :data:`SYNC_GAIN` of the contour kind.
    ks_ratio : float or None
        Ks_i / Kp_i; None: :data:`KS_RATIO` of the contour kind.
    inertia : {"max", "mean"}
        m_i is the maximum (default) or the mean of M_ii along the trajectory.
    n_samples : int
        Times at which the trajectory is sampled.
    """

    omega_n: float = 160.0
    zeta: float = 80.0
    max_static_error: float | None = 1e-3
    B: float | None = None
    ks_ratio: float | None = None
    inertia: str = "max"
    n_samples: int = 400

    def __post_init__(self):
        for name in ("omega_n", "zeta"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise GainError(f"gain rule: {name} must be finite and > 0, got {value!r}")
        if self.max_static_error is not None and not (np.isfinite(self.max_static_error)
                                                      and self.max_static_error > 0):
            raise GainError(f"gain rule: max_static_error must be finite and > 0 (or None), "
                            f"got {self.max_static_error!r}")
        for name in ("B", "ks_ratio"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value >= 0):
                raise GainError(f"gain rule: {name} must be finite and >= 0 (or None), got {value!r}")
        if self.inertia not in ("max", "mean"):
            raise GainError(f"gain rule: inertia must be 'max' or 'mean', got {self.inertia!r}")
        if self.n_samples < 2:
            raise GainError(f"gain rule: n_samples must be >= 2, got {self.n_samples}")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class GainDerivation:
    """Gains from :func:`derive_gains` and the quantities they came from (all per joint).

    Attributes
    ----------
    gains : Gains
    inertia : (nv,) m_i, from M_ii along the trajectory (kg m^2)
    disturbance : (nv,) d_i = max |G_i| + max |F_i| (N m)
    effective_inertia : (nv,) m_i after the disturbance floor
    rule : GainRule
    kind : str
    """

    gains: Gains
    inertia: np.ndarray
    disturbance: np.ndarray
    effective_inertia: np.ndarray
    rule: GainRule
    kind: str

    def to_dict(self) -> dict:
        return {"source": "rule", "kind": self.kind, "rule": self.rule.to_dict(), "gains": self.gains.to_dict(),
                "inertia": self.inertia.tolist(), "disturbance": self.disturbance.tolist(),
                "effective_inertia": self.effective_inertia.tolist()}


def _samples(trajectory, n):
    t = np.linspace(0.0, trajectory.duration, n)
    theta, theta_dot, _ = trajectory.sample(t)
    return theta, theta_dot


def joint_inertias(robot, trajectory, how="max", n_samples=400) -> np.ndarray:
    """m_i: the maximum (or mean) of M_ii over ``n_samples`` times of the desired trajectory."""
    theta, _ = _samples(trajectory, n_samples)
    diag = np.array([np.diag(mass_matrix(robot, th)) for th in theta])
    return diag.max(axis=0) if how == "max" else diag.mean(axis=0)


#: Creeping speeds (rad/s) at which friction is evaluated besides the desired ones.
CREEP_SPEEDS = np.geomspace(1e-4, 1.0, 41)


def joint_disturbances(robot, trajectory, friction=StribeckFriction(), n_samples=400) -> np.ndarray:
    """d_i = max |G_i| + max |F_i| over the desired trajectory: what a model-free PD must hold.

    Friction is taken at the desired speeds and at creeping speeds (:data:`CREEP_SPEEDS`),
    so that a joint the trajectory holds still is still given its static friction.
    """
    theta, theta_dot = _samples(trajectory, n_samples)
    g = np.abs(np.array([gravity(robot, th) for th in theta])).max(axis=0)
    speeds = np.vstack([theta_dot, np.repeat(CREEP_SPEEDS[:, None], robot.nv, axis=1)])
    f = np.abs(friction.torque(speeds)).max(axis=0)
    return g + f


def derive_gains(robot, trajectory, kind="linear", rule: GainRule = GainRule(),
                 friction=StribeckFriction()) -> GainDerivation:
    """Per-joint gains of ``rule`` for ``robot`` along ``trajectory`` (see the module docstring).

    Parameters
    ----------
    robot : Robot
    trajectory : pdsc.motion.trajectory.JointTrajectory
    kind : {"linear", "nonlinear"}
        Contour kind: selects the defaults of B and Ks (the paper's presets differ).
    rule : GainRule
    friction : StribeckFriction or NoFriction
        The plant's friction, for the disturbance floor.
    """
    if kind not in GAIN_PRESETS:
        raise GainError(f"unknown contour kind {kind!r} for the gain rule; choose one of {', '.join(GAIN_PRESETS)}")
    m = joint_inertias(robot, trajectory, rule.inertia, rule.n_samples)
    d = joint_disturbances(robot, trajectory, friction, rule.n_samples)
    w, z = rule.omega_n, rule.zeta
    m_eff = m if rule.max_static_error is None else np.maximum(m, d / (rule.max_static_error * w**2))
    Kp = m_eff * w**2
    Kd = 2.0 * z * m_eff * w
    ks = KS_RATIO[kind] if rule.ks_ratio is None else rule.ks_ratio
    b = SYNC_GAIN[kind] if rule.B is None else rule.B
    gains = Gains(Kp=tuple(Kp), Kd=tuple(Kd), Ks=tuple(ks * Kp), B=(b,) * robot.nv)
    return GainDerivation(gains, m, d, m_eff, rule, kind)


def rule_gains(robot, trajectory, kind="linear", rule: GainRule = GainRule(), friction=StribeckFriction()) -> Gains:
    """The :class:`~pdsc.control.laws.Gains` of :func:`derive_gains`."""
    return derive_gains(robot, trajectory, kind, rule, friction).gains


def override_gains(gains: Gains, robot=None, **values) -> Gains:
    """A copy of ``gains`` with some entries replaced.

    Each keyword (``Kp``, ``Kd``, ``Ks``, ``B``) is a scalar (every joint), a
    sequence of one value per joint, or a mapping from joint (0-based index, or
    name if ``robot`` is given) to value.

    Raises
    ------
    GainError
        For an unknown gain, a wrong number of values or an unknown joint.
    """
    out = {}
    for name, value in values.items():
        if name not in GAIN_NAMES:
            raise GainError(f"unknown gain {name!r}; choose from {', '.join(GAIN_NAMES)}")
        current = np.array(getattr(gains, name), dtype=float)
        if isinstance(value, dict):
            for joint, v in value.items():
                one = gain_values(f"{name}[{joint!r}]", v)
                if one.size != 1:
                    raise GainError(f"gain {name}[{joint!r}] must be one number, got {v!r}")
                current[_joint_index(joint, robot, gains.n, name)] = one[0]
        else:
            arr = gain_values(name, value)
            if arr.size == 1:
                current[:] = arr[0]
            elif arr.size == gains.n:
                current = arr
            else:
                raise GainError(f"gain {name}: {arr.size} values given for {gains.n} joints (give 1 or {gains.n})")
        out[name] = tuple(current)
    return replace(gains, **out)


def _joint_index(joint, robot, n, name):
    if isinstance(joint, str):
        if robot is None or joint not in robot.joint_names:
            known = ", ".join(robot.joint_names) if robot is not None else "pass the robot to use names"
            raise GainError(f"gain {name}: unknown joint {joint!r} ({known})")
        return robot.joint_names.index(joint)
    if not 0 <= int(joint) < n:
        raise GainError(f"gain {name}: joint index {joint} out of range 0..{n - 1}")
    return int(joint)


@functools.lru_cache(maxsize=1)
def _paper_arm_signature():
    return _signature(load_robot())


def _signature(robot):
    rng = np.random.default_rng(20140101)
    out = []
    for _ in range(4):
        th = rng.uniform(-np.pi, np.pi, 3)
        out.append(np.concatenate([mass_matrix(robot, th).ravel(), gravity(robot, th),
                                   ee_placement(robot, th).homogeneous.ravel()]))
    return np.concatenate(out)


def is_paper_arm(robot, tol=1e-9) -> bool:
    """Whether ``robot`` is the paper's arm: 3 joints, master joint 1, and the bundled arm's M, G and
    end-effector placement at sample angles (to ``tol``, relative).

    The generated 3-link arm of :mod:`pdsc.model.urdf_gen` is; the paper's gains are meant for such an arm.
    """
    if robot.nv != 3 or robot.master != 0:
        return False
    ref = _paper_arm_signature()
    sig = _signature(robot)
    return bool(np.abs(sig - ref).max() <= tol * max(1.0, np.abs(ref).max()))
