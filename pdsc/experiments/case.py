"""One case of a study, end to end: the prepared contour and one controller's closed loop.

:func:`prepare` places a contour for the arm (:mod:`pdsc.motion.placement.search`:
the paper's placement on the paper's arm, a searched one elsewhere), builds the
joint trajectory and position-domain reference and picks the gains (the paper's
on the paper's arm, :mod:`pdsc.control.gain_rule`'s rule on any other).
:func:`run_case` runs one (contour, controller) pair on it: controller,
perturbation, closed loop, metrics. The study, a sweep's run and a tuning's
trial all run their cases through :func:`run_case`.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

from pdsc.control.laws import Controller, Gains, MasterRateFloor, make_controller
from pdsc.errors import PdscError, SimulationError
from pdsc.experiments.config import POSITION_DOMAIN, StudyConfig, controller_label
from pdsc.experiments.run_file import read_run, write_run
from pdsc.model.robot import urdf_file
from pdsc.motion.contours import paper_contour
from pdsc.motion.placement.search import PlacementResult
from pdsc.motion.reference import PositionDomainReference
from pdsc.motion.trajectory import JointTrajectory
from pdsc.sim.engine import SolverOptions, simulate
from pdsc.sim.metrics import compute_metrics
from pdsc.util.files import file_digests

__all__ = ["CaseResult", "PreparedCase", "prepare", "prepared_case", "cached", "run_case", "has_stability", "case_stability", "run_with_stability",
           "save_run", "run_file", "run_file_name", "load_run"]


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
    robot = robot or config.load_robot()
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


_local = threading.local()

#: The fields of a :class:`StudyConfig` that :func:`prepare` does not read: configs that
#: differ only in them share a prepared case.
_RUN_ONLY = {"contours": ("zigzag",), "controllers": ("PDSC",), "solver": SolverOptions(), "floor": MasterRateFloor(),
             "t_end": None, "hold": 0.0,
             "jobs": 1, "tuned": None, "psc_coupling": "proportional", "pd_sampling": "master", "strict": False}


def cached(kind, key, build, keep=32):
    """What ``build()`` returns, kept per process and thread under ``key`` (what determines it).

    The ``keep`` last used of each ``kind`` are kept. A sweep's or a tuning's runs
    share their prepared case (:func:`prepared_case`), which costs as much as a
    short run, and a sweep's runs their perturbed plant.
    """
    cache = _local.__dict__.setdefault(kind, collections.OrderedDict())
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = build()
    if len(cache) > keep:
        cache.popitem(last=False)
    return value


def prepared_case(config: StudyConfig, contour_name) -> PreparedCase:
    """:func:`prepare` of ``config`` and the contour, built once per process and thread.

    The one cache of prepared cases: the runs of a sweep and the trials of a tuning
    that share an arm, a contour and the settings :func:`prepare` reads share it.
    """
    # The URDF's content is in the key, not only its name: an edited file is prepared again.
    key = repr((replace(config, **{k: v for k, v in _RUN_ONLY.items()}), contour_name,
                file_digests({"urdf": urdf_file(config.urdf)})))
    return cached("prepared", key, lambda: prepare(config, contour_name))


def run_case(config: StudyConfig, contour_name, controller_name, observers=(), prepared=None,
             placement: PlacementResult | None = None, perturbation=None, *, plant=None,
             keep_nearest=True) -> CaseResult:
    """Run one (contour, controller) pair; a diverged run is returned with its error, not raised.

    The one pipeline of a case: a study's runs, a sweep's runs
    (:func:`pdsc.experiments.sweep.execute.execute`) and a tuning's trials
    (:func:`pdsc.experiments.tune.search.evaluate`) all come through here.

    Parameters
    ----------
    config : StudyConfig
        The run's settings: floor, PSC coupling, friction, solver, ``t_end``,
        metrics sampling, and tuned gains (which replace ``prepared``'s).
    contour_name : str or Contour
    controller_name : str or callable
        One of :data:`pdsc.control.laws.CONTROLLERS`, or a factory called with the
        :class:`PreparedCase` that returns a :class:`~pdsc.control.laws.Controller`
        (its runs are named by :func:`pdsc.experiments.config.controller_label`).
    observers : sequence
        Simulation observers (e.g. a live viewer).
    prepared : PreparedCase or tuple, optional
        A :class:`PreparedCase` (or the tuple ``robot, contour, trajectory,
        reference``, whose gains then come from ``config``); default
        :func:`prepare` of ``config`` with ``placement``.
    placement : PlacementResult, optional
        Passed on to :func:`prepare` when ``prepared`` is not given.
    perturbation : pdsc.sim.perturbations.Perturbation, optional
        Perturbs the run, e.g. the measurement noise and quantisation of a
        sampled controller, or a model error of the plant.
    plant : Robot, optional
        ``perturbation.model_error.plant(robot)`` built before (the runs of a
        sweep that share a model error share their plant).
    keep_nearest : bool
        Keep the contour's nearest points in the metrics (for the path figures).
    """
    t0 = time.perf_counter()
    prepared = prepared if prepared is not None else prepare(config, contour_name, placement=placement)
    robot, contour, trajectory, reference = prepared
    if isinstance(prepared, PreparedCase):
        gains, gain_info, placed = prepared.gains, prepared.gain_info, prepared.placement
    else:
        (gains, gain_info), placed = config.case_gains(robot, contour, trajectory), None
    floor = config.floor
    if config.tuned is not None and isinstance(controller_name, str):
        gains, v_min, entry = config.tuned.lookup(controller_name, contour.kind, config.execution_name)
        floor = replace(floor, v_min=v_min) if v_min is not None else floor
        gain_info = {"source": "tuned", "file": config.tuned.source, "execution": config.execution_name,
                     "trial": entry["best"].get("trial"), "gains": gains.to_dict(), "v_min": floor.v_min}
    if isinstance(controller_name, str):
        ctrl = make_controller(controller_name, gains, trajectory, reference, floor, config.psc_coupling)
    else:
        case = prepared if isinstance(prepared, PreparedCase) else \
            PreparedCase(robot, contour, trajectory, reference, placed, gains, gain_info)
        ctrl = _user_controller(controller_name, case)
        controller_name = controller_label(controller_name)
    applied, friction = ctrl, config.friction
    if perturbation is None:
        plant = robot
    else:
        plant, applied, friction = perturbation.apply(robot, ctrl, config.friction, plant)
    error = None
    try:
        sim = simulate(plant, applied, trajectory, friction, config.solver, observers, t_end=config.t_end,
                       hold=config.hold)
    except SimulationError as exc:
        sim, error = exc.result, str(exc)
    pd = controller_name in POSITION_DOMAIN
    metrics = compute_metrics(sim, trajectory, trajectory.task, reference if pd else None,
                              ctrl.sync_over, config.pd_sampling, nearest=keep_nearest) if len(sim.t) > 1 else None
    return CaseResult(contour.name, controller_name, sim, metrics, time.perf_counter() - t0, ctrl.describe(), contour,
                      error, placed, gains, gain_info)


def _user_controller(factory, case):
    """``factory(case)``, checked to be a :class:`~pdsc.control.laws.Controller`, named after the factory
    when it has no name of its own."""
    label = controller_label(factory)
    ctrl = factory(case)
    if not isinstance(ctrl, Controller):
        raise PdscError(f"controller factory {label!r} returned {type(ctrl).__name__}, not a pdsc.Controller "
                        "(subclass pdsc.Controller and define torque(t, theta, theta_dot, z))")
    if ctrl.name == Controller.name:
        ctrl.name = label
    return ctrl


def has_stability(case) -> bool:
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


def run_with_stability(config, contour_name, controller_name, prepared, stability, observers=(), runs_dir=None):
    case = run_case(config, contour_name, controller_name, observers, prepared)
    if stability and has_stability(case):
        case.stability = case_stability(config, case, prepared)
    if runs_dir is not None:
        save_run(case, runs_dir)
    return case


def load_run(path) -> CaseResult:
    """The run that :func:`save_run` (:func:`pdsc.experiments.run_file.write_run`) wrote to ``path``."""
    return CaseResult(**read_run(path))


def save_run(case, runs_dir) -> Path:
    """``runs_dir/<contour>_<controller>.npz``: the 1 kHz log, error series and set-up of one run
    (:func:`pdsc.experiments.run_file.write_run`, named by :func:`run_file`)."""
    path = Path(runs_dir) / run_file(case.contour, case.controller)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_run(case, path)


def run_file(contour, controller) -> str:
    """The file name of a run's log in a study's ``runs/`` (:func:`save_run`; a ``/`` of a name becomes ``_``)."""
    return f"{contour}_{controller}".replace("/", "_").replace("\\", "_") + ".npz"


#: The name :func:`run_file` has in the public results (:meth:`pdsc.Study.load`).
run_file_name = run_file
