"""The paper's simulation study (Sec. 5): contours x controllers on one arm.

:func:`prepare` places a contour for the arm (:mod:`pdsc.motion.placement.search`: the
paper's placement on the paper's arm, a searched one elsewhere), builds the
joint trajectory and position-domain reference and picks the gains (the
paper's on the paper's arm, :mod:`pdsc.control.gain_rule`'s rule on any other).
:func:`run_case` runs one (contour, controller) pair end to end: trajectory,
references, controller, closed loop, metrics. :func:`run_study` runs many,
in parallel over local processes, and :func:`write_outputs` writes the
tables, metadata, figures and time series (see ``pdsc study --help``).
"""

from __future__ import annotations

import collections
import contextlib
import csv
import gc
import json
import os
import platform
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from pdsc import plotting
from pdsc.motion.contours import PAPER_CONTOURS, paper_contour
from pdsc.control.laws import CONTROLLERS, PSC_COUPLINGS, Gains, MasterRateFloor, gain_preset, make_controller
from pdsc.errors import GainError, PdscError, PlacementError, SimulationError
from pdsc.model.friction import StribeckFriction
from pdsc.model.kinematics import TASKS, Task
from pdsc.sim.metrics import compute_metrics
from pdsc.motion.placement.search import PlacementResult, PlacementSearch, check_placement, default_task_kind, place_contour
from pdsc.motion.reference import PositionDomainReference
from pdsc.model.robot import load_robot
from pdsc.sim.engine import SolverOptions, simulate
from pdsc.experiments.workers.pool import START_METHOD, start_workers, worker_pool
from pdsc.motion.trajectory import IKOptions, JointTrajectory
from pdsc.control.gain_rule import GainRule, derive_gains, is_paper_arm, override_gains
from pdsc.util.validation import check_choice, check_number, optional, positive

POSITION_DOMAIN = ("PDC-PD", "PDSC")


@dataclass(frozen=True)
class StudyConfig:
    """Everything a study run depends on; each field is one of the readings or settings.

    Parameters
    ----------
    contours, controllers : tuples of names
    urdf : str or None
        Registry name or URDF path (default: the bundled 3R arm).
    ee_frame : str or None, master : int or str
    gains : dict or None
        Per contour kind ("linear"/"nonlinear"), :class:`pdsc.control.laws.Gains`
        replacing the paper's presets.
    solver : SolverOptions
    friction : StribeckFriction
    floor : MasterRateFloor
        The qd_m -> 0 treatment of the position-domain controllers.
    psc_coupling : {"proportional", "integral"}
    ik : IKOptions
        The elbow branch is ``ik.elbow``.
    lookup_margin : float
        Smooth saturation width of the master lookup (rad).
    pd_sampling : {"master", "time"}
    merge_segments : bool
        Merge consecutive contour segments with the same master direction into one
        position-domain segment (:class:`pdsc.motion.reference.PositionDomainReference`).
    reversal_blend : float
        Duration (s) of the lookup's hand-over between segments at a master
        reversal (**Reading**, :mod:`pdsc.motion.reference`); 0 (default) switches at the instant.
    gravity : bool
        Diagnostic: False runs the plant without gravity (the model's gravity set to
        zero). The controllers are model-free, so only the plant changes; the gains,
        contours and references stay as they are.
    t_end : float or None
        Cut every run at this time (a shortened study, e.g. for tests).
    task : Task
        With ``placement="given"``, the task and placement used as they are.
    jobs : int
        Local worker processes.
    placement : {"auto", "given"}
        ``"auto"`` (default): :func:`pdsc.motion.placement.search.place_contour` searches the largest
        scale and a position at which the contour passes every check; on the paper's
        arm its first candidate is the paper's own placement, which passes, so the
        paper's set-up is unchanged. ``"given"``: ``task`` as it is, checked by
        :func:`pdsc.motion.placement.search.check_placement`.
    placement_search : PlacementSearch
        Settings of the checks and the search (plane, heights, scales, margins).
    task_kind : str or None
        Task kind of the automatic placement; None: ``task.kind`` if ``task`` is not
        the default ``Task()``, else :func:`pdsc.motion.placement.search.default_task_kind`. With
        ``placement="given"`` it replaces ``task.kind``.
    gain_source : {"auto", "paper", "rule"}
        Where the gains come from when ``gains`` has none for the contour kind:
        ``"auto"`` takes the paper's presets on the paper's arm
        (:func:`pdsc.control.gain_rule.is_paper_arm`) and the rule on any other.
    gain_rule : GainRule
        Parameters of the rule (:mod:`pdsc.control.gain_rule`).
    gain_overrides : dict or None
        Gains replaced after the preset or rule, ``{"Kp": ..., "B": ...}``, as in
        :func:`pdsc.control.gain_rule.override_gains`.
    tuned : pdsc.experiments.tune.search.TunedGains or None
        Gains (and ``v_min``) tuned per controller and contour kind, for the
        execution model of ``solver`` (continuous, or ``zoh_rate``); they replace
        every other gain source, and a missing entry is an error.
    strict : bool
        False (default): a contour that the automatic placement cannot fit is
        skipped (:attr:`StudyResults.skipped` says why) and the others run. True:
        the study stops with its :class:`~pdsc.errors.PlacementError`.
    """

    contours: tuple = tuple(PAPER_CONTOURS)
    controllers: tuple = CONTROLLERS
    urdf: str | None = None
    ee_frame: str | None = None
    master: int | str = 0
    gains: dict | None = None
    solver: SolverOptions = field(default_factory=SolverOptions)
    friction: StribeckFriction = field(default_factory=StribeckFriction)
    floor: MasterRateFloor = field(default_factory=MasterRateFloor)
    psc_coupling: str = "proportional"
    ik: IKOptions = field(default_factory=IKOptions)
    lookup_margin: float = 2e-5
    pd_sampling: str = "master"
    merge_segments: bool = True
    reversal_blend: float = 0.0
    gravity: bool = True
    t_end: float | None = None
    task: Task = field(default_factory=Task)
    jobs: int = 1
    placement: str = "auto"
    placement_search: PlacementSearch = field(default_factory=PlacementSearch)
    task_kind: str | None = None
    gain_source: str = "auto"
    gain_rule: GainRule = field(default_factory=GainRule)
    gain_overrides: dict | None = None
    tuned: object | None = None
    strict: bool = False

    def __post_init__(self):
        if not self.contours or not self.controllers:
            raise PdscError("a study needs at least one contour and one controller")
        for c in self.contours:
            if isinstance(c, str):
                check_choice("contour", c, PAPER_CONTOURS)
        for c in self.controllers:
            check_choice("controller", c, CONTROLLERS)
        check_choice("psc_coupling", self.psc_coupling, PSC_COUPLINGS)
        check_choice("pd_sampling", self.pd_sampling, ("master", "time"))
        object.__setattr__(self, "lookup_margin", positive("lookup_margin", self.lookup_margin))
        object.__setattr__(self, "reversal_blend", check_number("reversal_blend", self.reversal_blend, low=0.0))
        object.__setattr__(self, "t_end", optional(positive, "t_end", self.t_end))
        object.__setattr__(self, "jobs", check_number("jobs", self.jobs, low=1, integer=True))
        if self.placement not in ("auto", "given"):
            raise PdscError(f"unknown placement {self.placement!r}; choose 'auto' or 'given'")
        if self.task_kind is not None and self.task_kind not in TASKS:
            raise PdscError(f"unknown task {self.task_kind!r}; choose one of {', '.join(TASKS)}")
        if self.gain_source not in ("auto", "paper", "rule"):
            raise PdscError(f"unknown gain source {self.gain_source!r}; choose 'auto', 'paper' or 'rule'")

    def task_kind_for(self, robot) -> str:
        """The task kind of the automatic placement on ``robot`` (see ``task_kind``)."""
        if self.task_kind is not None:
            return self.task_kind
        return self.task.kind if self.task != Task() else default_task_kind(robot)

    def place(self, robot, contour) -> PlacementResult:
        """The contour placed for ``robot`` as ``placement`` says."""
        if self.placement == "given":
            task = self.task if self.task_kind is None else replace(self.task, kind=self.task_kind)
            return check_placement(robot, contour, task, self.ik, self.placement_search, self.lookup_margin)
        return place_contour(robot, contour, self.task_kind_for(robot), self.placement_search, self.ik,
                             self.lookup_margin)

    def case_gains(self, robot, contour, trajectory) -> tuple:
        """The gains of one contour on ``robot``, and a JSON-able account of where they came from.

        Raises
        ------
        GainError
            For the paper's gains on an arm without 3 joints, or gains of the wrong size.
        """
        if self.gains and contour.kind in self.gains:
            gains, info = self.gains[contour.kind], {"source": "given"}
        else:
            source = self.gain_source
            if source == "auto":
                source = "paper" if is_paper_arm(robot) else "rule"
            if source == "paper":
                if robot.nv != 3:
                    raise GainError(f"the paper's gains are for its 3 joints; {robot.name} has {robot.nv}: use the "
                                    "gain rule (gain_source='rule') or give gains")
                gains, info = gain_preset(contour.kind), {"source": "paper", "preset": contour.kind}
            else:
                derivation = derive_gains(robot, trajectory, contour.kind, self.gain_rule, self.friction)
                gains, info = derivation.gains, derivation.to_dict()
        if self.gain_overrides:
            gains = override_gains(gains, robot, **self.gain_overrides)
            info = {**info, "overrides": {k: (v if isinstance(v, dict) else np.asarray(v).tolist())
                                          for k, v in self.gain_overrides.items()}}
        gains.check_size(robot.nv)
        return gains, {**info, "gains": gains.to_dict()}

    @property
    def execution_name(self) -> str:
        """``continuous``, or e.g. ``1000Hz`` with a zero-order hold: the key of tuned gains."""
        return "continuous" if self.solver.zoh_rate is None else f"{self.solver.zoh_rate:g}Hz"

    def gains_for(self, contour):
        if self.gains and contour.kind in self.gains:
            return self.gains[contour.kind]
        return gain_preset(contour.kind)

    def readings(self) -> dict:
        """The readings and settings, JSON-able, for metadata."""
        return {
            "robot": self.urdf or "planar_3r (bundled urdf/planar_3r.urdf)",
            "master": self.master,
            "ik": {"method": self.ik.method, "elbow_branch": "q2 >= 0" if self.ik.elbow > 0 else "q2 <= 0",
                   "nodes_per_segment": self.ik.nodes_per_segment},
            "friction": self.friction.describe(),
            "master_rate_floor": {"v_min_rad_s": self.floor.v_min, "form": self.floor.form,
                                  "divisor": "max(sigma*qd_m, v_min), sigma = segment direction"},
            "psc_coupling": self.psc_coupling,
            "lookup_margin_rad": self.lookup_margin,
            "pd_sampling": self.pd_sampling,
            "merge_segments": self.merge_segments,
            "reversal_blend_s": self.reversal_blend,
            "gravity": "as in the model" if self.gravity else "off (diagnostic)",
            "solver": self.solver.to_dict(),
            "task": {"kind": self.task.kind, "placement": asdict(self.task.placement)},
            "t_end": self.t_end,
            "placement": {"mode": self.placement, "search": self.placement_search.to_dict()},
            "task_kind": self.task_kind,
            "gain_source": self.gain_source,
            "gain_rule": self.gain_rule.to_dict(),
            "gain_overrides": self.gain_overrides,
            "tuned_gains": None if self.tuned is None else {"file": self.tuned.source,
                                                            "execution": self.execution_name},
            "strict": self.strict,
        }


@dataclass
class CaseResult:
    """One run of a study: the simulation result, its metrics, and its cost."""

    contour: str
    controller: str
    simulation: object
    metrics: object
    wall_time: float
    description: dict
    geometry: object = None
    error: str | None = None
    placement: PlacementResult | None = None
    gains: Gains | None = None
    gain_info: dict | None = None
    stability: dict | None = None
    """For a PDSC run of :func:`run_study`, the theorem along it, computed where the run
    ran: ``{"entry": ..., "run": RunStability, "K": k}`` (:func:`case_stability`)."""


@dataclass(frozen=True)
class PreparedCase:
    """What the runs of one contour share: the arm, the placed contour, its trajectory,
    reference and gains. Unpacks as ``robot, contour, trajectory, reference``."""

    robot: object
    contour: object
    trajectory: JointTrajectory
    reference: PositionDomainReference
    placement: PlacementResult
    gains: Gains
    gain_info: dict

    def __iter__(self):
        return iter((self.robot, self.contour, self.trajectory, self.reference))


def prepare(config: StudyConfig, contour_name, robot=None, placement: PlacementResult | None = None) -> PreparedCase:
    """Place one contour for the arm, then its joint trajectory, position-domain reference and gains.

    Parameters
    ----------
    config : StudyConfig
    contour_name : str or Contour
    robot : Robot, optional
        Default: loaded from ``config``.
    placement : PlacementResult, optional
        A placement found before (e.g. by the parent of worker processes); its
        trajectory is rebuilt if it carries none.
    """
    robot = robot or load_robot(config.urdf, config.ee_frame, config.master)
    contour = paper_contour(contour_name) if isinstance(contour_name, str) else contour_name
    placed = placement or config.place(robot, contour)
    trajectory = placed.trajectory
    if trajectory is None:
        ik = replace(config.ik, theta0=placed.theta0, elbow=placed.elbow or config.ik.elbow)
        trajectory = JointTrajectory(robot, placed.contour, placed.task, ik)
    reference = PositionDomainReference(trajectory, margin=config.lookup_margin,
                                        merge_segments=config.merge_segments, reversal_blend=config.reversal_blend)
    gains, info = config.case_gains(robot, placed.contour, trajectory)
    if not config.gravity:
        # Only the plant loses gravity: placement, trajectory and gains above are the default's.
        robot = robot.copy()
        robot.model.gravity.setZero()
    return PreparedCase(robot, placed.contour, trajectory, reference, placed, gains, info)


def run_case(config: StudyConfig, contour_name, controller_name, observers=(), prepared=None,
             placement: PlacementResult | None = None, perturbation=None) -> CaseResult:
    """Run one (contour, controller) pair; a diverged run is returned with its error, not raised.

    ``prepared`` is a :class:`PreparedCase` (or the tuple ``robot, contour,
    trajectory, reference``, whose gains then come from ``config``); ``placement``
    is passed on to :func:`prepare` when ``prepared`` is not given.
    ``perturbation`` (a :class:`pdsc.sim.perturbations.Perturbation`) perturbs the run,
    e.g. the measurement noise and quantisation of a sampled controller.
    """
    t0 = time.perf_counter()
    prepared = prepared if prepared is not None else prepare(config, contour_name, placement=placement)
    robot, contour, trajectory, reference = prepared
    if isinstance(prepared, PreparedCase):
        gains, gain_info, placed = prepared.gains, prepared.gain_info, prepared.placement
    else:
        (gains, gain_info), placed = config.case_gains(robot, contour, trajectory), None
    floor = config.floor
    if config.tuned is not None:
        gains, v_min, entry = config.tuned.lookup(controller_name, contour.kind, config.execution_name)
        floor = replace(floor, v_min=v_min) if v_min is not None else floor
        gain_info = {"source": "tuned", "file": config.tuned.source, "execution": config.execution_name,
                     "trial": entry["best"].get("trial"), "gains": gains.to_dict(), "v_min": floor.v_min}
    ctrl = make_controller(controller_name, gains, trajectory, reference, floor, config.psc_coupling)
    plant, applied, friction = robot, ctrl, config.friction
    if perturbation is not None:
        plant, applied, friction = perturbation.apply(robot, ctrl, config.friction)
    error = None
    try:
        sim = simulate(plant, applied, trajectory, friction, config.solver, observers, t_end=config.t_end)
    except SimulationError as exc:
        sim, error = exc.result, str(exc)
    pd = controller_name in POSITION_DOMAIN
    metrics = compute_metrics(sim, trajectory, trajectory.task, reference if pd else None,
                              ctrl.sync_over, config.pd_sampling) if len(sim.t) > 1 else None
    return CaseResult(contour.name, controller_name, sim, metrics, time.perf_counter() - t0, ctrl.describe(), contour,
                      error, placed, gains, gain_info)


def _has_stability(case) -> bool:
    return case.controller == "PDSC" and case.simulation is not None and len(case.simulation.t) >= 3


def case_stability(config: StudyConfig, case: CaseResult, prepared: PreparedCase) -> dict:
    """The theorem along one PDSC run, for ``stability.json`` (see :func:`stability_section`).

    Returns ``{"entry": JSON-able dict, "run": RunStability, "K": k}``.
    """
    from pdsc.control.stability import analyse_simulation, conditions_along
    report, k, suggestion = conditions_along(prepared.trajectory, case.gains)
    run = analyse_simulation(case.simulation, prepared.trajectory, prepared.reference, case.gains,
                             config.friction, k)
    entry = {"contour": case.contour, "controller": case.controller, "K": k,
             "K_suggestion": suggestion.reason if suggestion is not None else None,
             "conditions_along_desired": report.to_dict(arrays=False),
             "along_run": run.to_dict(arrays=False)}
    return {"entry": entry, "run": run, "K": k}


def _run_with_stability(config, contour_name, controller_name, prepared, stability, observers=(), runs_dir=None):
    case = run_case(config, contour_name, controller_name, observers, prepared)
    if stability and _has_stability(case):
        case.stability = case_stability(config, case, prepared)
    if runs_dir is not None:
        save_run(case, runs_dir)
    return case


def save_run(case, runs_dir) -> Path:
    """``runs_dir/<contour>_<controller>.npz``: the 1 kHz log of one run (:meth:`SimulationResult.save_npz`)."""
    path = Path(runs_dir) / f"{case.contour}_{case.controller}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    case.simulation.save_npz(path)
    return path


def _prepare_worker(args):
    return _prepare_or_skip(*args)


def _worker(args):
    return _run_with_stability(*args)


def _cost_estimate(prepared, controller_name):
    # Longest first, so that no worker is left alone with a long run at the end: the
    # position-domain runs take about twice the steps per simulated second.
    return prepared.trajectory.duration * (2.0 if controller_name in POSITION_DOMAIN else 1.0)


class StudyResults(list):
    """The runs of a study, a list of :class:`CaseResult`, and the contours it skipped.

    Attributes
    ----------
    skipped : dict
        Contour name -> the :class:`~pdsc.errors.PlacementError` of each contour that
        no placement fits (empty with ``StudyConfig(strict=True)``, which raises instead).
    """

    def __init__(self, runs=(), skipped=None):
        super().__init__(runs)
        self.skipped = dict(skipped or {})

    def skipped_table(self, examples=2, width=118) -> str:
        """The skipped contours, a few lines each: the checks that failed most often, an example, what to try."""
        if not self.skipped:
            return ""
        lines = [f"skipped {len(self.skipped)} contour(s) that no placement fits (the full report of each: "
                 "metadata.json, \"skipped\"):"]
        for name, exc in self.skipped.items():
            lines.append(_clip(f"  {name:<12} {exc.candidates} candidates failed; try "
                               f"{'; '.join(exc.suggestions[:2]) or 'another master joint, task or plane'}", width))
            for f in exc.failures[:examples]:
                lines.append(_clip(f"  {'':<12}   {f['reason']} ({f['count']}), e.g. {f['example']}", width))
        return "\n".join(lines)


def _clip(line, width):
    return line if len(line) <= width else line[:width - 3] + "..."


def _prepare_or_skip(config: StudyConfig, contour, robot):
    """:func:`prepare`, or the :class:`~pdsc.errors.PlacementError` of a contour that no
    placement fits (raised instead with ``config.strict``)."""
    try:
        return prepare(config, contour, robot)
    except PlacementError as exc:
        if config.strict:
            raise
        return exc


def run_study(config: StudyConfig, progress=None, observers_for=None, stability=True, figures_dir=None,
              robot=None, executor=None, runs_dir=None) -> "StudyResults":
    """Run every (contour, controller) pair of ``config`` whose contour can be placed.

    Parameters
    ----------
    robot : Robot, optional
        The arm, already loaded (default: loaded from ``config``).
    progress : callable, optional
        Called as ``progress(done, total, case)`` after each run (in the order the
        runs finish).
    observers_for : callable, optional
        ``observers_for(contour, controller) -> observers`` (e.g. a live viewer);
        runs are then serial, in this process.
    stability : bool
        Analyse each PDSC run with the stability theorem where it ran
        (:func:`case_stability`, stored in ``CaseResult.stability`` for
        :func:`write_outputs`).
    figures_dir : path, optional
        Draw each contour's figures (:func:`pdsc.plotting.contour_figures`) into this folder as
        soon as its runs are done (with workers, one figure at a time, here or by a
        worker); then pass ``figures=False`` to :func:`write_outputs`.
    runs_dir : path, optional
        Write each run's log (:func:`save_run`) into this folder as soon as it is done,
        in the worker that ran it (compressing the 16 logs took 0.5 s in this process
        after the runs); then pass ``runs=False`` to :func:`write_outputs`.
    executor : concurrent.futures.ProcessPoolExecutor, optional
        With ``config.jobs > 1``, a pool to run on instead of a new one (several
        studies in a row then share its worker processes, see :func:`pdsc.experiments.workers.pool.worker_pool`).

    Returns
    -------
    StudyResults
        The runs (a list of CaseResult, in the order of ``config.contours`` x
        ``config.controllers``), and in ``.skipped`` the contours no placement fits
        (unless ``config.strict``, which raises the first).

    Notes
    -----
    With ``config.jobs > 1`` runs go to worker processes (:func:`pdsc.experiments.workers.pool.worker_pool`); where
    they are spawned (not Linux) they re-import the calling script: call this from
    under ``if __name__ == "__main__":``. Each
    contour is placed and prepared once, in a worker, and its runs sent to the workers
    with its trajectory, reference and gains (the arm without its visual geometry).
    With workers, this process draws its share of the figures in a thread of its own
    (``pdsc-figures``); the figures' PNGs are encoded and written in another
    (:class:`pdsc.plotting.PngWriter`), all of them before this returns. While forked
    workers live, the objects that existed before they forked are frozen out of the
    garbage collector (``gc.freeze``; undone before this returns).
    """
    if figures_dir is None:
        return _run_study(config, progress, observers_for, stability, None, robot, executor, runs_dir, None)
    with plotting.PngWriter() as writer:
        return _run_study(config, progress, observers_for, stability, figures_dir, robot, executor, runs_dir, writer)


def _run_study(config, progress, observers_for, stability, figures_dir, robot, executor, runs_dir, writer):
    pairs = [(c, k) for c in config.contours for k in config.controllers]
    robot = robot or load_robot(config.urdf, config.ee_frame, config.master)
    skipped = {}

    def skip(contour, exc):
        skipped[contour if isinstance(contour, str) else contour.name] = exc
        return [i for i, (c, _) in enumerate(pairs) if c != contour]

    if config.jobs > 1 and observers_for is None and len(pairs) > 1:
        return _run_parallel(config, pairs, robot, skip, skipped, progress, stability, figures_dir, executor,
                             runs_dir, writer)
    prepared = {}
    for c in config.contours:
        value = _prepare_or_skip(config, c, robot)
        if isinstance(value, PlacementError):
            pairs = [pairs[i] for i in skip(c, value)]
        else:
            prepared[c] = value
    results = StudyResults(skipped=skipped)
    for c, k in pairs:
        obs = observers_for(c, k) if observers_for else ()
        case = _run_with_stability(config, c, k, prepared[c], stability, obs, runs_dir)
        results.append(case)
        if progress:
            progress(len(results), len(pairs), case)
        if figures_dir is not None and k == config.controllers[-1]:
            plotting.contour_figures([r for r in results if r.contour == case.contour and r.metrics is not None],
                                     figures_dir, writer)
    return results


def _run_parallel(config, pairs, robot, skip, skipped, progress, stability, figures_dir, executor, runs_dir,
                  writer):
    """:func:`run_study` on worker processes: see its Notes."""
    results = [None] * len(pairs)
    live = list(range(len(pairs)))
    done = 0
    # The figures are the larger part of the study's work on the paper's arm. Each figure of a
    # contour is drawn, once the contour's runs are done, by a thread of this process or by a
    # worker of the warm pool. That pool is forked after the thread has built and drawn the
    # figures once (warm_up, most of it matplotlib's import), so that its workers inherit them
    # and draw as fast. The cold pool is forked before, so that its workers place and prepare
    # the contours meanwhile, on the core the warm-up leaves idle; they do not draw. One figure
    # at a time, so that the last contour's are shared out too. This thread only hands out
    # work and takes in results, so that no worker waits for it while a figure is drawn.
    # With an executor of the caller's, the thread draws all figures.
    figures_anywhere = figures_dir is not None and executor is None and START_METHOD == "fork"
    n_warm = config.jobs // 2 if figures_anywhere else 0
    queue = collections.deque(("prepared", c) for c in config.contours)  # work not yet handed to a pool
    ready = collections.deque()  # figures (cases, kind) whose runs are done, not yet drawn
    pending = {}  # future -> (kind, key, pool)
    prepared = {}

    def task(kind, key):
        if kind == "prepared":
            return _prepare_worker, (config, key, robot)
        return _worker, (config, pairs[key][0], pairs[key][1], prepared[pairs[key][0]], stability, (), runs_dir)

    def dispatch():
        # Work is handed out as workers free up, not queued inside the pools, where it could
        # wait behind a long task (a placement search, a figure) while another worker is free.
        # A worker that draws takes placements and runs first: they make the next figures
        # ready, and the drawing thread draws meanwhile.
        for pool in pools:
            while pool.outstanding < pool.size:
                if pool.draws and ready and not (pool.runs and queue):
                    cases, kind = ready.popleft()
                    if pool.executor is drawer:
                        future = drawer.submit(plotting.draw_figure, cases, kind, figures_dir, writer)
                    else:
                        # What the figure reads, without the 1 kHz log, the placement and (but
                        # for the stability figure) the stability analysis, to pickle little.
                        cases = [replace(c, simulation=None, placement=None,
                                         stability=c.stability if kind == "stability" else None) for c in cases]
                        future = pool.executor.submit(_figures_worker, ([(cases, kind)], figures_dir))
                    entry = ("figure", None)
                elif pool.runs and queue:
                    entry = queue.popleft()
                    future = pool.executor.submit(*task(*entry))
                else:
                    break
                pool.outstanding += 1
                pending[future] = (*entry, pool)

    def collect():
        nonlocal done, live
        finished, _ = wait(pending, return_when=FIRST_COMPLETED)
        for future in finished:
            kind, key, pool = pending.pop(future)
            pool.outstanding -= 1
            try:
                value = future.result()
            except BaseException:
                # Fail as the serial study does, without running what is still queued.
                for queued in pending:
                    queued.cancel()
                raise
            if kind == "warmed":
                if frozen:
                    gc.freeze()
                warm = stack.enter_context(worker_pool(n_warm))
                # Forked now, while the drawing thread is idle: a worker forked while it draws
                # would inherit figures half drawn.
                start_workers(warm)
                pools.append(_Pool(warm, n_warm, draws=True))
            elif kind == "prepared" and isinstance(value, PlacementError):
                live = [i for i in skip(key, value) if i in live]
            elif kind == "prepared":
                prepared[key] = value
                queue.extend(("run", i) for i in sorted((i for i, (c, _) in enumerate(pairs) if c == key),
                                                        key=lambda i: -_cost_estimate(value, pairs[i][1])))
            elif kind == "run":
                results[key] = value
                done += 1
                if progress:
                    progress(done, len(live), value)
                cases = [results[j] for j, (c, _) in enumerate(pairs) if c == pairs[key][0]]
                if figures_dir is not None and all(cases):
                    ready.extend(plotting.figure_jobs([c for c in cases if c.metrics is not None]))

    with contextlib.ExitStack() as stack:
        # What exists now (and after the warm-up) is frozen out of the garbage collector while
        # the workers live, as Python's gc.freeze documents for a fork: a collection in a worker
        # would otherwise write to each inherited object, copying the pages they share with
        # this process, and this process's collections walk the warmed-up figures again and
        # again (about 0.2 s here). Not if the caller froze objects: theirs to unfreeze.
        frozen = START_METHOD == "fork" and executor is None and gc.get_freeze_count() == 0
        if frozen:
            gc.freeze()
            stack.callback(gc.unfreeze)
        if executor is not None:
            pools = [_Pool(executor, config.jobs)]
        else:
            pools = [_Pool(stack.enter_context(worker_pool(config.jobs - n_warm)), config.jobs - n_warm)]
        # The cold workers are forked first, while this process has no other thread.
        dispatch()
        drawer = None
        if figures_dir is not None:
            drawer = stack.enter_context(ThreadPoolExecutor(max_workers=1, thread_name_prefix="pdsc-figures"))
            pools.append(_Pool(drawer, 1, draws=True, runs=False))
            if n_warm:
                pending[drawer.submit(plotting.warm_up, robot.nv)] = ("warmed", None, pools[-1])
                pools[-1].outstanding += 1
        while pending or ready or queue:
            dispatch()
            collect()
    # In the contours' order, as serially, not in the order the placements finished.
    names = [c if isinstance(c, str) else c.name for c in config.contours]
    return StudyResults([results[i] for i in live], {n: skipped[n] for n in names if n in skipped})


@dataclass
class _Pool:
    """Where :func:`_run_parallel` sends work: a pool of worker processes (or this process's
    drawing thread), whether it takes placements and runs, whether it draws figures (the
    thread, and workers forked after its warm-up), and the tasks handed to it and not finished."""

    executor: object
    size: int
    runs: bool = True
    draws: bool = False
    outstanding: int = 0


def _figures_worker(args):
    jobs, figures_dir = args
    with plotting.PngWriter() as writer:
        return [plotting.draw_figure(cases, kind, figures_dir, writer) for cases, kind in jobs]


# ------------------------------------------------------------------------ outputs
def summary_rows(results):
    rows = []
    for case in results:
        if case.metrics is not None:
            rows.extend(case.metrics.rows())
    return rows


def format_tables(results) -> str:
    """One table per contour, like the paper's: contour error and joint errors per controller."""
    out = []
    for contour in dict.fromkeys(c.contour for c in results):
        cases = [c for c in results if c.contour == contour and c.metrics is not None]
        if not cases:
            continue
        nv = cases[0].metrics.tracking_error.values.shape[1]
        head = f"{'controller':<8} {'contour mean':>12} {'contour SD':>11} {'contour max':>11}"
        head += "".join(f" {'|e' + str(j + 1) + '| mean':>12}" for j in range(nv))
        head += "  sync |eps| mean (joints)"
        lines = [f"\n{contour} (contour error in mm, joint errors in mrad)", head, "-" * len(head)]
        for c in cases:
            m = c.metrics
            ce = m.contour_error
            line = f"{c.controller:<8} {ce.mean[0] * 1e3:12.4f} {ce.sd[0] * 1e3:11.4f} {ce.max[0] * 1e3:11.4f}"
            line += "".join(f" {v * 1e3:12.4f}" for v in m.tracking_error.mean)
            line += "  " + ", ".join(f"{v * 1e3:.4f}" for v in m.sync_error.mean)
            line += f" ({','.join(str(j) for j in m.sync_error.joints)})"
            if c.error:
                line += "  [DIVERGED]"
            lines.append(line)
        out.append("\n".join(lines))
    return "\n".join(out)


def versions():
    """Versions of Python and of pdsc's main dependencies (for metadata)."""
    import importlib.metadata as md
    out = {"python": platform.python_version()}
    for pkg in ("pdsc", "pin", "numpy", "scipy", "example-robot-data", "matplotlib"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def write_summary(results, path) -> Path:
    """``summary.csv``: columns contour,controller,quantity,joint,mean,sd,max (SI units)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["contour", "controller", "quantity", "joint", "mean", "sd", "max"])
        for row in summary_rows(results):
            w.writerow(list(row[:4]) + [f"{v:.9e}" for v in row[4:]])
    return Path(path)


def write_outputs(config: StudyConfig, results, out_dir, figures=True, runs=True) -> Path:
    """Write summary.csv, metadata.json, runs/*.npz (unless ``runs`` is False: written
    by :func:`run_study`'s ``runs_dir``) and figures/*.png to ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_summary(results, out / "summary.csv")
    for case in results if runs else ():
        save_run(case, out / "runs")
    meta = {
        "study": "Ouyang & Pano (2014), Sec. 5",
        "versions": versions(),
        "readings": config.readings(),
        "runs": [{"contour": c.contour, "controller": c.controller, "wall_time_s": round(c.wall_time, 3),
                  "status": c.simulation.status, "error": c.error, "solver_stats": c.simulation.stats,
                  "controller_description": c.description,
                  "metrics_sampling": c.metrics.sampling if c.metrics else None,
                  "placement": c.placement.to_dict() if c.placement else None,
                  "gain_derivation": c.gain_info} for c in results],
        # The presets (or the user's gains) when every run used them; the rule's are per run.
        "gains": ({kind: (config.gains or {}).get(kind, gain_preset(kind)).to_dict()
                   for kind in ("linear", "nonlinear")}
                  if all((c.gain_info or {"source": "paper"})["source"] in ("paper", "given") for c in results)
                  else "per run: runs[].gain_derivation"),
        "skipped": [exc.to_dict() for exc in getattr(results, "skipped", {}).values()],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    (out / "metadata.json").write_text(json.dumps(meta, indent=2, default=str))
    if figures:
        plotting.study_figures(results, config, out / "figures")
    stability_section(config, results, out, figures)
    return out


def stability_section(config: StudyConfig, results, out_dir, figures=True):
    """``stability.json`` (and a figure per run): the theorem along each PDSC run.

    For each PDSC run: the conditions of Eq. (15) along the desired trajectory
    with the K = k I that :func:`pdsc.control.stability.suggest_K` picks, and along the
    run V (Eq. 28), dV/dq_m, rho and the ultimate bounds (Eq. 39) beside the
    measured errors (:func:`pdsc.control.stability.analyse_simulation`).
    """
    out = Path(out_dir)
    entries = []
    for case in results:
        if not _has_stability(case):
            continue
        found = case.stability
        if found is None:
            found = case_stability(config, case, prepare(config, case.geometry, placement=case.placement))
        entries.append(found["entry"])
        if figures:
            plotting.stability_figure(replace(case, stability=found), out / "figures")
    if entries:
        doc = {"theorem": "Ouyang & Pano (2014), Sec. 4, Eq. (15); forms checked: see pdsc.control.stability",
               "reading": "derived", "positive_definiteness": "checked on symmetric parts", "runs": entries}
        (out / "stability.json").write_text(json.dumps(doc, indent=1, default=str))
