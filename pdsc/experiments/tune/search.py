"""Gain search: every controller's gains tuned the same way, by Optuna.

:func:`tune` searches the gains of one controller (Kp and Kd per joint; B per
coupled joint for PSC and PDSC; Ks per joint for PSC; optionally the floor
``v_min`` of the position-domain laws) that minimise an :class:`Objective`
over one or more contours, in one :class:`ExecutionModel` (continuous time, or
a controller sampled at ``rate`` Hz behind a zero-order hold, optionally with
measurement noise and encoder quantisation from :mod:`pdsc.sim.perturbations`).
Each trial is a set of closed-loop runs through :func:`pdsc.experiments.case.run_case`,
so it uses whatever engine :func:`pdsc.sim.engine.simulate` runs.

Not to be confused with :mod:`pdsc.control.gain_rule`, the inertia-based rule that gives
another arm its *starting* gains; this module searches from those (or the
paper's) gains.

The search space (:class:`SearchSpace`) is log-uniform: each Kp_i, Kd_i from
``10**-low_decades`` to ``10**high_decades`` times its starting value (with the
defaults three decades below the paper's gains to half a decade above), B and
Ks over fixed absolute ranges. At a sample rate (``ExecutionModel.rate``) each
Kp_i, Kd_i is instead searched as a fraction of its zero-order-hold stability
cap (:mod:`pdsc.control.zoh_limits`; ``SearchSpace.sampled_box``). The first trial is
the starting gains themselves, so a tuning's table always holds the starting
point beside the best one.

**Reading** (constraints). A trial is *feasible* when every run completes
without divergence (:class:`pdsc.sim.engine.SolverOptions` limits), no logged
joint torque exceeds ``Objective.torque_limit`` (a constraint on the commanded
torque, not a saturation), and, when ``Objective.stability`` names conditions
of the theorem (:mod:`pdsc.control.stability`, along the desired motion with the
K = k I it suggests), those hold at every sample (PDSC and PDC-PD only; C3 fails
at every master stop for any gains, so the default set, when enabled, is
C1, C2, C4, C5). An infeasible trial's value is ``PENALTY * (1 + violation)``,
with ``violation`` the sum over the runs of: 2 plus the failing fraction for
failing conditions (the run is not made); 1 plus the unfinished part (on a log
scale of time) for a diverged run; else ``1 - limit / value`` for a torque or a
lag beyond its limit; so that samplers without
constraint handling (CMA-ES) are still led back into the feasible region; TPE
also gets the violation as an Optuna constraint. CMA-ES starts its search at the
centre of the log space (the start itself only for equal decades below and above).

Every trial is stored in Optuna's RDB storage (``optuna.db``, SQLite, in the
output folder) as soon as it finishes. Trials are asked in batches of
``batch_size``, the sampler reseeded for each batch from (seed, number of the
batch's first trial), and evaluated on local processes or a Dask cluster (the
client of :mod:`pdsc.experiments.sweep.driver`). A tuning is therefore a deterministic function of
its settings and seed, whatever the number of workers, and an interrupted one
resumes (``resume=True``) by evaluating the trials it left running, with their
stored parameters, and then asking the next batches exactly as an uninterrupted
tuning would: no finished trial is repeated, and the result is the same.
"""

from __future__ import annotations

import contextlib
import json
import time
import warnings
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from pdsc.control.laws import CONTROLLERS, Gains
from pdsc.control.zoh_limits import ZohLimits
from pdsc.errors import PdscError
from pdsc.experiments.case import prepared_case, run_case
from pdsc.experiments.tune.files import TunedGains
from pdsc.experiments.tune.storage import open_study, storage_errors
from pdsc.experiments.tune.space import STABILITY_CONTROLLERS, SearchSpace, gains_from_params, params_from_gains
from pdsc.experiments.workers.pool import worker_pool
from pdsc.model.kinematics import ee_positions
from pdsc.model.robot import urdf_file
from pdsc.motion.contours import paper_contour
from pdsc.sim.engine import run_span
from pdsc.sim.perturbations import BandLimitedNoise, Measurement, Perturbation, Quantizer
from pdsc.util.files import atomic_write, file_digests, write_json
from pdsc.util.folder import OutputFolder
from pdsc.util.extras import require_extra

__all__ = [
    "PENALTY",
    "OBJECTIVES",
    "SAMPLERS",
    "ExecutionModel",
    "Objective",
    "TrialTask",
    "evaluate",
    "tune",
    "TuneResult",
]

PENALTY = 1000.0
OBJECTIVES = ("mean", "max", "weighted", "pareto")
SAMPLERS = ("tpe", "cmaes", "nsga2")


# ------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class ExecutionModel:
    """How the controller runs: continuous time, or sampled behind a zero-order hold.

    Parameters
    ----------
    rate : float or None
        Sample rate (Hz) of the controller (``SolverOptions.zoh_rate``); None: continuous time.
    noise_sigma : float
        RMS measurement noise on each joint angle (rad), band-limited (:class:`pdsc.sim.perturbations.BandLimitedNoise`).
    noise_bandwidth : float
        Noise bandwidth (Hz).
    encoder_bits : int or None
        Encoder resolution (:meth:`pdsc.sim.perturbations.Quantizer.from_bits`); None: no quantisation.
    seed : int
        Seed of the noise.
    """

    rate: float | None = None
    noise_sigma: float = 0.0
    noise_bandwidth: float = BandLimitedNoise.bandwidth
    encoder_bits: int | None = None
    seed: int = 0

    def __post_init__(self):
        if self.rate is not None and not (np.isfinite(self.rate) and self.rate > 0):
            raise PdscError(f"sample rate {self.rate} Hz must be finite and > 0")
        if not (np.isfinite(self.noise_sigma) and self.noise_sigma >= 0):
            raise PdscError(f"noise sigma {self.noise_sigma} rad must be finite and >= 0")

    @property
    def name(self) -> str:
        """``continuous`` or e.g. ``1000Hz``, with ``+noise``/``+<bits>bit`` when perturbed."""
        name = "continuous" if self.rate is None else f"{self.rate:g}Hz"
        if self.noise_sigma > 0:
            name += f"+noise{self.noise_sigma:g}"
        if self.encoder_bits is not None:
            name += f"+{self.encoder_bits}bit"
        return name

    def solver(self, base):
        return replace(base, zoh_rate=self.rate)

    def perturbation(self) -> Perturbation | None:
        noise = (BandLimitedNoise(self.noise_sigma, self.noise_bandwidth, seed=self.seed)
                 if self.noise_sigma > 0 else None)
        quantizer = None if self.encoder_bits is None else Quantizer.from_bits(self.encoder_bits)
        if noise is None and quantizer is None:
            return None
        return Perturbation(measurement=Measurement(noise, quantizer))

    def to_dict(self) -> dict:
        return {**asdict(self), "name": self.name}


@dataclass(frozen=True)
class Objective:
    """What a trial minimises, and the constraints it must meet.

    Parameters
    ----------
    kind : {"mean", "max", "weighted"}
        ``mean``: the mean over the contours of each run's mean contour error (mm);
        ``max``: the largest contour error of any run (mm); ``weighted``: the mean
        plus ``torque_weight`` times the RMS joint torque over all runs (N m), so
        that gains cannot grow without bound; ``pareto``: two objectives, the
        ``mean`` and the RMS joint torque over all runs (N m), both minimised
        (:mod:`pdsc.experiments.tune.front`).
    torque_weight : float
        mm per N m of RMS torque (``weighted`` only).
    torque_limit : float, sequence or None
        Per-joint limit (N m) on the largest logged |tau|; None: no limit.
    max_lag : float or None
        Limit (m) on the end-effector's largest distance from where the desired
        motion has it at the same time; None: no limit. **Reading**: the contour
        error alone is zero for an arm that stands still on the contour's start
        (and, under master-equidistant sampling, for a master that never
        advances), so a tuned controller must also keep pace with the motion;
        the default 10 mm is about twenty times the lag of the paper's gains.
    stability : tuple of str or None
        Conditions of :mod:`pdsc.control.stability` (e.g. ``("C1", "C2", "C4", "C5")``)
        that must hold along the desired motion (PDSC and PDC-PD; ignored for the
        time-domain laws); None: not checked.
    stability_reading : {"derived", "printed"}
    """

    kind: str = "mean"
    torque_weight: float = 1e-3
    torque_limit: float | tuple | None = None
    max_lag: float | None = 0.01
    stability: tuple | None = None
    stability_reading: str = "derived"

    def __post_init__(self):
        if self.kind not in OBJECTIVES:
            raise PdscError(f"unknown objective {self.kind!r}; choose one of {', '.join(OBJECTIVES)}")
        if not (np.isfinite(self.torque_weight) and self.torque_weight >= 0):
            raise PdscError(f"torque weight {self.torque_weight} must be finite and >= 0")
        if self.torque_limit is not None:
            lim = np.atleast_1d(np.asarray(self.torque_limit, dtype=float))
            if not np.all(lim > 0):
                raise PdscError(f"torque limit {self.torque_limit} N m must be > 0")
            object.__setattr__(self, "torque_limit", tuple(float(x) for x in lim))
        if self.max_lag is not None and not (np.isfinite(self.max_lag) and self.max_lag > 0):
            raise PdscError(f"max lag {self.max_lag} m must be finite and > 0")
        if self.stability is not None:
            from pdsc.control.stability import CONDITIONS
            bad = [c for c in self.stability if c not in CONDITIONS]
            if bad:
                raise PdscError(f"unknown stability condition {bad[0]!r}; choose from {', '.join(CONDITIONS)}")
            object.__setattr__(self, "stability", tuple(self.stability))

    def to_dict(self) -> dict:
        return asdict(self)


# ------------------------------------------------------------------------ one trial
@dataclass(frozen=True)
class TrialTask:
    """Everything one trial needs (picklable: it goes to worker processes)."""

    number: int
    controller: str
    contours: tuple
    config: object  # pdsc.experiments.config.StudyConfig
    gains: Gains
    v_min: float | None
    execution: ExecutionModel
    objective: Objective


def _stability_violation(task, prepared):
    from pdsc.control.stability import conditions_along
    gains = task.gains.with_B(0.0) if task.controller == "PDC-PD" else task.gains
    report, k, _ = conditions_along(prepared.trajectory, gains, "auto", task.objective.stability_reading)
    failing = [c for c in task.objective.stability if not report[c].holds]
    return failing, k


def _unfinished(t_reached, t_end, t_ref=1e-3) -> float:
    """How much of a run is missing, on a log scale of time from ``t_ref``: 1 for a run that
    stops before ``t_ref``, 0 for a whole one. Divergence at 1 kHz comes within milliseconds,
    so a linear fraction would hardly tell 2 ms from 20 ms."""
    if t_end <= t_ref:
        return 1.0 - min(t_reached / t_end, 1.0)
    return float(1.0 - np.clip(np.log(max(t_reached, t_ref) / t_ref) / np.log(t_end / t_ref), 0.0, 1.0))


def evaluate(task: TrialTask) -> dict:
    """Run one trial: every contour, the objective and the constraints; never raises for a failing run.

    Returns
    -------
    dict
        ``value``, ``feasible``, ``violation``, ``reasons`` (why infeasible),
        ``runs`` (per contour: ``status``, ``error``, ``t_reached``, ``t_end``,
        ``contour_error_mean``/``_max`` and ``lag_max`` in mm, ``tau_rms``, ``tau_max`` per joint),
        ``gains`` (the trial's, as a dict), ``wall_time`` and ``t_simulated``.
    """
    from threadpoolctl import threadpool_limits
    # One BLAS thread wherever the trial runs (this process, a spawned one, a Dask
    # worker): the same rounding everywhere, so the same values and the same next trials.
    with threadpool_limits(limits=1):
        return _evaluate(task)


def _evaluate(task: TrialTask) -> dict:
    t0 = time.perf_counter()
    obj = task.objective
    config = replace(task.config, solver=task.execution.solver(task.config.solver))
    if task.v_min is not None:
        config = replace(config, floor=replace(config.floor, v_min=task.v_min))
    perturbation = task.execution.perturbation()
    runs, reasons, violation, taus = {}, [], 0.0, []
    stability_k = None
    for contour in task.contours:
        prepared = replace(prepared_case(config, contour), gains=task.gains)
        if obj.stability and task.controller in STABILITY_CONTROLLERS:
            failing, stability_k = _stability_violation(task, prepared)
            if failing:
                reasons.append(f"{contour}: stability condition(s) {', '.join(failing)} fail along the desired motion")
                violation += 2.0 + len(failing) / len(obj.stability)
                runs[contour] = {"status": "not run", "error": reasons[-1], "t_reached": 0.0}
                continue
        case = run_case(config, contour, task.controller, prepared=prepared, perturbation=perturbation)
        sim = case.simulation
        t_end = float(config.t_end if config.t_end is not None else prepared.trajectory.duration + config.hold)
        t_reached = float(sim.t[-1]) if len(sim.t) else 0.0
        run = {"status": sim.status, "error": case.error, "t_reached": t_reached, "t_end": t_end,
               "wall_time": case.wall_time}
        if len(sim.t):
            plane = prepared.trajectory.task.placement.to_plane
            lag = np.linalg.norm(plane(ee_positions(prepared.robot, sim.theta))
                                 - plane(ee_positions(prepared.robot, sim.theta_d)), axis=1)
            run["lag_max"] = float(lag.max() * 1e3)
        tau = sim.tau[np.all(np.isfinite(sim.tau), axis=1)]
        if len(tau):
            run["tau_rms"] = float(np.sqrt(np.mean(tau ** 2)))
            run["tau_max"] = np.abs(tau).max(axis=0).tolist()
            taus.append(tau)
        if case.error is None and case.metrics is not None:
            ce = case.metrics.contour_error
            run["contour_error_mean"] = float(ce.mean[0] * 1e3)
            run["contour_error_max"] = float(ce.max[0] * 1e3)
        else:
            reasons.append(case.error or f"{contour}: no metrics")
            violation += 1.0 + _unfinished(t_reached, t_end)
            runs[contour] = run
            continue
        # A finished run's excesses each add less than 1: any finished run ranks above any unfinished one.
        if obj.torque_limit is not None and "tau_max" in run:
            limit = np.broadcast_to(np.asarray(obj.torque_limit), (len(run["tau_max"]),))
            ratio = np.asarray(run["tau_max"]) / limit
            if np.any(ratio > 1):
                j = int(ratio.argmax())
                reasons.append(f"{contour}: joint {j + 1} needs {run['tau_max'][j]:.4g} N m, above its limit "
                               f"{limit[j]:g} N m")
                violation += float(1.0 - 1.0 / ratio.max())
        if obj.max_lag is not None and run.get("lag_max", 0.0) > obj.max_lag * 1e3:
            reasons.append(f"{contour}: the end effector lags up to {run['lag_max']:.4g} mm behind the desired "
                           f"motion (limit {obj.max_lag * 1e3:g} mm)")
            violation += float(1.0 - obj.max_lag * 1e3 / run["lag_max"])
        runs[contour] = run
    feasible = not reasons
    if feasible:
        means = [r["contour_error_mean"] for r in runs.values()]
        if obj.kind == "max":
            value = max(r["contour_error_max"] for r in runs.values())
        else:
            value = float(np.mean(means))
            if obj.kind == "weighted":
                value += obj.torque_weight * float(np.sqrt(np.mean(np.concatenate(taus) ** 2)))
    else:
        value = PENALTY * (1.0 + violation)
    torque = ({"rms": float(np.sqrt(np.mean(np.concatenate(taus) ** 2))),
               "peak": float(max(np.abs(t).max() for t in taus))} if taus else {"rms": None, "peak": None})
    values = [float(value)] if obj.kind != "pareto" else [float(value), torque["rms"] if feasible else float(value)]
    return {"number": task.number, "value": float(value), "values": values, "torque": torque,
            "feasible": feasible, "violation": float(violation),
            "reasons": reasons, "runs": runs, "stability_K": stability_k, "gains": task.gains.to_dict(),
            "wall_time": time.perf_counter() - t0,
            "t_simulated": float(sum(r.get("t_reached", 0.0) for r in runs.values()))}


# ------------------------------------------------------------------------ where trials run
class _Runner:
    """Evaluates batches of trials: in this process, on local processes, or on a Dask cluster."""

    def __init__(self, workers=1, scheduler=None):
        self.pool = self.client = None
        if scheduler:
            from pdsc.experiments.workers.cluster import _connect
            self.client = _connect(scheduler)
        elif workers > 1:
            # Spawned, not forked: a forked worker would inherit the Optuna storage's connections.
            self.pool = worker_pool(workers, start_method="spawn")

    def run(self, tasks):
        """Yield each task's record as it finishes."""
        if self.client is not None:
            from dask.distributed import as_completed as dask_completed
            futures = [self.client.submit(evaluate, t, pure=False) for t in tasks]
            try:
                for fut in dask_completed(futures):
                    yield fut.result()
            except BaseException:
                self.client.cancel(futures)
                raise
        elif self.pool is not None:
            futures = [self.pool.submit(evaluate, t) for t in tasks]
            try:
                for fut in as_completed(futures):
                    yield fut.result()
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
        else:
            for t in tasks:
                yield evaluate(t)

    def close(self):
        if self.pool is not None:
            # Trials still running are stopped, not awaited: they stay RUNNING in the
            # storage and are evaluated again, with their parameters, on resume.
            from pdsc.experiments.workers.local import stop_pool
            stop_pool(self.pool, join_timeout=None)
        if self.client is not None:
            self.client.close()


# ------------------------------------------------------------------------ the search
def _batch_seed(seed, first_number) -> int:
    return int(np.random.SeedSequence([int(seed), int(first_number)]).generate_state(1)[0])


def _sampler(settings, seed):
    import optuna
    if settings["sampler"] == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=settings["population"])
    if settings["sampler"] == "cmaes":
        # CMA-ES starts at the centre of the (log) space, start * 10**((high - low) / 2).
        return optuna.samplers.CmaEsSampler(seed=seed, n_startup_trials=0, warn_independent_sampling=False)
    return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=settings["startup_trials"],
                                      constant_liar=True)


def _store(study, trial_number, record, constrained):
    """Record a finished trial: its measurements as user attributes, its violation as Optuna's constraint."""
    import optuna
    trial_id = study._storage.get_trial_id_from_study_id_trial_number(study._study_id, trial_number)
    trial = optuna.trial.Trial(study, trial_id)
    for key in ("feasible", "violation", "reasons", "runs", "gains", "wall_time", "t_simulated", "stability_K",
                "torque"):
        trial.set_user_attr(key, record[key])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if constrained:
            trial.set_constraint("violation", record["violation"])
        study.tell(trial, record["values"] if len(study.directions) > 1 else record["value"])


def _settings(controller, contours, config, execution, objective, space, sampler, seed, batch_size,
              startup_trials, start, start_v_min, zoh) -> dict:
    """The settings that make a tuning what it is; a resume must match them. ``inputs``: the
    files the trials read (the URDF) with their SHA-256; a resume on changed files starts again."""
    return json.loads(json.dumps({
        "controller": controller, "contours": list(contours), "execution": execution.to_dict(),
        "objective": objective.to_dict(), "space": space.to_dict(), "sampler": sampler, "seed": int(seed),
        "batch_size": int(batch_size), "startup_trials": int(startup_trials), "start": start.to_dict(),
        "start_v_min": start_v_min, "zoh_limits": zoh.to_dict() if zoh else None,
        "population": int(max(batch_size, startup_trials)) if sampler == "nsga2" else None,
        "readings": config.readings(), "inputs": file_digests({"urdf": urdf_file(config.urdf)})}, default=str))


def tune(controller, contours=("zigzag",), *, config=None, execution=ExecutionModel(), objective=Objective(),
         space=SearchSpace(), sampler="tpe", n_trials=50, seed=0, batch_size=4, startup_trials=None, start=None,
         out=None, resume=False, workers=1, scheduler=None, progress=None) -> "TuneResult":
    """Search the gains of ``controller`` that minimise ``objective`` over ``contours``.

    Parameters
    ----------
    controller : str
        One of :data:`pdsc.control.laws.CONTROLLERS`.
    contours : sequence of str
        Paper contours run in each trial (their runs are cut at ``config.t_end``).
    config : pdsc.experiments.config.StudyConfig, optional
        Arm, readings and solver of the runs (default: the paper's set-up).
    execution : ExecutionModel
        Continuous time (default) or sampled at ``execution.rate`` Hz.
    objective : Objective or str
        What is minimised; a string is :class:`Objective`'s ``kind`` with its other defaults.
    space : SearchSpace
    sampler : {"tpe", "cmaes", "nsga2"}
        Optuna's TPE (multivariate, with the violation as constraint; its multi-objective
        form for ``objective.kind == "pareto"``), CMA-ES (one objective), or NSGA-II
        (the violation as constraint; a population of ``max(batch_size, startup_trials)``).
    n_trials : int
        The budget: completed trials in total, the starting gains' trial included
        (a resumed tuning counts the trials it finds stored).
    seed : int
    batch_size : int
        Trials asked at once and evaluated in parallel; the result depends on it,
        not on ``workers``.
    startup_trials : int, optional
        TPE's random trials before it models (default 10; not tied to ``n_trials``, so that a
        tuning resumed with a larger budget goes on as one started with it).
    start : pdsc.control.laws.Gains, optional
        Starting gains, the first trial and the centre of the search space (default:
        the study's gains for the first contour: the paper's on the paper's arm,
        :mod:`pdsc.control.gain_rule`'s rule on another).
    out : path, optional
        Folder of the Optuna storage (``optuna.db``); None: in memory (no resume).
    resume : bool
        Continue the tuning stored in ``out``; without it a stored tuning is an error.
    workers : int
        Local worker processes (1: in this process).
    scheduler : str, optional
        Address of a Dask scheduler (its workers need pdsc installed).
    progress : callable, optional
        ``progress(done, total, record)`` after each finished trial.

    Returns
    -------
    TuneResult
    """
    require_extra("tune", "optuna", "pyarrow", *(("cmaes",) if sampler == "cmaes" else ()), feature="tuning")
    from pdsc.experiments.config import StudyConfig

    contours = _checked_arguments(controller, contours, sampler, n_trials, batch_size, workers, resume, out)
    if isinstance(objective, str):       # its kind, as pdsc tune --objective KIND
        objective = Objective(objective)
    if objective.kind == "pareto" and sampler == "cmaes":
        raise PdscError("the cmaes sampler has one objective; a Pareto tuning needs nsga2 or tpe")
    config = config or StudyConfig()
    if execution.rate is not None:
        # The sample rate's range on each contour (run_span), before the first trial.
        for c in contours:
            contour = paper_contour(c)
            run_span(contour.duration, execution.solver(config.solver), config.t_end, config.hold,
                     segments=[seg.duration for seg in contour.segments])
    first = prepared_case(config, contours[0])
    start = start or first.gains
    start.check_size(first.robot.nv)
    start_v_min = config.floor.v_min
    zoh = None
    if execution.rate is not None and space.sampled_box == "zoh":
        zoh = ZohLimits.along(execution.rate, controller, first.robot,
                              [prepared_case(config, c).trajectory for c in contours], start_v_min)
    dists = space.distributions(controller, start, first.robot.slaves, zoh)
    startup_trials = startup_trials or 10
    settings = _settings(controller, contours, config, execution, objective, space, sampler, seed, batch_size,
                         startup_trials, start, start_v_min, zoh)
    name = f"{controller} on {'+'.join(contours)}, {execution.name}"
    with contextlib.ExitStack() as stack:
        if out is not None:
            stack.enter_context(OutputFolder(out, "pdsc tune", manifest=False))
            stack.enter_context(storage_errors(Path(out) / "optuna.db"))
        return _tune(name, out, resume, settings, start, dists, start_v_min, zoh, controller, contours, config,
                     execution, objective, n_trials, seed, batch_size, workers, scheduler, progress)


def _tune(name, out, resume, settings, start, dists, start_v_min, zoh, controller, contours, config, execution,
          objective, n_trials, seed, batch_size, workers, scheduler, progress):
    """:func:`tune` once its settings are made (and its folder locked)."""
    study = open_study(name, out, resume, settings, params_from_gains(start, dists, start_v_min, zoh),
                       2 if objective.kind == "pareto" else 1)

    def task_of(trial_number, params):
        gains = gains_from_params(params, start, zoh)
        return TrialTask(trial_number, controller, contours, config, gains, params.get("v_min"), execution,
                         objective)

    t0 = time.perf_counter()
    _search(study, settings, dists, task_of, int(n_trials), seed, batch_size, _Runner(int(workers), scheduler),
            progress)
    return TuneResult.from_study(study, start, time.perf_counter() - t0)


def _checked_arguments(controller, contours, sampler, n_trials, batch_size, workers, resume, out) -> tuple:
    """The contours of a tuning as a tuple, once every argument of :func:`tune` is checked."""
    if controller not in CONTROLLERS:
        raise PdscError(f"unknown controller {controller!r}; choose from {', '.join(CONTROLLERS)}")
    if sampler not in SAMPLERS:
        raise PdscError(f"unknown sampler {sampler!r}; choose from {', '.join(SAMPLERS)}")
    contours = tuple(contours)
    if not contours:
        raise PdscError("give at least one contour to tune on")
    for c in contours:
        paper_contour(c)
    if int(n_trials) < 1 or int(batch_size) < 1 or int(workers) < 1:
        raise PdscError(f"n_trials ({n_trials}), batch_size ({batch_size}) and workers ({workers}) must be >= 1")
    if resume and out is None:
        raise PdscError("resume needs the output folder that holds the tuning's storage (out=...)")
    return contours


def _search(study, settings, dists, task_of, total, seed, batch_size, runner, progress):
    """Ask, evaluate (on ``runner``) and tell batches of trials until ``total`` are complete."""
    import optuna
    from optuna.trial import TrialState

    def n_complete():
        return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    try:
        # Trials an interrupted tuning left running: evaluated with their stored parameters.
        pending = [(t.number, t.params) for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))]
        while True:
            if not pending:
                remaining = total - n_complete()
                if remaining <= 0:
                    break
                first_number = len(study.get_trials(deepcopy=False))
                study.sampler = _sampler(settings, _batch_seed(seed, first_number))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                    # The starting gains of a sampled box lie outside it, by design (SearchSpace).
                    warnings.filterwarnings("ignore", "Fixed parameter .* is out of range")
                    asked = [study.ask(dists) for _ in range(min(int(batch_size), remaining))]
                pending = [(t.number, t.params) for t in asked]
            for record in runner.run([task_of(n, p) for n, p in pending]):
                _store(study, record["number"], record, constrained=settings["sampler"] in ("tpe", "nsga2"))
                if progress:
                    progress(n_complete(), total, record)
            pending = []
    finally:
        runner.close()


# ------------------------------------------------------------------------ the result
@dataclass
class TuneResult:
    """A finished (or interrupted and then finished) tuning.

    Attributes
    ----------
    study : optuna.Study
    settings : dict
        Controller, contours, execution, objective, space, sampler, seed, start.
    start_gains, best_gains : pdsc.control.laws.Gains
    start_v_min, best_v_min : float
    start_value, best_value : float
        Objective of the starting gains (trial 0) and of the best feasible trial (nan if none).
    best_trial : optuna.trial.FrozenTrial or None
    wall_time : float
        Of the last call of :func:`tune`.
    """

    study: object
    settings: dict
    start_gains: Gains
    best_gains: Gains | None
    start_v_min: float
    best_v_min: float | None
    start_value: float
    best_value: float
    start_trial: object
    best_trial: object
    wall_time: float

    @classmethod
    def from_study(cls, study, start: Gains, wall_time=float("nan")) -> "TuneResult":
        from optuna.trial import TrialState
        settings = study.user_attrs["settings"]
        done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        start_trial = next((t for t in done if t.user_attrs.get("start")), None)
        feasible = [t for t in done if t.user_attrs.get("feasible")]
        best = min(feasible, key=lambda t: (t.values[0], t.number)) if feasible else None
        v0 = settings["start_v_min"]
        zoh = ZohLimits.from_dict(settings["zoh_limits"]) if settings.get("zoh_limits") else None
        return cls(study, settings, start, gains_from_params(best.params, start, zoh) if best else None, v0,
                   best.params.get("v_min", v0) if best else None,
                   start_trial.values[0] if start_trial else float("nan"), best.values[0] if best else float("nan"),
                   start_trial, best, wall_time)

    @property
    def controller(self) -> str:
        return self.settings["controller"]

    @property
    def n_trials(self) -> int:
        from optuna.trial import TrialState
        return len(self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    def to_frame(self):
        """One row per trial: number, state, value, feasible, parameters, per-contour errors and status."""
        import pandas as pd
        rows = []
        for t in self.study.get_trials(deepcopy=False):
            torque = t.user_attrs.get("torque") or {}
            row = {"number": t.number, "state": t.state.name, "value": t.values[0] if t.values else None,
                   "torque_rms": torque.get("rms"), "torque_peak": torque.get("peak"),
                   "feasible": t.user_attrs.get("feasible"), "violation": t.user_attrs.get("violation"),
                   "start": bool(t.user_attrs.get("start", False)), "wall_time": t.user_attrs.get("wall_time"),
                   "t_simulated": t.user_attrs.get("t_simulated")}
            row.update(t.params)
            # The gains the trial ran with, where the parameters are fractions of caps (sampled box).
            for name, values in (t.user_attrs.get("gains") or {}).items():
                for j, v in enumerate(values):
                    if f"{name}{j + 1}_rel" in t.params:
                        row[f"{name}{j + 1}"] = v
            for contour, run in (t.user_attrs.get("runs") or {}).items():
                for key in ("status", "t_reached", "contour_error_mean", "contour_error_max", "lag_max", "tau_rms"):
                    row[f"{contour}_{key}"] = run.get(key)
            row["reasons"] = "; ".join(t.user_attrs.get("reasons") or [])
            rows.append(row)
        return pd.DataFrame(rows)

    def entry(self) -> dict:
        """This tuning's record in a tuned-gains file (:class:`TunedGains`)."""
        s = self.settings
        kinds = sorted({paper_contour(c).kind for c in s["contours"]})
        best = self.best_trial
        return {"controller": self.controller, "kinds": kinds, "contours": s["contours"],
                "execution": s["execution"], "objective": s["objective"], "sampler": s["sampler"],
                "seed": s["seed"], "n_trials": self.n_trials, "batch_size": s["batch_size"],
                "start": {"gains": self.start_gains.to_dict(), "v_min": self.start_v_min, "value": self.start_value,
                          "runs": self.start_trial.user_attrs.get("runs") if self.start_trial else None},
                "best": None if best is None else {
                    "gains": self.best_gains.to_dict(), "v_min": self.best_v_min, "value": self.best_value,
                    "trial": best.number, "runs": best.user_attrs.get("runs")}}

    def summary(self) -> str:
        s = self.settings
        head = (f"{self.controller} on {', '.join(s['contours'])} ({s['execution']['name']}), objective "
                f"{s['objective']['kind']}, {s['sampler']} seed {s['seed']}: {self.n_trials} trials")
        start = "start (trial 0): " + (f"{self.start_value:.4g}" if self.start_trial and
                                       self.start_trial.user_attrs.get("feasible") else
                                       "infeasible: " + "; ".join(self.start_trial.user_attrs.get("reasons", []))
                                       if self.start_trial else "not run")
        if self.best_trial is None:
            return f"{head}\n  {start}\n  no feasible trial"
        g = self.best_gains
        lines = [head, f"  {start}", f"  best (trial {self.best_trial.number}): {self.best_value:.4g}",
                 "  Kp " + _vec(g.Kp) + "  Kd " + _vec(g.Kd)]
        if self.controller in ("PSC", "PDSC"):
            lines.append("  B  " + _vec(g.B) + ("  Ks " + _vec(g.Ks) if self.controller == "PSC" else ""))
        if "v_min" in self.best_trial.params:
            lines.append(f"  v_min {self.best_v_min:.4g} rad/s")
        return "\n".join(lines)

    def plot(self):
        """Optimisation history (Optuna's figure; infeasible trials at their penalty, log scale)."""
        import optuna
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            ax = optuna.visualization.matplotlib.plot_optimization_history(self.study)
        ax.set_yscale("log")
        ax.set_title(f"{self.controller}: optimisation history (values >= {PENALTY:g} are infeasible)")
        return ax

    def plot_importance(self):
        """Parameter importance over the feasible trials (Optuna's PED-ANOVA evaluator; needs no scikit-learn)."""
        import optuna
        from optuna.importance import PedAnovaImportanceEvaluator
        with warnings.catch_warnings():
            # Optuna's notes that the target is minimised and, with few trials, that the
            # quantiles coincide (then the importances are equal, as the figure shows).
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            warnings.simplefilter("ignore", UserWarning)
            ax = optuna.visualization.matplotlib.plot_param_importances(
                self.study, evaluator=PedAnovaImportanceEvaluator(),
                target=lambda t: t.value if t.user_attrs.get("feasible") else PENALTY,
                target_name=f"objective (infeasible at {PENALTY:g})")
        ax.set_title(f"{self.controller}: parameter importance (PED-ANOVA)")
        return ax

    def write(self, out, figures=True, entry=None, extra=None) -> list:
        """``gains.json`` (with ``entry``, default :meth:`entry`), ``trials.csv``, ``trials.parquet``,
        ``tune.json`` and ``figures/`` (and what ``extra(folder)`` writes), each written whole or not
        at all, in ``out`` (locked meanwhile; files of an earlier write there not written again are
        removed, :class:`~pdsc.util.folder.OutputFolder`); returns notes."""
        with OutputFolder(out, "pdsc tune") as folder:
            notes = self._write(folder, figures, entry or self.entry())
            if extra is not None:
                extra(folder)
            return notes

    def _write(self, folder, figures, entry) -> list:
        import matplotlib.pyplot as plt
        notes = []
        TunedGains([entry]).save(folder.path("gains.json"))
        frame = self.to_frame()
        with atomic_write(folder.path("trials.csv"), "w", newline="") as fh:
            frame.to_csv(fh, index=False)
        try:
            import pyarrow  # noqa: F401  (to_parquet's engine)
        except ImportError as exc:
            notes.append(f"trials.parquet not written: {exc}")
        else:
            with atomic_write(folder.path("trials.parquet"), "wb") as fh:
                frame.to_parquet(fh, index=False)
        write_json(folder.path("tune.json"), {"settings": self.settings, "entry": entry,
                                              "wall_time_last_call_s": self.wall_time}, indent=1, default=str)
        for fname, draw in (("history.png", self.plot), ("importance.png", self.plot_importance))[:2 * figures]:
            try:
                ax = draw()
                ax.figure.tight_layout()
                with atomic_write(folder.path(f"figures/{fname}"), "wb") as fh:
                    ax.figure.savefig(fh, format="png", dpi=110)
                plt.close(ax.figure)
            except (ValueError, RuntimeError, ZeroDivisionError) as exc:
                notes.append(f"figures/{fname} not drawn: {exc}")
        return notes


def _vec(v):
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
