"""Simulating the closed loop (:class:`pdsc.sim.closed_loop.ClosedLoop`): :func:`simulate`.

The loop is integrated in continuous time with a stiff solver (Radau by default: with the
paper's gains the closed-loop eigenvalues reach 1e5..1e7 1/s) fed the analytic
Jacobian: Pinocchio's ``computeABADerivatives`` plus the controller's and the
friction's own partial derivatives. The solver is stepped by hand so that the
1 kHz log grows during the run (observers, e.g. a live viewer, see it), and a
run that diverges or stalls stops with a :class:`~pdsc.errors.SimulationError`
carrying what was logged.

An optional zero-order-hold mode samples the controller at a fixed rate, to
show why a 1 kHz ZOH controller with these gains is unstable.

This module's loop is the *Python engine*: the readable reference, and the engine
of any controller written in Python. :func:`simulate` runs the same loop compiled
(the *native engine*, :mod:`pdsc.sim.native`) by default.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pdsc.sim import native
from pdsc.sim.closed_loop import ClosedLoop
from pdsc.errors import PdscError, SimulationError, keyword, setting
from pdsc.model.friction import StribeckFriction
from pdsc.model.kinematics import ee_positions
from pdsc.util import compiled
from pdsc.util.files import atomic_write
from pdsc.util.validation import check_choice, check_number, nonnegative, optional, positive

__all__ = [
    "SOLVERS",
    "ENGINES",
    "NATIVE_INTEGRATORS",
    "NATIVE_LOG_CHUNK",
    "MAX_LOG_BYTES",
    "run_span",
    "SolverOptions",
    "SimulationResult",
    "simulate",
]

#: The scipy solvers of the Python engine (``scipy.integrate``, imported by the engine that uses it).
SOLVERS = ("Radau", "BDF", "LSODA")
ENGINES = ("native", "python")
#: The integrators of the native engine: the members of the bound enum ``pdsc._native.Integrator``
#: (empty without the compiled module, whose engine then does not run).
NATIVE_INTEGRATORS = tuple(compiled.native.Integrator.__members__) if compiled.has("Integrator") else ()
#: Samples per ``on_log`` call of the native engine.
NATIVE_LOG_CHUNK = 50
#: The most memory (bytes) a run's log (states and torques at the log rate) may take.
MAX_LOG_BYTES = 2 * 2**30


@dataclass(frozen=True)
class SolverOptions:
    """Integration and logging settings.

    Parameters
    ----------
    method : {"Radau", "BDF", "LSODA"}
        The scipy solver of the Python engine. The native engine replaces Radau
        (by ``native_integrator``); another method runs on the Python engine, and
        the result's ``stats`` say so.
    rtol, atol : float
        Solver tolerances. The default is chosen so that every reported statistic
        changes by less than 0.5 % when both are tightened 100x (a test checks this).
    log_rate : float
        Logging rate in Hz (the paper reports at 1000 Hz).
    analytic_jacobian : bool
        Give the solver the analytic Jacobian (else it differences the right-hand side).
    max_velocity : float
        A joint speed (rad/s) above which the run is declared diverged.
    max_error : float
        A joint tracking error (rad) above which the run is declared diverged.
    max_steps : int
        Solver steps after which the run is declared stalled.
    zoh_rate : float or None
        If given, the controller's torque is sampled at this rate (Hz) and held
        between samples (zero-order hold) instead of acting in continuous time. A
        controller's internal state (PSC's integral coupling) keeps integrating
        continuously between samples: the hold is of the torque only.
    engine : {"native", "python"}
        ``"native"``: the compiled closed loop (:mod:`pdsc.sim.native`); ``"python"``:
        this module's scipy loop, the readable reference and the engine of a
        controller written in Python (a run the native engine does not reproduce
        falls back to it, see :func:`simulate`).
    native_integrator : {"radau5", "rosenbrock4"}
        The native engine's integrator: ``"radau5"``, scipy's Radau (Hairer's
        RADAU5) ported to C++, the default because it takes far fewer steps
        (``benchmarks/bench_engines.py``, ``docs/performance.md``), or Boost.Odeint's ``"rosenbrock4"``.
    """

    method: str = "Radau"
    rtol: float = 1e-6
    atol: float = 1e-8
    log_rate: float = 1000.0
    analytic_jacobian: bool = True
    max_velocity: float = 100.0
    max_error: float = 1.0
    max_steps: int = 2_000_000
    zoh_rate: float | None = None
    engine: str = "native"
    native_integrator: str = "radau5"

    def __post_init__(self):
        check_choice("solver", self.method, SOLVERS)
        for name in ("rtol", "atol", "log_rate", "max_velocity", "max_error"):
            object.__setattr__(self, name, positive(f"solver option {name}", getattr(self, name)))
        object.__setattr__(self, "max_steps", check_number("solver option max_steps", self.max_steps, low=1,
                                                           integer=True))
        object.__setattr__(self, "zoh_rate", optional(positive, "solver option zoh_rate", self.zoh_rate))
        check_choice("engine", self.engine, ENGINES)
        if NATIVE_INTEGRATORS:
            check_choice("native integrator", self.native_integrator, NATIVE_INTEGRATORS)

    def tightened(self, factor=100.0) -> "SolverOptions":
        return replace(self, rtol=self.rtol / factor, atol=self.atol / factor)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class SimulationResult:
    """What a run logged, at the log rate.

    Attributes
    ----------
    t : (N,) times; theta, theta_dot, tau : (N, nv); z : (N, n_internal)
    theta_d, theta_dot_d : (N, nv), the desired joint motion at the same times
    controller : str; status : {"ok", "diverged", "stalled"}; message : str
    stats : dict of solver counters and wall time
    """

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    tau: np.ndarray
    z: np.ndarray
    theta_d: np.ndarray
    theta_dot_d: np.ndarray
    controller: str
    contour: str
    status: str = "ok"
    message: str = ""
    stats: dict = field(default_factory=dict)

    @property
    def tracking_error(self):
        """e(t) = theta_d(t) - theta(t), (N, nv)."""
        return self.theta_d - self.theta

    def to_frame(self):
        """A pandas DataFrame, one row per logged sample."""
        import pandas as pd
        nv = self.theta.shape[1]
        cols = {"t": self.t}
        for name, arr in (("theta", self.theta), ("theta_dot", self.theta_dot), ("tau", self.tau),
                          ("theta_d", self.theta_d), ("e", self.tracking_error)):
            for j in range(nv):
                cols[f"{name}{j + 1}"] = arr[:, j]
        return pd.DataFrame(cols)

    def save_npz(self, path):
        """The log as an uncompressed ``.npz`` at ``path`` (``.npz`` added if missing), written
        whole or not at all (:func:`pdsc.util.files.atomic_write`); returns the path."""
        # Uncompressed: the doubles of a log deflate by about 13 % at zlib's cost of 25x
        # the time to write them (0.05 s against 0.002 s for a 4,000-sample 3-joint run).
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        with atomic_write(path, "wb") as fh:
            np.savez(fh, t=self.t, theta=self.theta, theta_dot=self.theta_dot, tau=self.tau, z=self.z,
                     theta_d=self.theta_d, theta_dot_d=self.theta_dot_d, controller=self.controller,
                     contour=self.contour, status=self.status, message=self.message)
        return path

    def plot(self, ax=None):
        """Joint tracking errors over time."""
        import matplotlib.pyplot as plt
        if ax is None:
            _, ax = plt.subplots(figsize=(7, 3))
        for j in range(self.theta.shape[1]):
            ax.plot(self.t, self.tracking_error[:, j], label=f"e{j + 1}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("tracking error [rad]")
        ax.set_title(f"{self.controller} on {self.contour}")
        ax.legend()
        return ax


def _divergence(robot, trajectory, options, t, x):
    """Why the state ``x`` at ``t`` counts as diverged (None if it does not): the message."""
    nv = robot.nv
    th, thd = x[:nv], x[nv:2 * nv]
    if not np.all(np.isfinite(x)):
        return f"the state is not finite at t = {t:.6f} s"
    if np.abs(thd).max() > options.max_velocity:
        j = int(np.abs(thd).argmax())
        return (f"joint {robot.joint_names[j]!r} reached {thd[j]:.3g} rad/s at t = {t:.6f} s "
                f"(limit {options.max_velocity:g}); state theta = {np.array2string(th, precision=5)}")
    err = trajectory.at(t)[0] - th
    if np.abs(err).max() > options.max_error:
        j = int(np.abs(err).argmax())
        return (f"joint {robot.joint_names[j]!r} is {err[j]:.3g} rad off its desired angle at t = {t:.6f} s "
                f"(limit {options.max_error:g}); state theta = {np.array2string(th, precision=5)}")
    return None


def _stalled(t, theta, why):
    return f"the solver stopped at t = {t:.6f} s: {why}; state theta = {np.array2string(theta, precision=5)}"


def run_span(duration, options, t_end=None, hold=0.0, n_logged_values=1, segments=None) -> float:
    """The time a run lasts, refused unless it means something; raises :class:`PdscError`.

    A run follows the contour (``duration`` s) and then, if ``hold`` > 0, holds its
    end for ``hold`` s more; ``t_end`` cuts it earlier. A ``t_end`` past the contour's
    end is refused unless a hold covers it, and a run must log at least one step
    after its start (``t_end >= 1 / log_rate``). Two budgets are checked before
    anything is allocated: the log (``n_logged_values`` floats per sample) within
    :data:`MAX_LOG_BYTES`, and, under a zero-order hold, the samples within
    ``options.max_steps`` (each takes at least one solver step).

    **Reading** (the lowest sample rate): a zero-order hold is refused when it holds a
    torque longer than the run or than the contour's shortest segment, i.e. unless
    ``zoh_rate >= 1 / min(t_end, T_k)``. Each segment starts and ends at rest (the
    quintic timing law), so a controller that samples less than once per segment
    acts on none of the segment's motion, and a run shorter than one sample period
    applies only its first torque: neither is a sampled controller.

    Parameters
    ----------
    duration : float
        The contour's duration (s).
    options : SolverOptions
    t_end : float, optional
    hold : float
        Seconds to hold the contour's end after it (0: none).
    n_logged_values : int
        Floats logged per sample (states and torques).
    segments : sequence of float, optional
        The durations of the contour's segments (s), for the lowest sample rate.

    Returns
    -------
    float
        The run's end time.
    """
    hold = nonnegative(keyword("hold"), hold)
    # Hold and t_end each stay below 1e6 s (11.6 days): past that the time grid loses its resolution.
    check_number(keyword("hold"), hold, high=1e6)
    last = duration + hold
    if t_end is None:
        t_end = last
    else:
        t_end = check_number(keyword("t_end"), t_end, low=0.0, low_open=True, high=1e6)
        if t_end > last + 1e-9:
            what = f"the contour's end ({duration:g} s)" if hold == 0 else f"its end plus the hold ({last:g} s)"
            asked, needed = f"{t_end:g}", f"{t_end - duration:g}"
            raise PdscError(f"{setting(f't_end = {asked}', f'--t-end {asked}')} s is past {what}; to hold the "
                            f"contour's end after it, ask for {setting(f'hold = {needed}', f'--hold {needed}')} s")
    step = 1.0 / options.log_rate
    if t_end < step:
        raise PdscError(f"t_end = {t_end:g} s is shorter than one log step (1 / log_rate = {step:g} s)")
    n_log = t_end * options.log_rate + 1
    if n_log * n_logged_values * 8 > MAX_LOG_BYTES:
        raise PdscError(f"a run of {t_end:g} s logged at {options.log_rate:g} Hz needs "
                        f"{n_log * n_logged_values * 8 / 2**30:.3g} GiB (more than {MAX_LOG_BYTES / 2**30:g} GiB); "
                        f"shorten t_end or lower log_rate")
    if options.zoh_rate is not None:
        _check_lowest_rate(options.zoh_rate, t_end, segments)
    if options.zoh_rate is not None and t_end * options.zoh_rate > options.max_steps:
        raise PdscError(f"zoh_rate = {options.zoh_rate:g} Hz over {t_end:g} s is {t_end * options.zoh_rate:.3g} "
                        f"samples, more than max_steps = {options.max_steps} (each sample takes at least one "
                        f"solver step); lower the rate or raise max_steps")
    return float(t_end)


def _check_lowest_rate(rate, t_end, segments):
    """Refuse a zero-order hold longer than the run or than the shortest segment (:func:`run_span`)."""
    spans = [("the run", t_end)]
    if segments is not None and len(segments):
        k = int(np.argmin(segments))
        spans.append((f"the contour's shortest segment (segment {k + 1})", float(segments[k])))
    what, span = min(spans, key=lambda item: item[1])
    if rate * span < 1.0 - 1e-9:
        name = setting("zoh_rate", "--rate")
        raise PdscError(f"{name} = {rate:g} Hz holds each torque {1.0 / rate:g} s, longer than {what} ({span:g} s): "
                        f"the controller would not act on its motion; use at least {1.0 / span:g} Hz")


def simulate(robot, controller, trajectory, friction=StribeckFriction(), options: SolverOptions = SolverOptions(),
             observers=(), t_end=None, raise_on_failure=True, hold=0.0) -> SimulationResult:
    """Run the closed loop from rest on the desired initial configuration.

    The loop runs on ``options.engine``: ``"native"`` (default, the compiled loop of
    :mod:`pdsc.sim.native`, integrated by ``options.native_integrator``) or ``"python"``
    (this module's scipy loop, ``options.method``). A run the native engine does not
    reproduce, such as a controller written in Python, runs on the Python engine;
    ``stats["engine"]`` says which engine ran and ``stats["engine_reason"]`` why it
    is not the one asked for.

    Parameters
    ----------
    robot : Robot
        The plant (with :class:`pdsc.sim.perturbations.ModelError`, the perturbed one).
    controller : pdsc.control.laws.Controller
    trajectory : pdsc.motion.trajectory.JointTrajectory
        The desired motion (also logged beside the actual one).
    friction : StribeckFriction or NoFriction
    options : SolverOptions
    observers : sequence
        Objects with ``on_start(robot, desired_path_world, label)``,
        ``on_log(t, theta)`` (called with each new chunk of logged samples; the
        native engine hands its log over after the run, :data:`NATIVE_LOG_CHUNK`
        samples at a time) and ``on_finish(t, theta)``.
    t_end : float, optional
        Stop earlier than the contour's end (later only with a ``hold``; :func:`run_span`).
    raise_on_failure : bool
        Raise :class:`SimulationError` (with ``.result``) on divergence or stall;
        otherwise return the partial result with its status set.
    hold : float
        Seconds to hold the contour's end after it (the run then lasts its duration
        plus ``hold``, or ``t_end``).

    Returns
    -------
    SimulationResult
    """
    nv, nz = robot.nv, controller.n_internal
    t_end = run_span(trajectory.duration, options, t_end, hold, 3 * nv + nz,
                     [seg.duration for seg in trajectory.contour.segments])
    th0, _, _ = trajectory.at(0.0)
    x0 = np.concatenate([th0, np.zeros(nv), np.zeros(nz)])
    t_log = np.arange(0.0, t_end + 0.5 / options.log_rate, 1.0 / options.log_rate)
    t_log = t_log[t_log <= t_end + 1e-12]
    # The references are C2 in time within a contour segment but not across (a master
    # reversal switches the lookup): both engines restart the solver at each boundary,
    # and each solver run keeps the lookup's segment of its start (pdsc.motion.reference).
    b = trajectory.contour.boundaries
    windows = [0.0] + [float(x) for x in b[1:-1] if x < t_end] + [t_end]
    for obs in observers:
        obs.on_start(robot, ee_positions(robot, trajectory.sample(np.linspace(0, t_end, 2000))[0]), controller.name)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    engine, reason = options.engine, None
    if engine == "native":
        try:
            spec = native.pack(robot, controller, trajectory, friction, options, x0, t_log, windows)
        except native.NativeUnsupported as exc:
            engine, reason = "python", str(exc)
    if engine == "native":
        X, TAU, status, message, t_last, x_last, stats = _run_native(robot, trajectory, options, spec)
        n = len(X)
        # The compiled run is over before an observer could see it grow: hand the log
        # over in chunks, so that a paced viewer (``realtime``) still plays it live.
        for i in range(0, n, NATIVE_LOG_CHUNK):
            for obs in observers:
                obs.on_log(t_log[i:min(i + NATIVE_LOG_CHUNK, n)], X[i:i + NATIVE_LOG_CHUNK, :nv])
    else:
        X, TAU, status, message, t_last, x_last, stats = _run_python(
            robot, controller, trajectory, friction, options, observers, x0, t_log, windows)
        n = stats.pop("n_logged")
    stats.update(wall_time=time.perf_counter() - wall0, cpu_time=time.process_time() - cpu0, t_end=float(t_last), rtol=options.rtol, atol=options.atol,
                 engine=engine)
    if reason:
        stats["engine_reason"] = reason
    if engine == "python" and not getattr(controller, "analytic_partials", True):
        stats["controller_jacobian"] = "finite differences (central) of the controller's torque"
    if status != "ok":
        message = f"{controller.name} on {trajectory.contour.name}: {message}"
    theta_d, theta_dot_d, _ = trajectory.sample(t_log[:n])
    result = SimulationResult(
        t=t_log[:n], theta=X[:n, :nv], theta_dot=X[:n, nv:2 * nv], tau=TAU[:n], z=X[:n, 2 * nv:],
        theta_d=theta_d, theta_dot_d=theta_dot_d, controller=controller.name, contour=trajectory.contour.name,
        status=status, message=message, stats=stats)
    for obs in observers:
        obs.on_finish(result.t, result.theta)
    if status != "ok" and raise_on_failure:
        raise SimulationError(message, t_last, x_last, result)
    return result


def _run_native(robot, trajectory, options, spec):
    out = native.run(spec)
    nv = robot.nv
    failure, t_f, x_f = out["failure"], out["t_fail"], out["x_fail"]
    status, message = "ok", ""
    if failure in ("not_finite", "velocity", "error"):
        status, message = "diverged", _divergence(robot, trajectory, options, t_f, x_f)
    elif failure == "stalled":
        status, message = "stalled", _stalled(t_f, x_f[:nv], out["solver_message"])
    elif failure == "max_steps":
        status, message = "stalled", f"{out['steps']} solver steps by t = {t_f:.6f} s (max_steps)"
    elif failure == "zoh_failed":
        status, message = "diverged", f"the solver failed at t = {t_f:.6f} s"
    stats = {"steps": out["steps"], "rhs_evaluations": out["rhs_evaluations"],
             "jacobian_evaluations": out["jacobian_evaluations"], "events": out["events"],
             "method": options.native_integrator, "integrator": options.native_integrator}
    return out["X"], out["tau"], status, message, out["t_last"], out["x_last"], stats


def _run_python(robot, controller, trajectory, friction, options, observers, x0, t_log, windows):
    loop = ClosedLoop(robot, controller, friction)
    nv = robot.nv
    t_end = windows[-1]
    X = np.full((len(t_log), len(x0)), np.nan)
    TAU = np.full((len(t_log), nv), np.nan)
    status, message, n_logged, n_steps = "ok", "", 0, 0

    def log_until(t_hi, sol, tau_held=None):
        nonlocal n_logged
        start = n_logged
        while n_logged < len(t_log) and t_log[n_logged] <= t_hi + 1e-12:
            tl = t_log[n_logged]
            x = x0 if n_logged == 0 else sol(tl)
            X[n_logged] = x
            th, thd, z = loop.split(x)
            TAU[n_logged] = tau_held if tau_held is not None else controller.torque(tl, th, thd, z)
            n_logged += 1
        if n_logged > start:
            for obs in observers:
                obs.on_log(t_log[start:n_logged], X[start:n_logged, :nv])

    def check(t, x):
        return _divergence(robot, trajectory, options, t, x)

    # SciPy's integrators are slow to import: they load only for the engine that uses them.
    import scipy.integrate
    from scipy.optimize import brentq

    controller.reset()
    log_until(0.0, None)
    Solver = getattr(scipy.integrate, options.method)
    if options.zoh_rate is None:
        jac = loop.jacobian if options.analytic_jacobian else None
        t, x = 0.0, x0
        for w_end in windows[1:]:
            while status == "ok" and t < w_end - 1e-12:
                g_prev = loop.settle(t, x[:nv])
                solver = Solver(loop.rhs, t, x, w_end, rtol=options.rtol, atol=options.atol, jac=jac)
                switched = False
                while solver.status == "running":
                    msg = solver.step()
                    n_steps += 1
                    if solver.status == "failed":
                        status, message = "stalled", _stalled(solver.t, solver.y[:nv], msg)
                        break
                    sol = solver.dense_output()
                    g = controller.switching_surface(solver.t, solver.y[:nv])
                    if g_prev is not None and g is not None and g >= 0:
                        # A switching surface was crossed inside this step: locate it and
                        # restart there in the new mode, rather than integrating across.
                        t_c = brentq(lambda tt: controller.switching_surface(tt, sol(tt)[:nv]), solver.t_old,
                                     solver.t, xtol=1e-12)
                        x, t = sol(t_c), t_c
                        log_until(t_c, sol)
                        controller.switch(t_c)
                        switched = True
                        break
                    g_prev = g
                    log_until(solver.t, sol)
                    bad = check(solver.t, solver.y)
                    if bad:
                        status, message = "diverged", bad
                        break
                    if n_steps >= options.max_steps:
                        status, message = "stalled", f"{n_steps} solver steps by t = {solver.t:.6f} s (max_steps)"
                        break
                if not switched:
                    t, x = solver.t, solver.y
            if status != "ok":
                break
        x_last, t_last = x, t
    else:
        h = 1.0 / options.zoh_rate
        x, t = x0.copy(), 0.0
        while t < t_end - 1e-12 and status == "ok":
            t_next = min(t + h, t_end)
            th, thd, z = loop.split(x)
            loop.settle(t, th)
            tau = controller.torque(t, th, thd, z)
            solver = Solver(lambda tt, xx: loop.rhs(tt, xx, tau), t, x, t_next, rtol=options.rtol, atol=options.atol,
                            jac=(lambda tt, xx: loop.jacobian(tt, xx, tau)) if options.analytic_jacobian else None)
            while solver.status == "running":
                solver.step()
                n_steps += 1
                log_until(solver.t, solver.dense_output(), tau)
                bad = check(solver.t, solver.y)
                if bad or solver.status == "failed":
                    status, message = "diverged", bad or f"the solver failed at t = {solver.t:.6f} s"
                    break
                if n_steps >= options.max_steps:
                    status, message = "stalled", f"{n_steps} solver steps by t = {solver.t:.6f} s (max_steps)"
                    break
            x, t = solver.y, solver.t
        x_last, t_last = x, t

    stats = {"steps": n_steps, "rhs_evaluations": loop.nfev, "jacobian_evaluations": loop.njev,
             "method": options.method, "integrator": f"scipy {options.method}", "n_logged": n_logged}
    return X, TAU, status, message, t_last, x_last, stats
