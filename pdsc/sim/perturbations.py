"""Perturbations of a closed-loop run, built around the study's parts by composition.

The paper's conclusion names external disturbance and noise as future work. Every
perturbation here wraps an unchanged part of the loop:

- :class:`PerturbedController` wraps any :class:`pdsc.control.laws.Controller`.
  The inner law sees *measured* states instead of the true ones (measurement
  noise, encoder quantisation, a velocity estimate), its torque is limited by
  the actuators (:class:`TorqueLimit`), and external torque disturbances
  (:class:`StepDisturbance`, :class:`SineDisturbance`, :class:`NoiseDisturbance`)
  are added to what reaches the joints.
- :class:`ModelError` makes a different *plant*: a payload on the last link,
  link masses and inertias scaled, friction scaled. The controllers are
  model-free and keep following the nominal robot's trajectory, so
  ``simulate(plant_robot, controller, nominal_trajectory, plant_friction)`` is
  the perturbed run.

Every random part is a deterministic, smooth function of time drawn from a seed
(:class:`BandLimitedNoise`), so the ODE's right-hand side is well defined, the
stiff solver's Jacobian stays analytic, and a run is reproducible bit for bit.
:class:`Perturbation` bundles them all for one run.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import pinocchio as pin

from pdsc.motion.contours import quintic
from pdsc.control.laws import Controller
from pdsc.errors import PdscError
from pdsc.model.friction import NoFriction

__all__ = [
    "STREAMS",
    "BandLimitedNoise",
    "NoiseSignal",
    "Quantizer",
    "VELOCITY_ESTIMATES",
    "Measurement",
    "SATURATIONS",
    "TorqueLimit",
    "StepDisturbance",
    "SineDisturbance",
    "NoiseDisturbance",
    "PerturbedController",
    "ModelError",
    "Perturbation",
]

#: Spawn keys separating the independent random streams drawn from one seed.
STREAMS = {"measurement": 1, "disturbance": 2}


def _per_joint(value, n, name):
    """A scalar broadcast to ``n`` joints, or a per-joint sequence checked for length."""
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size != n:
        raise PdscError(f"{name} has {arr.size} entries; the robot has {n} joints")
    return arr.astype(float)


def _as_param(value):
    """Frozen-dataclass-friendly (hashable) form of a scalar or per-joint sequence."""
    if np.ndim(value) == 0:
        return float(value)
    return tuple(float(v) for v in value)


# ------------------------------------------------------------------------ random signals
@dataclass(frozen=True)
class BandLimitedNoise:
    """Seeded band-limited noise: a sum of sinusoids with random phases.

    Each channel is ::

        n(t) = sum_{j=1..N} a cos(2 pi f_j t + phi_j),   f_j = j B / N,   a = sigma sqrt(2 / N)

    with phases phi_j drawn uniformly from the seed. It is smooth (so an ODE
    right-hand side using it is well defined and its derivative is analytic),
    its spectrum is flat up to the bandwidth B and empty above it, its values
    are close to Gaussian (a sum of many independent phases), and its mean
    square over one period ``N / B`` is exactly sigma^2.

    **Reading** (``docs/readings.md#measurement-model``): a random-phase sum of
    sinusoids (Shinozuka's spectral method)
    stands in for sampled white noise, which an ODE solver cannot integrate.
    The signal repeats with period N / B (20.48 s with the defaults, longer
    than every paper contour).

    Parameters
    ----------
    sigma : float or tuple
        RMS value per channel (a scalar for every channel, or one per channel).
    bandwidth : float
        Highest frequency B (Hz).
    n_components : int
        Number of sinusoids N per channel.
    seed : int
    """

    sigma: float | tuple
    bandwidth: float = 50.0
    n_components: int = 1024
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "sigma", _as_param(self.sigma))
        if np.any(np.asarray(self.sigma) < 0) or not np.all(np.isfinite(self.sigma)):
            raise PdscError(f"noise RMS sigma = {self.sigma} must be finite and >= 0")
        if not self.bandwidth > 0:
            raise PdscError(f"noise bandwidth = {self.bandwidth} Hz must be > 0")
        if int(self.n_components) < 1:
            raise PdscError(f"noise n_components = {self.n_components} must be >= 1")

    @property
    def period(self) -> float:
        return self.n_components / self.bandwidth

    def signal(self, channels: int, stream: int = 0) -> "NoiseSignal":
        """The realisation for ``channels`` channels from random stream ``stream`` of the seed."""
        return _noise_signal(self, int(channels), int(stream))

    def describe(self) -> dict:
        return {"model": "random-phase sum of sinusoids", "sigma": self.sigma, "bandwidth_hz": self.bandwidth,
                "n_components": self.n_components, "seed": self.seed, "period_s": self.period}


class NoiseSignal:
    """One realisation of :class:`BandLimitedNoise` on ``channels`` channels.

    Evaluated as the trigonometric polynomial ``Re sum_j c_j z^j`` with
    ``z = exp(i 2 pi (B / N) t)`` and ``c_j = a exp(i phi_j)``: the powers of z by a
    cumulative product cost a tenth of N cosines, at a rounding error of order
    N * 1e-16 relative.
    """

    def __init__(self, config: BandLimitedNoise, channels: int, stream: int):
        rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(stream,)))
        n = config.n_components
        self.config = config
        self.omega0 = 2 * np.pi * config.bandwidth / n
        self.omega = self.omega0 * np.arange(1, n + 1)
        self.phase = rng.uniform(0.0, 2 * np.pi, size=(channels, n))
        amplitude = _per_joint(config.sigma, channels, "noise sigma") * math.sqrt(2.0 / n)
        self.coefficients = amplitude[:, None] * np.exp(1j * self.phase)
        self.rate_coefficients = 1j * self.omega[None, :] * self.coefficients
        self._ones = np.ones(n, dtype=complex)

    def value_and_rate(self, t: float):
        """n(t) and dn/dt at one time, each (channels,)."""
        z = np.cumprod(self._ones * np.exp(1j * self.omega0 * t))
        return (self.coefficients @ z).real, (self.rate_coefficients @ z).real

    def sample(self, t, chunk=2048):
        """n(t) at times ``t`` (M,), as (M, channels), summing the cosines directly."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((len(t), len(self.coefficients)))
        for i in range(0, len(t), chunk):
            out[i:i + chunk] = (np.exp(1j * np.outer(t[i:i + chunk], self.omega)) @ self.coefficients.T).real
        return out


@functools.lru_cache(maxsize=64)
def _noise_signal(config, channels, stream):
    return NoiseSignal(config, channels, stream)


# ------------------------------------------------------------------------ measurement
@dataclass(frozen=True)
class Quantizer:
    """Encoder quantisation of an angle to multiples of ``step``, smoothed.

    The staircase ``step * round(x / step)`` is discontinuous, and a stiff solver
    stalls on every jump. With u = x / step and r = 1 - smoothing ::

        Q(x) = step * (u - atan2(r sin 2 pi u, 1 + r cos 2 pi u) / pi)

    which is the staircase with its sawtooth error replaced by the Poisson-kernel
    (Abel) sum of the sawtooth's Fourier series: analytic for smoothing > 0, the
    exact staircase as smoothing -> 0, flat levels k * step with transitions at
    (k + 1/2) * step of width about ``smoothing * step``; |Q(x) - x| <= step / 2.
    Its slope is ``(1 - r^2) / (1 + 2 r cos 2 pi u + r^2)``, between
    (1 - r) / (1 + r) on a level and (1 + r) / (1 - r) at a transition.

    **Reading**: the smoothing is a parameter (default 0.1); smaller values are
    closer to a real encoder and make every transition stiffer.
    """

    step: float
    smoothing: float = 0.1

    def __post_init__(self):
        if not (self.step > 0 and np.isfinite(self.step)):
            raise PdscError(f"encoder step = {self.step} rad must be finite and > 0")
        if not 0 < self.smoothing < 1:
            raise PdscError(f"quantizer smoothing = {self.smoothing} must be in (0, 1)")

    @classmethod
    def from_bits(cls, bits: int, smoothing: float = 0.1) -> "Quantizer":
        """An encoder with 2**bits counts per revolution."""
        if int(bits) < 1:
            raise PdscError(f"encoder bits = {bits} must be >= 1")
        return cls(2 * np.pi / 2 ** int(bits), smoothing)

    def __call__(self, x):
        """Q(x) and dQ/dx, elementwise."""
        r = 1.0 - self.smoothing
        a = 2 * np.pi * np.asarray(x, dtype=float) / self.step
        s, c = np.sin(a), np.cos(a)
        value = np.asarray(x) - self.step / np.pi * np.arctan2(r * s, 1 + r * c)
        slope = (1 - r * r) / (1 + 2 * r * c + r * r)
        return value, slope


VELOCITY_ESTIMATES = ("direct", "filtered")


@dataclass(frozen=True)
class Measurement:
    """What the controller measures: noisy, quantised angles and a velocity estimate.

    Measured angle ``q_meas = Q(theta + n(t))``: the noise n (radians, per joint) is
    added before the encoder, so it dithers the quantiser; Q is
    :class:`Quantizer` (identity without an encoder step).

    **Reading**, the velocity estimate the controller gets, ``velocity``:

    - ``"direct"`` (default): ``v_meas = theta_dot + dn/dt``, the true velocity
      plus the exact derivative of the smooth noise: the velocity of an ideal
      differentiator of the noisy angle, quantisation excluded (as from a
      tachometer or an encoder's edge timing). Its RMS is about
      ``sigma * 2 pi B / sqrt(3)``.
    - ``"filtered"``: a first-order filtered derivative of the measured angle,
      ``v_meas = w_c (q_meas - x)``, ``dx/dt = w_c (q_meas - x)``, with cutoff
      ``w_c = 2 pi velocity_cutoff``; the filter states x are internal states of
      the wrapped controller. Quantisation and noise then both enter the velocity,
      low-passed, with a phase lag of about 1 / w_c. The filter starts settled on
      the measured angle at the start of the run, where :func:`pdsc.sim.engine.simulate`
      starts the plant (at rest on the desired initial configuration).

    Parameters
    ----------
    noise : BandLimitedNoise or None
    quantizer : Quantizer or None
    velocity : {"direct", "filtered"}
    velocity_cutoff : float
        Cutoff of the filtered derivative (Hz).
    """

    noise: BandLimitedNoise | None = None
    quantizer: Quantizer | None = None
    velocity: str = "direct"
    velocity_cutoff: float = 200.0

    def __post_init__(self):
        if self.velocity not in VELOCITY_ESTIMATES:
            raise PdscError(f"unknown velocity estimate {self.velocity!r}; choose one of "
                            f"{', '.join(VELOCITY_ESTIMATES)}")
        if not self.velocity_cutoff > 0:
            raise PdscError(f"velocity_cutoff = {self.velocity_cutoff} Hz must be > 0")

    @property
    def is_exact(self) -> bool:
        """True if the controller would see the true state."""
        exact_noise = self.noise is None or not np.any(np.asarray(self.noise.sigma) > 0)
        return exact_noise and self.quantizer is None and self.velocity == "direct"

    def describe(self) -> dict:
        return {"noise": self.noise.describe() if self.noise else None,
                "quantizer": asdict(self.quantizer) if self.quantizer else None,
                "velocity_estimate": self.velocity,
                "velocity_cutoff_hz": self.velocity_cutoff if self.velocity == "filtered" else None}


# ------------------------------------------------------------------------ actuators
SATURATIONS = ("clip", "tanh")


@dataclass(frozen=True)
class TorqueLimit:
    """Actuator torque limits |tau_j| <= limit_j.

    ``form="clip"`` (default) is the hard limit min(max(tau, -L), L) (continuous,
    with a kink the stiff solver steps through); ``"tanh"`` is L tanh(tau / L),
    smooth but below the commanded torque already well inside the limit.
    """

    limit: float | tuple
    form: str = "clip"

    def __post_init__(self):
        object.__setattr__(self, "limit", _as_param(self.limit))
        if not np.all(np.asarray(self.limit) > 0):
            raise PdscError(f"torque limit = {self.limit} N m must be > 0")
        if self.form not in SATURATIONS:
            raise PdscError(f"unknown saturation {self.form!r}; choose one of {', '.join(SATURATIONS)}")

    def apply(self, tau):
        """Saturated torque and d(saturated)/d(tau), elementwise."""
        L = _per_joint(self.limit, len(tau), "torque limit")
        if self.form == "clip":
            inside = np.abs(tau) <= L
            return np.clip(tau, -L, L), inside.astype(float)
        th = np.tanh(tau / L)
        return L * th, 1.0 - th * th


# ------------------------------------------------------------------------ disturbances
@dataclass(frozen=True)
class StepDisturbance:
    """A torque step of ``torque`` (N m, scalar or per joint) switched on at ``t_on``.

    It rises with the quintic of Eq. (41) over ``rise_time`` (C2, so the solver
    needs no restart at the step); rise_time -> 0 is the ideal step.
    """

    torque: float | tuple
    t_on: float = 0.5
    rise_time: float = 1e-3

    def __post_init__(self):
        object.__setattr__(self, "torque", _as_param(self.torque))
        if not self.rise_time > 0:
            raise PdscError(f"step rise_time = {self.rise_time} s must be > 0")

    def torque_at(self, t, nv):
        r, _, _ = quintic((t - self.t_on) / self.rise_time)
        return float(r) * _per_joint(self.torque, nv, "step torque")

    def describe(self):
        return {"kind": "step", **asdict(self)}


@dataclass(frozen=True)
class SineDisturbance:
    """A torque ``amplitude * sin(2 pi frequency t + phase)`` (N m, scalar or per joint)."""

    amplitude: float | tuple
    frequency: float = 2.0
    phase: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "amplitude", _as_param(self.amplitude))
        if not self.frequency >= 0:
            raise PdscError(f"sine frequency = {self.frequency} Hz must be >= 0")

    def torque_at(self, t, nv):
        return _per_joint(self.amplitude, nv, "sine amplitude") * math.sin(2 * np.pi * self.frequency * t + self.phase)

    def describe(self):
        return {"kind": "sine", **asdict(self)}


@dataclass(frozen=True)
class NoiseDisturbance:
    """A band-limited random torque (N m RMS per joint), see :class:`BandLimitedNoise`.

    Drawn from the seed's ``disturbance`` stream, independent of a measurement
    noise with the same seed.
    """

    noise: BandLimitedNoise

    def torque_at(self, t, nv):
        return self.noise.signal(nv, STREAMS["disturbance"]).value_and_rate(t)[0]

    def describe(self):
        return {"kind": "noise", **self.noise.describe()}


# ------------------------------------------------------------------------ the wrapper
class PerturbedController(Controller):
    """A controller that measures, saturates and is disturbed.

    ::

        q_meas = Q(theta + n(t)),   v_meas: see :class:`Measurement`
        tau    = sat(inner.torque(t, q_meas, v_meas, z_inner)) + sum_k d_k(t)

    The added disturbances d_k(t) act on the joints together with the actuators,
    so the ``tau`` a simulation logs is the total joint torque (actuator plus
    disturbance). The internal state is ``z = [z_inner, x_filter]`` (the filter
    states only with the ``"filtered"`` velocity estimate). The partial
    derivatives are the chain rule through the measurement and the saturation,
    so the stiff solver keeps an analytic Jacobian; the disturbances depend on t
    only.

    Parameters
    ----------
    inner : Controller
    measurement : Measurement
    torque_limit : TorqueLimit or None
    disturbances : sequence of StepDisturbance, SineDisturbance, NoiseDisturbance
    initial_angles : array_like, optional
        Where the plant starts, for the filter's initial state; default the inner
        controller's ``trajectory.at(0)`` (where ``simulate`` starts).
    """

    def __init__(self, inner: Controller, measurement: Measurement = Measurement(), torque_limit=None,
                 disturbances=(), initial_angles=None):
        self.inner = inner
        self.measurement = measurement
        self.torque_limit = torque_limit
        self.disturbances = tuple(disturbances)
        self.name = inner.name
        self.sync_over = inner.sync_over
        if initial_angles is None:
            initial_angles = inner.trajectory.at(0.0)[0]
        theta0 = np.asarray(initial_angles, dtype=float)
        self.nv = len(theta0)
        self.n_inner = inner.n_internal
        self.filtered = measurement.velocity == "filtered"
        self.n_internal = self.n_inner + (self.nv if self.filtered else 0)
        self.wc = 2 * np.pi * measurement.velocity_cutoff
        self.noise = measurement.noise.signal(self.nv, STREAMS["measurement"]) if measurement.noise else None
        self._cache_t = None
        self.q_meas0 = self._angles(0.0, theta0)[0]

    # -------------------------------------------------------------- measurement chain
    def _noise(self, t):
        if self.noise is None:
            return 0.0, 0.0
        # torque, partials and internal_rate are called at the same t in a row.
        if t != self._cache_t:
            self._cache_t, self._cache_n = t, self.noise.value_and_rate(t)
        return self._cache_n

    def _angles(self, t, theta):
        x = theta + self._noise(t)[0]
        if self.measurement.quantizer is None:
            return x, np.ones(len(theta))
        return self.measurement.quantizer(x)

    def measure(self, t, theta, theta_dot, z):
        """Measured (q_meas, v_meas) and their partials.

        Returns
        -------
        q_meas, v_meas : (nv,)
        dq : (nv,) diagonal of dq_meas/dtheta
        dv_dth : (nv,) diagonal of dv_meas/dtheta
        dv_dthd : (nv,) diagonal of dv_meas/dtheta_dot
        dv_dx : float, dv_meas/dx_filter (times the identity)
        """
        q_meas, dq = self._angles(t, np.asarray(theta, dtype=float))
        if self.filtered:
            x = z[self.n_inner:]
            v_meas = self.wc * (q_meas - self.q_meas0 - x)
            return q_meas, v_meas, dq, self.wc * dq, np.zeros(self.nv), -self.wc
        _, dn = self._noise(t)
        return q_meas, theta_dot + dn, dq, np.zeros(self.nv), np.ones(self.nv), 0.0

    def _disturbance(self, t):
        d = np.zeros(self.nv)
        for dist in self.disturbances:
            d = d + dist.torque_at(t, self.nv)
        return d

    # -------------------------------------------------------------- Controller interface
    def torque(self, t, theta, theta_dot, z):
        q_meas, v_meas, *_ = self.measure(t, theta, theta_dot, z)
        tau = self.inner.torque(t, q_meas, v_meas, z[:self.n_inner])
        if self.torque_limit is not None:
            tau = self.torque_limit.apply(tau)[0]
        return tau + self._disturbance(t)

    def partials(self, t, theta, theta_dot, z):
        q_meas, v_meas, dq, dv_dth, dv_dthd, dv_dx = self.measure(t, theta, theta_dot, z)
        z_in = z[:self.n_inner]
        A, D, Z = self.inner.partials(t, q_meas, v_meas, z_in)
        slope = np.ones(self.nv)
        if self.torque_limit is not None:
            slope = self.torque_limit.apply(self.inner.torque(t, q_meas, v_meas, z_in))[1]
        dth = slope[:, None] * (A * dq[None, :] + D * dv_dth[None, :])
        dthd = slope[:, None] * (D * dv_dthd[None, :])
        dz = np.zeros((self.nv, self.n_internal))
        dz[:, :self.n_inner] = slope[:, None] * Z
        if self.filtered:
            dz[:, self.n_inner:] = slope[:, None] * D * dv_dx
        return dth, dthd, dz

    def internal_rate(self, t, theta, theta_dot, z):
        nv, n_in = self.nv, self.n_inner
        q_meas, v_meas, dq, dv_dth, dv_dthd, dv_dx = self.measure(t, theta, theta_dot, z)
        rate = np.zeros(self.n_internal)
        zq = np.zeros((self.n_internal, nv))
        zv = np.zeros((self.n_internal, nv))
        zz = np.zeros((self.n_internal, self.n_internal))
        if n_in:
            r, rq, rv, rz = self.inner.internal_rate(t, q_meas, v_meas, z[:n_in])
            rate[:n_in] = r
            zq[:n_in] = rq * dq[None, :] + rv * dv_dth[None, :]
            zv[:n_in] = rv * dv_dthd[None, :]
            zz[:n_in, :n_in] = rz
            if self.filtered:
                zz[:n_in, n_in:] = rv * dv_dx
        if self.filtered:
            # dx/dt = w_c (q_meas - x) = v_meas: the filter's rate is the estimate itself.
            rate[n_in:] = v_meas
            zq[n_in:] = np.diag(dv_dth)
            zz[n_in:, n_in:] = dv_dx * np.eye(nv)
        return rate, zq, zv, zz

    def reset(self):
        self.inner.reset()

    def start(self, t):
        self.inner.start(t)

    def switching_surface(self, t, theta):
        # The inner law's discrete mode follows what it measures, like its torque.
        return self.inner.switching_surface(t, self._angles(t, np.asarray(theta, dtype=float))[0])

    def switch(self, t):
        self.inner.switch(t)

    def describe(self):
        return {**self.inner.describe(),
                "perturbations": {"measurement": self.measurement.describe(),
                                  "torque_limit": asdict(self.torque_limit) if self.torque_limit else None,
                                  "disturbances": [d.describe() for d in self.disturbances]}}


# ------------------------------------------------------------------------ model error
@dataclass(frozen=True)
class ModelError:
    """A plant that differs from the nominal robot the trajectory was planned on.

    Parameters
    ----------
    payload_mass : float
        Mass (kg) at the origin of the end-effector frame, rigidly attached to the
        last link: added to that link's spatial inertia (``pin.Inertia``), so M, C
        and G all change.
    payload_radius : float
        The payload is a solid sphere of this radius (m); 0 is a point mass.
    mass_scale, inertia_scale : float or tuple
        Factors on each link's mass (keeping its centre of mass) and on its
        rotational inertia about its centre of mass; scalar or one per link.
    friction_scale, viscous_scale : float
        Factors on the dry friction levels (f_c and f_s of Eq. 42) and on the
        viscous coefficient b.
    """

    payload_mass: float = 0.0
    payload_radius: float = 0.0
    mass_scale: float | tuple = 1.0
    inertia_scale: float | tuple = 1.0
    friction_scale: float = 1.0
    viscous_scale: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "mass_scale", _as_param(self.mass_scale))
        object.__setattr__(self, "inertia_scale", _as_param(self.inertia_scale))
        for name in ("payload_mass", "payload_radius", "friction_scale", "viscous_scale"):
            if not (getattr(self, name) >= 0 and np.isfinite(getattr(self, name))):
                raise PdscError(f"model error {name} = {getattr(self, name)} must be finite and >= 0")
        for name in ("mass_scale", "inertia_scale"):
            if not np.all(np.asarray(getattr(self, name)) > 0):
                raise PdscError(f"model error {name} = {getattr(self, name)} must be > 0")

    @property
    def is_nominal(self) -> bool:
        return self == ModelError()

    def plant(self, robot):
        """A new :class:`pdsc.model.robot.Robot` with the changed inertias (same kinematics and frames)."""
        if self.is_nominal:
            return robot
        model = robot.model.copy()
        n = model.njoints - 1
        ms = _per_joint(self.mass_scale, n, "mass_scale")
        Is = _per_joint(self.inertia_scale, n, "inertia_scale")
        for j in range(1, model.njoints):
            Y = model.inertias[j]
            model.inertias[j] = pin.Inertia(Y.mass * ms[j - 1], Y.lever.copy(), Y.inertia * Is[j - 1])
        if self.payload_mass > 0:
            frame = model.frames[robot.ee_frame_id]
            payload = frame.placement.act(pin.Inertia.FromSphere(self.payload_mass, self.payload_radius))
            model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + payload
        return robot.with_model(model, f"{robot.source} with model error")

    def plant_friction(self, friction):
        """The plant's friction: a new StribeckFriction with scaled f_c, f_s and b."""
        if isinstance(friction, NoFriction) or (self.friction_scale == 1 and self.viscous_scale == 1):
            return friction

        def scaled(v, k):
            return _as_param(np.asarray(v, dtype=float) * k)

        return replace(friction, f_c=scaled(friction.f_c, self.friction_scale),
                       f_s=scaled(friction.f_s, self.friction_scale), b=scaled(friction.b, self.viscous_scale))

    def describe(self) -> dict:
        return asdict(self)


# ------------------------------------------------------------------------ one run's perturbations
@dataclass(frozen=True)
class Perturbation:
    """Everything that makes one run differ from the nominal study.

    :meth:`apply` turns a nominal (robot, controller, friction) into the
    perturbed ones, to pass to :func:`pdsc.sim.engine.simulate` with the
    nominal trajectory.
    """

    measurement: Measurement = field(default_factory=Measurement)
    torque_limit: TorqueLimit | None = None
    disturbances: tuple = ()
    model_error: ModelError = field(default_factory=ModelError)

    @property
    def acts_on_controller(self) -> bool:
        """True if the controller must be wrapped (measurement, actuators or disturbances)."""
        return not (self.measurement.is_exact and self.torque_limit is None and not self.disturbances)

    @property
    def is_nominal(self) -> bool:
        return not self.acts_on_controller and self.model_error.is_nominal

    def apply(self, robot, controller, friction, plant=None):
        """(plant robot, controller as the plant sees it, plant friction); unchanged parts are returned as given.

        ``plant``: ``self.model_error.plant(robot)`` if already built (a sweep's worker keeps
        the plants its runs share).
        """
        if self.acts_on_controller:
            controller = PerturbedController(controller, self.measurement, self.torque_limit, self.disturbances)
        plant = self.model_error.plant(robot) if plant is None else plant
        return plant, controller, self.model_error.plant_friction(friction)

    def describe(self) -> dict:
        return {"measurement": self.measurement.describe(),
                "torque_limit": asdict(self.torque_limit) if self.torque_limit else None,
                "disturbances": [d.describe() for d in self.disturbances],
                "model_error": self.model_error.describe()}
