"""The configuration of a study: which arm, contours, controllers, gains and solver.

:class:`StudyConfig` lists every choice of a study once; the command line
(``pdsc study``), the Python face (:func:`pdsc.run`, :func:`pdsc.compare`), the
sweeps and the tuner all build one. It places contours (:meth:`StudyConfig.place`)
and picks each case's gains (:meth:`StudyConfig.case_gains`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from pdsc.control.gain_rule import GAIN_NAMES, GainRule, derive_gains, is_paper_arm, override_gains
from pdsc.control.laws import CONTROLLERS, PSC_COUPLINGS, Controller, Gains, MasterRateFloor, gain_preset, gain_values
from pdsc.errors import GainError, PdscError, PdscTypeError, keyword, setting
from pdsc.model.friction import NoFriction, StribeckFriction
from pdsc.model.kinematics import TASKS, Task
from pdsc.model.robot import load_robot
from pdsc.motion.contours import PAPER_CONTOURS, paper_contour
from pdsc.motion.placement.search import (
    PlacementResult,
    PlacementSearch,
    check_placement,
    default_task_kind,
    place_contour,
)
from pdsc.motion.trajectory import IKOptions
from pdsc.sim.engine import SolverOptions, run_span
from pdsc.util.validation import check_choice, check_number, nonnegative, optional, options_of, positive

__all__ = ["POSITION_DOMAIN", "controller_label", "contour_label", "StudyConfig"]


POSITION_DOMAIN = ("PDC-PD", "PDSC")


def controller_label(controller) -> str:
    """The name of a study's controller: a built-in's name (:data:`pdsc.control.laws.CONTROLLERS`), or
    a factory's: its ``name`` attribute (a :class:`~pdsc.control.laws.Controller` subclass's), else its ``__name__``."""
    if isinstance(controller, str):
        return controller
    name = getattr(controller, "name", None)
    if isinstance(name, str) and name != Controller.name:
        return name
    return getattr(controller, "__name__", type(controller).__name__)


def contour_label(contour) -> str:
    """The name of a study's contour: a paper contour's name, or a :class:`~pdsc.motion.contours.Contour`'s ``name``."""
    return contour if isinstance(contour, str) else contour.name


@dataclass(frozen=True)
class StudyConfig:
    """Everything a study run depends on; each field is one of the readings or settings.

    Parameters
    ----------
    contours, controllers : tuples of names
    urdf : str or None
        Registry name or URDF path (default: the bundled 3R arm).
    ee_frame : str or None, master : int or str
    locked_joints : tuple of str
        Joints of the arm locked at their neutral angle (a reduced model), as
        :func:`pdsc.model.robot.load_robot` locks them; the runs in worker processes
        load the arm with them.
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
        Cut every run at this time (a shortened study, e.g. for tests); at most the
        contour's duration plus ``hold`` (:func:`pdsc.sim.engine.run_span`).
    hold : float
        Seconds to hold each contour's end after it (0, the default: the run ends
        with the contour).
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
    locked_joints: tuple = ()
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
    hold: float = 0.0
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
        self._check_types()
        if isinstance(self.locked_joints, str) or not all(isinstance(j, str) for j in self.locked_joints):
            raise PdscTypeError(f"locked_joints must be a sequence of joint names, got {self.locked_joints!r}")
        object.__setattr__(self, "locked_joints", tuple(self.locked_joints))
        if not self.contours or not self.controllers:
            raise PdscError("a study needs at least one contour and one controller")
        for c in self.contours:
            if isinstance(c, str):
                check_choice("contour", c, PAPER_CONTOURS)
        for c in self.controllers:
            if isinstance(c, str):
                check_choice("controller", c, CONTROLLERS)
            elif not callable(c):
                raise PdscError(f"a controller is one of {', '.join(CONTROLLERS)} or a factory (a class or function "
                                f"called with the prepared case, returning a pdsc.Controller); got {c!r}")
        for what, labels in (("controller", [controller_label(c) for c in self.controllers]),
                             ("contour", [contour_label(c) for c in self.contours])):
            twice = sorted({n for n in labels if labels.count(n) > 1})
            if twice:
                raise PdscError(f"two {what}s of the study are named {', '.join(map(repr, twice))}: give each its own name")
        check_choice("psc_coupling", self.psc_coupling, PSC_COUPLINGS)
        check_choice("pd_sampling", self.pd_sampling, ("master", "time"))
        object.__setattr__(self, "lookup_margin", positive("lookup_margin", self.lookup_margin))
        object.__setattr__(self, "reversal_blend", check_number("reversal_blend", self.reversal_blend, low=0.0))
        object.__setattr__(self, "t_end", optional(positive, "t_end", self.t_end))
        object.__setattr__(self, "hold", nonnegative("hold", self.hold))
        # Each named contour's run span and budgets, refused here rather than when its run starts.
        for c in self.contours:
            if isinstance(c, str):
                contour = paper_contour(c)
                run_span(contour.duration, self.solver, self.t_end, self.hold,
                         segments=[seg.duration for seg in contour.segments])
        object.__setattr__(self, "jobs", check_number("jobs", self.jobs, low=1, integer=True))
        if self.placement not in ("auto", "given"):
            raise PdscError(f"unknown placement {self.placement!r}; choose 'auto' or 'given'")
        if self.task_kind is not None and self.task_kind not in TASKS:
            raise PdscError(f"unknown task {self.task_kind!r}; choose one of {', '.join(TASKS)}")
        if self.gain_source not in ("auto", "paper", "rule"):
            raise PdscError(f"unknown gain source {self.gain_source!r}; choose 'auto', 'paper' or 'rule'")

    def _check_types(self):
        """Settings of the wrong type, refused by name before any work (a dict of fields is converted)."""
        for name, cls in (("solver", SolverOptions), ("floor", MasterRateFloor), ("ik", IKOptions),
                          ("placement_search", PlacementSearch), ("gain_rule", GainRule), ("task", Task)):
            object.__setattr__(self, name, options_of(name, getattr(self, name), cls))
        if not isinstance(self.friction, NoFriction):
            object.__setattr__(self, "friction", options_of("friction", self.friction, StribeckFriction))
        for name in ("merge_segments", "gravity", "strict"):
            if not isinstance(getattr(self, name), bool):
                raise PdscTypeError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.gains is not None:
            if not isinstance(self.gains, dict) or not all(isinstance(g, Gains) for g in self.gains.values()):
                raise PdscTypeError(f"gains must be a dict from contour kind (linear, nonlinear) to "
                                    f"pdsc.control.laws.Gains, got {self.gains!r}")
        if self.gain_overrides is not None:
            if not isinstance(self.gain_overrides, dict):
                raise PdscTypeError(f"gain_overrides must be a dict from gain ({', '.join(GAIN_NAMES)}) to values, "
                                    f"got {self.gain_overrides!r}")
            for name, value in self.gain_overrides.items():
                check_choice("gain", name, GAIN_NAMES, error=GainError)
                for joint, v in (value.items() if isinstance(value, dict) else [(None, value)]):
                    if gain_values(name if joint is None else f"{name}[{joint!r}]", v).size != 1 and joint is not None:
                        raise GainError(f"gain {name}[{joint!r}] must be one number, got {v!r}")

    def load_robot(self):
        """The arm of the study: ``urdf`` with ``ee_frame``, ``master`` and ``locked_joints``."""
        return load_robot(self.urdf, self.ee_frame, self.master, locked_joints=self.locked_joints)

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
                                    f"gain rule ({keyword('gain_source', 'rule')}) or give gains "
                                    f"({setting('gains=Gains(...)', '--kp ... --kd ...')})")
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
            "robot": self.urdf or "planar_3r (bundled pdsc/model/urdf/planar_3r.urdf)",
            "master": self.master,
            **({"locked_joints": list(self.locked_joints)} if self.locked_joints else {}),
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
            "hold_s": self.hold,
            "placement": {"mode": self.placement, "search": self.placement_search.to_dict()},
            "task_kind": self.task_kind,
            "gain_source": self.gain_source,
            "gain_rule": self.gain_rule.to_dict(),
            "gain_overrides": self.gain_overrides,
            "tuned_gains": None if self.tuned is None else {"file": self.tuned.source,
                                                            "execution": self.execution_name},
            "strict": self.strict,
        }
