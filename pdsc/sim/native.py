"""The compiled engine: pack a run for ``pdsc._native`` and unpack what it logged.

:func:`pdsc.sim.engine.simulate` runs the closed loop on one of two engines:

- ``"native"`` (default): the whole loop in C++ (``src/pdsc/``, each file at the
  path of the Python module it mirrors) on Pinocchio's C++ API, integrated with the analytic
  Jacobian by RADAU5 (scipy's Radau ported to C++, the default) or by Boost.Odeint's
  ``rosenbrock4`` (controlled, dense output).
- ``"python"``: the scipy loop of :mod:`pdsc.sim.engine`, the readable reference,
  and the engine of any controller written in Python.

The C++ side is handed the very objects Python built: the plant's ``pin.Model``
through Pinocchio's own serialization (so reductions, generated arms and
model-error plants are the same model byte for byte), the coefficients of the
quintic Hermite pieces of the desired motion and of the position-domain lookup,
the gain matrices the controller objects composed, and the perturbations'
parameters (noise as its trigonometric coefficients). A run the native engine
cannot reproduce (a controller or friction model it does not know, a scipy
solver other than Radau, a finite-difference Jacobian) raises
:class:`NativeUnsupported` with the reason; ``simulate`` then runs it on the
Python engine and records ``engine: python`` and the reason in the result's
``stats``.
"""

from __future__ import annotations

import weakref

import numpy as np

from pdsc.control.laws import (PositionDomainSynchronizationControl, PositionSynchronizationControl, TimeDomainPD)
from pdsc.model.friction import NoFriction, StribeckFriction
from pdsc.model.robot import model_text
from pdsc.sim.perturbations import STREAMS, NoiseDisturbance, PerturbedController, SineDisturbance, StepDisturbance

from pdsc.util.compiled import import_error as _IMPORT_ERROR
from pdsc.util.compiled import native as _native

__all__ = [
    "NativeUnsupported",
    "available",
    "pack_friction",
    "pack_trajectory",
    "pack_reference",
    "pack_law",
    "pack_perturbation",
    "pack",
    "run",
]


class NativeUnsupported(Exception):
    """A run that the native engine does not reproduce; the message says why."""


def available() -> bool:
    return _native is not None


# The packed desired motion and lookup of each trajectory and reference: the runs of a
# sweep share them, and pdsc never changes either after building it.
_PACKED = weakref.WeakKeyDictionary()


def _packed(obj, build):
    packed = _PACKED.get(obj)
    if packed is None:
        packed = _PACKED[obj] = build(obj)
    return packed


def _piecewise(qh):
    return _native.QuinticHermite(np.asarray(qh.breaks, dtype=float), qh.coef.reshape(-1, qh.dim))


def _per_joint(value, n):
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()


def pack_friction(friction, nv):
    f = _native.Friction()
    if type(friction) is NoFriction:
        f.active = False
        return f
    if type(friction) is not StribeckFriction:
        raise NativeUnsupported(f"friction model {type(friction).__name__} is not compiled")
    f.f_c, f.f_s, f.b = (_per_joint(getattr(friction, k), nv) for k in ("f_c", "f_s", "b"))
    # The compiled law divides |qd| by its f_t: hand it the Stribeck velocity of
    # either reading of the printed f_t (StribeckFriction.stribeck_form).
    f.f_t = 1.0 / _per_joint(friction._rate(), nv)
    f.d, f.v_smooth = float(friction.d), float(friction.v_smooth)
    return f


def pack_trajectory(trajectory):
    tr = _native.Trajectory()
    tr.bounds = [float(b) for b in trajectory.contour.boundaries]
    tr.durations = [float(s.duration) for s in trajectory.contour.segments]
    tr.splines = [_piecewise(s) for s in trajectory.splines]
    return tr


def pack_reference(reference):
    ref = _native.Reference()
    segs = []
    for s in reference.segments:
        ms = _native.MasterSegment()
        ms.t_start, ms.direction, ms.q_min, ms.q_max = float(s.t_start), int(s.direction), float(s.q_min), float(s.q_max)
        ms.pieces = [_piecewise(p) for p in s.pieces]
        ms.junctions = [float(j) for j in s.junctions]
        segs.append(ms)
    ref.segments = segs
    ref.margin = float(reference.margin)
    ref.blend = float(reference.reversal_blend)
    return ref


def pack_law(controller):
    """The law's gain matrices (and lookup, for the position-domain laws)."""
    law = _native.LawSpec()
    kind = type(controller)
    if kind is TimeDomainPD:
        law.kind = _native.LawKind.time_domain
        law.Ge, law.Ged = np.diag(controller.Kp), np.diag(controller.Kd)
        return law, None
    if kind is PositionSynchronizationControl:
        law.kind = _native.LawKind.time_domain
        law.Ge, law.Ged = controller.Ge, controller.Ged
        if controller.coupling == "integral":
            law.Gz, law.TT = controller.Gz, controller.T.T @ controller.T
        return law, None
    if kind is PositionDomainSynchronizationControl:
        law.kind = _native.LawKind.position_domain
        law.master, law.slaves = int(controller.m), [int(j) for j in controller.s]
        law.Kps_bar, law.Kds_bar = controller.Kps_bar, controller.Kds_bar
        law.Kp_m, law.Kd_m = float(controller.Kp_m), float(controller.Kd_m)
        law.v_min, law.floor_smooth = float(controller.floor.v_min), int(controller.floor.form == "smooth")
        return law, _packed(controller.reference, pack_reference)
    raise NativeUnsupported(f"controller {controller.name!r} ({kind.__name__}) is written in Python")


def _noise(signal):
    spec = _native.NoiseSpec()
    spec.re, spec.im = signal.coefficients.real.copy(), signal.coefficients.imag.copy()
    spec.omega0 = float(signal.omega0)
    return spec


def pack_perturbation(controller, nv):
    p = _native.PerturbationSpec()
    m = controller.measurement
    if controller.noise is not None:
        p.noise = _noise(controller.noise)
    if m.quantizer is not None:
        p.q_step, p.q_smoothing = float(m.quantizer.step), float(m.quantizer.smoothing)
    if controller.filtered:
        p.filtered, p.wc, p.q_meas0 = True, float(controller.wc), np.asarray(controller.q_meas0, dtype=float)
    if controller.torque_limit is not None:
        p.limit = _per_joint(controller.torque_limit.limit, nv)
        p.limit_tanh = int(controller.torque_limit.form == "tanh")
    steps, sines = [], []
    for d in controller.disturbances:
        if type(d) is StepDisturbance:
            steps.append(d)
        elif type(d) is SineDisturbance:
            sines.append(d)
        elif type(d) is NoiseDisturbance:
            if p.disturbance_noise.re.size:
                raise NativeUnsupported("more than one noise disturbance")
            p.disturbance_noise = _noise(d.noise.signal(nv, STREAMS["disturbance"]))
        else:
            raise NativeUnsupported(f"disturbance {type(d).__name__} is not compiled")
    p.step_torque = [_per_joint(d.torque, nv) for d in steps]
    p.step_t_on = [float(d.t_on) for d in steps]
    p.step_rise = [float(d.rise_time) for d in steps]
    p.sine_amplitude = [_per_joint(d.amplitude, nv) for d in sines]
    p.sine_frequency = [float(d.frequency) for d in sines]
    p.sine_phase = [float(d.phase) for d in sines]
    return p


def pack(robot, controller, trajectory, friction, options, x0, t_log, windows):
    """A ``_native.RunSpec`` for one run; raises :class:`NativeUnsupported`."""
    if _native is None:
        raise NativeUnsupported(f"the compiled module did not load ({_IMPORT_ERROR})")
    if options.method != "Radau":
        raise NativeUnsupported(f"method {options.method!r} is a scipy solver (the native engine integrates "
                                f"with {options.native_integrator})")
    if not options.analytic_jacobian:
        raise NativeUnsupported("a finite-difference Jacobian was asked for (analytic_jacobian=False)")
    nv = robot.nv
    spec = _native.RunSpec()
    inner = controller
    if type(controller) is PerturbedController:
        inner = controller.inner
        spec.perturbation = pack_perturbation(controller, nv)
    elif isinstance(controller, PerturbedController):
        raise NativeUnsupported(f"{type(controller).__name__} is written in Python")
    spec.law, reference = pack_law(inner)
    if reference is not None:
        spec.reference = reference
    spec.model = model_text(robot.model)
    spec.friction = pack_friction(friction, nv)
    spec.trajectory = _packed(trajectory, pack_trajectory)
    spec.x0, spec.t_log, spec.windows = np.asarray(x0, dtype=float), np.asarray(t_log, dtype=float), list(windows)
    spec.rtol, spec.atol = float(options.rtol), float(options.atol)
    spec.max_velocity, spec.max_error = float(options.max_velocity), float(options.max_error)
    spec.max_steps = int(options.max_steps)
    spec.zoh_rate = float(options.zoh_rate or 0.0)
    spec.integrator = _native.Integrator[options.native_integrator]
    return spec


def run(spec):
    """Run a packed spec: the raw dict of ``_native.simulate``, with ``failure`` the name of
    its ``_native.Failure`` (``"not_finite"``, ``"velocity"``, ...), None if the run did not fail."""
    out = _native.simulate(spec)
    failure = out["failure"]
    out["failure"] = None if failure is _native.Failure.none else failure.name
    return out
