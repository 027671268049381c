"""The placement search: the largest scale, plane, height and centre at which a contour passes every check.

A contour is put into an arm's workspace in three steps. It is

- **scaled** (:func:`~pdsc.motion.placement.scaling.scale_contour`) about its centre;
- **placed** (:class:`~pdsc.model.kinematics.Placement`): the contour's plane put in
  the world by an origin and an orientation, with the end-effector orientation
  the task holds (the ``tool`` of the placement); the default plane is
  :func:`~pdsc.motion.placement.workspace.master_plane`;
- **checked** (:func:`check_placement`): inverse kinematics along the whole
  path succeeds, the joints stay inside their limits, the task Jacobian stays
  away from singularities, the master joint moves monotonically inside every
  contour segment (else :class:`~pdsc.motion.reference.PositionDomainReference` would
  raise :class:`~pdsc.errors.SegmentError`), and no slave races the master
  (bounded |dq_s/dq_m|) (:mod:`pdsc.motion.placement.checks`).

:func:`place_contour` searches candidate planes, heights, centres and scales
(:mod:`pdsc.motion.placement.candidates`) for the largest scale at which a
placement passes every check, and raises :class:`~pdsc.errors.ContourError`
listing why the candidates failed when none does
(:mod:`pdsc.motion.placement.report`). :class:`PlacementSearch` holds its
settings, :class:`PlacementResult` its result, and :func:`default_task_kind`
the task it places a contour for unless told otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from pdsc.errors import ContourError, SegmentError
from pdsc.model import kinematics
from pdsc.model.kinematics import IK_ENGINES, TASKS, Placement, Task, ik_dls
from pdsc.motion.contours import Contour
from pdsc.motion.placement.candidates import TOOL_AXES, Option, centre_rules, extra_options, plane_heights
from pdsc.motion.placement.checks import (PASSED, SEEN, START_FAILED, Failure, coarse_check, coarse_failure,
                                          compiled_coarse_available, full_check, ik_method, screen_guesses)
from pdsc.motion.placement.report import placement_error
from pdsc.motion.placement.scaling import contour_centre, scale_contour
from pdsc.motion.placement.workspace import effective_limits, home_angles, master_plane, moves_in_plane, reach
from pdsc.motion.trajectory import IKOptions

__all__ = ["PlacementResult", "PlacementSearch", "check_placement", "default_task_kind", "place_contour"]


@dataclass(frozen=True)
class PlacementSearch:
    """Settings of the placement checks and of the automatic search.

    Parameters
    ----------
    rotation : 3x3 nested tuple or None
        Orientation of the contour's plane (columns e1, e2, normal); default
        :func:`~pdsc.motion.placement.workspace.master_plane`.
    origin : (3,) tuple or None
        Point of the plane from which contour coordinates are measured and about
        which the search scales; default: on the master's axis.
    heights : tuple of float or None
        Offsets of the plane along its normal to try (m, from ``origin``). Default:
        the arm's own plane for a planar arm; for a spatial arm the height of the
        shoulder (the first joint whose axis is not the master's) and that height
        +-0.3 times the reach.
    scale : float or None
        Fixed scale: the search only positions the contour (and ``"given"``
        placement uses it; default 1 there).
    max_scale, min_scale, scale_factor : float
        Scales tried, from ``max_scale`` down by ``scale_factor`` to ``min_scale``;
        the first pass of the search stops at ``first_min_scale``, the extended one
        (``extend``) goes on to ``min_scale``.
    first_min_scale : float
    refine_steps : int
        Bisection steps between the largest passing scale of the grid and the next
        larger one.
    duration_power : float
        How durations follow the scale (:func:`~pdsc.motion.placement.scaling.scale_contour`).
    ring_radius : float
        Extra centres tried: on a circle of this radius (times the in-plane reach)
        about the axis, in ``ring_directions`` directions.
    ring_directions : int
    coarse_nodes : int
        IK nodes per segment of the quick check of a candidate; the winner is then
        checked with the full trajectory.
    min_singular_value : float
        Smallest singular value of the task Jacobian accepted along the path, in
        the task's units (m/rad for position rows, 1 for angle rows). The paper's
        contours on the paper's arm stay above 0.12.
    limit_margin : float
        Clearance (rad) kept from the joint limits.
    min_servo_margin : float
        Smallest stability margin of the slaves' velocity servo accepted along the
        path (:func:`pdsc.motion.placement.checks.servo_margin`); below 0 the
        position-domain loops diverge.
    max_relative_rate : float
        Largest |dq_s/dq_m| (Eq. 1) accepted along the path. Where it is large the
        master hardly moves while a slave does, and the position-domain loops, whose
        derivative action is Kds / qd_m, become ill-conditioned (the SO-100 zigzag at
        389 diverges at its first corner). The paper's contours on the paper's arm
        reach 12.3 (the epitrochoid).
    full_turn_unlimited : bool
        See :func:`~pdsc.motion.placement.workspace.effective_limits`.
    tool : 3x3 nested tuple or None
        End-effector orientation relative to the in-plane frame, imposed on the
        ``"planar"`` and ``"pose"`` tasks; default: found by the search (see
        :func:`place_contour`).
    seeds : int
        Initial guesses tried for the IK at the contour's start (the home angles,
        then random ones): the IK branch is that of the first guess that passes.
    rng_seed : int
    extend : bool
        When no candidate passes, try further options before giving up (see
        :func:`place_contour`).
    extra_heights : tuple of float
        Further plane heights, in units of the arm's reach, about the first height
        (spatial arms).
    tool_axes : tuple of str
        End-effector axes ("x", "-x", "y", ...) put along the plane's normal (then
        held) as further tool orientations (``"pose"`` and ``"planar"`` tasks on a
        spatial arm).
    max_extra_candidates : int
        Candidates the extended search may add (its cost bound).
    max_guesses : int
        The whole search's budget: IK start guesses it may check (each candidate checks
        ``seeds`` of them, one with a closed-form IK). It stops before a candidate whose
        guesses would exceed it and reports the candidates checked, so that a contour no
        candidate fits is refused after a bounded number of evaluations whatever the
        machine (each guess: one start IK and at most ``coarse_nodes`` nodes a segment,
        then, for the few that pass, one full trajectory).
    screen_engine : {"native", "python"}
        The IK engine (:data:`pdsc.model.kinematics.IK_ENGINES`) on which candidates are
        checked first. A candidate that passes is checked again on the study's own
        ``IKOptions.engine``, whose start, tool and trajectory the result keeps, so
        the result is that engine's; most candidates fail, and the compiled engine
        rejects them several times faster (without the compiled module the study's
        engine screens).
    """

    rotation: tuple | None = None
    origin: tuple | None = None
    heights: tuple | None = None
    scale: float | None = None
    max_scale: float = 1.0
    min_scale: float = 0.01
    first_min_scale: float = 0.05
    scale_factor: float = 0.8
    refine_steps: int = 3
    duration_power: float = 0.0
    ring_radius: float = 0.5
    ring_directions: int = 4
    coarse_nodes: int = 24
    min_singular_value: float = 0.02
    limit_margin: float = 0.02
    max_relative_rate: float = 25.0
    min_servo_margin: float = 0.0
    full_turn_unlimited: bool = True
    tool: tuple | None = None
    seeds: int = 12
    rng_seed: int = 0
    extend: bool = True
    extra_heights: tuple = (-0.15, 0.15, -0.45, 0.45)
    tool_axes: tuple = ("-z", "z", "-x", "x", "-y", "y")
    max_extra_candidates: int = 150
    max_guesses: int = 10_000
    screen_engine: str = "native"

    def __post_init__(self):
        if not 0 < self.min_scale <= self.max_scale:
            raise ContourError(f"placement search: need 0 < min_scale <= max_scale; got {self.min_scale}, "
                               f"{self.max_scale}")
        if not 0 < self.scale_factor < 1:
            raise ContourError(f"placement search: scale_factor must be in (0, 1); got {self.scale_factor}")
        if self.scale is not None and not self.scale > 0:
            raise ContourError(f"placement search: scale must be > 0; got {self.scale}")
        if self.screen_engine not in IK_ENGINES:
            raise ContourError(f"placement search: unknown screen_engine {self.screen_engine!r}; choose "
                               f"{' or '.join(IK_ENGINES)}")
        bad = [a for a in self.tool_axes if a not in TOOL_AXES]
        if bad:
            raise ContourError(f"placement search: unknown tool axis {bad[0]!r}; choose from {', '.join(TOOL_AXES)}")
        if self.coarse_nodes < 3 or self.seeds < 1:
            raise ContourError("placement search: coarse_nodes must be >= 3 and seeds >= 1")
        if not self.max_guesses >= self.seeds:
            raise ContourError(f"placement search: max_guesses must be >= seeds ({self.seeds}); got "
                               f"{self.max_guesses}")

    def scales(self):
        if self.scale is not None:
            return [float(self.scale)]
        out = [self.max_scale]
        while out[-1] * self.scale_factor >= self.min_scale * (1 - 1e-12):
            out.append(out[-1] * self.scale_factor)
        return out

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class PlacementResult:
    """A contour placed for an arm, and how well it fits.

    Attributes
    ----------
    contour : Contour
        The (scaled) contour, in its plane's coordinates.
    task : Task
        Task kind and :class:`Placement` (plane and tool orientation).
    scale : float
        Scale applied to the original contour about its centre.
    theta0 : tuple
        Joint angles at the contour's start (the IK branch).
    mode : {"given", "auto"}
    min_singular_value : float
        Smallest task-Jacobian singular value along the path.
    limit_clearance : float
        Smallest distance (rad) of a joint from its (effective) limits along the path; inf if none.
    candidates : int
        Candidates checked (auto).
    trajectory : JointTrajectory or None
        The full joint trajectory the check built (not compared, not pickled by the study).
    elbow : int or None
        The elbow branch of a closed-form IK (None for DLS); the study's trajectory uses it.
    """

    contour: Contour
    task: Task
    scale: float
    theta0: tuple
    mode: str
    min_singular_value: float
    limit_clearance: float
    candidates: int = 1
    trajectory: object = field(default=None, compare=False, repr=False)
    elbow: int | None = None

    def to_dict(self) -> dict:
        p = self.task.placement
        return {"mode": self.mode, "task": self.task.kind, "scale": self.scale,
                "origin": [float(x) for x in p.origin], "rotation": np.asarray(p.rotation).tolist(),
                "tool": np.asarray(p.tool).tolist(), "theta0": list(self.theta0),
                "min_singular_value": self.min_singular_value, "limit_clearance_rad": self.limit_clearance,
                "candidates_checked": self.candidates, "elbow": self.elbow}


def check_placement(robot, contour: Contour, task: Task, ik: IKOptions = IKOptions(),
                    search: PlacementSearch = PlacementSearch(), lookup_margin: float = 1e-3) -> PlacementResult:
    """Check a given placement (``search.scale`` applied, default 1) with the study's own trajectory.

    The trajectory starts from ``ik.theta0`` (or zero angles) as the study's would;
    the joint limits are checked with ``search.limit_margin``, the relative
    derivatives with ``search.max_relative_rate``, singularities with
    ``ik.min_singular_value`` (the trajectory's own test).

    Raises
    ------
    ContourError, SegmentError
        Naming the contour, the arm and what fails.
    """
    scale = 1.0 if search.scale is None else float(search.scale)
    placed = contour if scale == 1.0 else scale_contour(contour, scale, duration_power=search.duration_power)
    lo, hi = effective_limits(robot, search.full_turn_unlimited)
    theta0 = np.zeros(robot.nv) if ik.theta0 is None else np.asarray(ik.theta0, dtype=float)
    try:
        traj, sv, clearance = full_check(robot, placed, task, theta0, ik, search, lo, hi, lookup_margin, 0.0)
    except Failure as exc:
        raise ContourError(f"contour {contour.name!r} at the given placement on {robot.name}: {exc}") from None
    start = traj.nodes[0][1][0]
    return PlacementResult(placed, task, scale, tuple(float(x) for x in start), "given", sv, clearance, 1, traj)


def default_task_kind(robot) -> str:
    """The task a study uses on ``robot`` unless told otherwise.

    A planar arm: ``"planar"`` (position and angle in its plane, the paper's task)
    with 3 or more joints, ``"planar_position"`` with 2. A spatial arm: ``"pose"``
    with 6 or more joints, ``"position"`` with fewer.
    """
    if moves_in_plane(robot, master_plane(robot)[1]):
        return "planar" if robot.nv >= 3 else "planar_position"
    return "pose" if robot.nv >= 6 else "position"


def _nested(R):
    """A 3x3 array as the nested tuple of floats a :class:`Placement` holds."""
    return tuple(tuple(float(x) for x in row) for row in np.asarray(R, dtype=float))


def _tool_at(robot, plane: Placement, theta, phi):
    """The tool orientation that makes ``theta`` hold in-plane angle ``phi``: (R Rz(phi))^T R_ee."""
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    R_ee = robot.data.oMf[robot.ee_frame_id].rotation
    return plane.orientation(phi, tool=np.eye(3)).T @ R_ee


def place_contour(robot, contour: Contour, kind: str | None = None, search: PlacementSearch = PlacementSearch(),
                  ik: IKOptions = IKOptions(), lookup_margin: float = 1e-3) -> PlacementResult:
    """The largest scale, and a plane, height and centre, at which ``contour`` passes every check.

    Candidates, in order: heights x centres in the plane (``search.rotation`` or
    :func:`~pdsc.motion.placement.workspace.master_plane`), the centres being (1) the
    contour's coordinates scaled about the plane origin (a homothety about the master axis: the paper's contours
    keep their relation to the base), (2) its coordinates as given, scaled about
    its own centre, (3) its centre on the axis, (4) a ring about the axis. Each
    candidate is tried at the scales of ``search`` from the largest down, skipping
    scales not larger than the best found so far, so every candidate has failed at
    every grid scale above the result's; a candidate passes a quick check on
    ``search.coarse_nodes`` nodes a segment, then the full trajectory and
    position-domain reference. The largest passing scale is then refined by
    bisection towards the next grid scale.

    When none passes and ``search.extend`` is set, the search tries what a user
    would before giving up, in this order (at most ``search.max_extra_candidates``
    more candidates): the other elbow branch of a closed-form IK, tool
    orientations with one end-effector axis along the plane's normal (``"pose"``
    and ``"planar"`` tasks on a spatial arm), other plane heights
    (``search.extra_heights`` times the reach about the first), and the first
    candidates at scales below ``search.first_min_scale``, down to ``search.min_scale``.

    The end-effector orientation: for the ``"planar"`` and ``"pose"`` tasks on a
    spatial arm, the tool orientation is first the one the arm has where the IK of
    the contour's start *position* lands (from the home angles, then random
    guesses), and is then held (``"pose"``) or its in-plane angle follows phi
    (``"planar"``); set ``search.tool`` to impose one. A planar arm uses
    ``search.tool`` or the identity.

    Parameters
    ----------
    robot : Robot
    contour : Contour
    kind : str, optional
        Task kind; default :func:`default_task_kind`.
    search : PlacementSearch
    ik : IKOptions
        The IK method and elbow branch of the study (the search's guesses replace theta0).
    lookup_margin : float
        The study's master lookup margin (for the reference check).

    Raises
    ------
    PlacementError
        If no candidate passes: a short report of the checks that failed most
        often, the candidates that came closest and what to try.
    """
    kind = _checked_kind(robot, kind or default_task_kind(robot))
    attempts = _Attempts(_context(robot, contour, kind, search, ik, lookup_margin))
    attempts.search_grid()
    if attempts.best is None:
        raise placement_error(robot, contour, kind, attempts.tried, attempts.failures, attempts.scales_tried,
                              fixed_scale=search.scale is not None,
                              budget=search.max_guesses if attempts.exhausted else None)
    return replace(attempts.refine(), candidates=attempts.tried)


def _checked_kind(robot, kind):
    """``kind``, if it names a task that ``robot`` has the joints for; else raises ContourError."""
    if kind not in TASKS:
        raise ContourError(f"unknown task {kind!r}; choose one of {', '.join(TASKS)}")
    dim = Task(kind).dim
    if dim > robot.nv:
        raise ContourError(f"the {kind!r} task prescribes {dim} coordinates; {robot.name} has {robot.nv} joints "
                           f"(use a task with at most {robot.nv}, e.g. 'planar_position' for a 2-joint arm)")
    return kind


def _plane_rotation(robot, kind, search):
    """The search's plane: (point on the master axis, rotation, whether the arm moves only in such planes).

    The rotation is ``search.rotation`` or :func:`~pdsc.motion.placement.workspace.master_plane`'s;
    raises ContourError for a rotation :class:`Placement` refuses or a 3-D task on a planar arm.
    """
    axis_point, R_master = master_plane(robot)
    R = R_master if search.rotation is None else np.asarray(search.rotation, dtype=float)
    default = Placement()
    if np.allclose(R, default.R, rtol=0, atol=1e-12):
        # The bundled arm's plane, exactly: the paper's placement, bit for bit.
        R = default.R
    Placement(rotation=_nested(R))  # validates a user's rotation
    planar = moves_in_plane(robot, R)
    if planar and kind in ("position", "pose"):
        raise ContourError(f"{robot.name} moves only in its plane, where the {kind!r} task (3-D position"
                           f"{' and orientation' if kind == 'pose' else ''}) is singular; use 'planar' or "
                           "'planar_position'")
    return axis_point, R, planar


@dataclass(frozen=True, eq=False)
class _Context:
    """What every candidate of one search shares (:func:`_context` computes it).

    Attributes
    ----------
    robot, contour, kind, search, ik, lookup_margin
        The arguments of :func:`place_contour`.
    R : (3, 3) ndarray
        The plane's orientation (columns e1, e2, normal).
    origin : (3,) ndarray
        The point of the plane from which contour coordinates are measured.
    planar : bool
        Whether the arm moves only in planes of orientation ``R``.
    r_max : float
        The arm's reach (:func:`~pdsc.motion.placement.workspace.reach`).
    heights : tuple of float
        The plane heights of the first candidates.
    c : (2,) ndarray
        The contour's centre (:func:`~pdsc.motion.placement.scaling.contour_centre`).
    base_tool : (3, 3) ndarray
        The tool orientation of a candidate that imposes none.
    lo, hi : ndarray
        The effective joint limits; ``free`` marks the joints unlimited both ways.
    free : ndarray of bool
    seeds : list of ndarray
        The IK start guesses: the home angles, then random ones.
    base_point : (3,) ndarray
        The first joint's position, from which the reach is measured.
    screen : str
        The IK engine on which candidates are checked first.
    compiled : bool
        Whether they are checked on the compiled twin of the coarse check (on the
        ``"native"`` screen, where it is built).
    """

    robot: object
    contour: Contour
    kind: str
    search: PlacementSearch
    ik: IKOptions
    lookup_margin: float
    R: np.ndarray
    origin: np.ndarray
    planar: bool
    r_max: float
    heights: tuple
    c: np.ndarray
    base_tool: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    free: np.ndarray
    seeds: list
    base_point: np.ndarray
    screen: str
    compiled: bool

    @property
    def n(self):
        """The plane's normal."""
        return self.R[:, 2]


def _context(robot, contour, kind, search, ik, lookup_margin) -> _Context:
    """The :class:`_Context` of a search of ``kind`` (a checked task kind)."""
    axis_point, R, planar = _plane_rotation(robot, kind, search)
    origin = axis_point if search.origin is None else np.asarray(search.origin, dtype=float)
    r_max = reach(robot)
    heights = plane_heights(robot, search, origin, R[:, 2], r_max, planar)
    c = contour_centre(contour)
    base_tool = np.eye(3) if search.tool is None else np.asarray(search.tool, dtype=float)
    lo, hi = effective_limits(robot, search.full_turn_unlimited)
    free = ~np.isfinite(lo) & ~np.isfinite(hi)
    rng = np.random.default_rng(search.rng_seed)
    seeds = [home_angles(robot)] + [robot.random_angles(rng) for _ in range(search.seeds - 1)]
    base_point = robot.model.jointPlacements[1].translation
    # Most candidates fail: the compiled IK rejects them faster. One that passes the
    # coarse check is checked again on the study's own engine, whose start, tool and
    # trajectory the result keeps.
    screen = search.screen_engine if kinematics.native_ik_available() else ik.engine
    return _Context(robot, contour, kind, search, ik, lookup_margin, R, origin, planar, r_max, heights, c, base_tool,
                    lo, hi, free, seeds, base_point, screen, screen == "native" and compiled_coarse_available())


#: What :meth:`_Candidate.check` returns for an IK start guess that lands on a start already checked.
_SEEN = object()
#: What :meth:`_Attempts._screened` returns where the compiled and the Python checks disagree on a node.
_UNDECIDED = object()


@dataclass(frozen=True, eq=False)
class _Candidate:
    """One option at one scale: its contour, plane, task and IK settings (:func:`_candidate` builds it).

    Attributes
    ----------
    ctx : _Context
    scaled : Contour
        The contour at ``scale``.
    scale : float
    number : int
        How many candidates the search has checked, this one included.
    start : (3,) ndarray
        The contour's start pose (x, y, phi) in the plane.
    plane : Placement
    task : Task
    ik : IKOptions
        The study's, with the option's elbow.
    method : {"closed_form", "dls"}
        The IK method (:func:`~pdsc.motion.placement.checks.ik_method`).
    derive_tool : bool
        Whether the tool orientation is the one the arm has at the IK of the start position (see
        :func:`place_contour`).
    """

    ctx: _Context
    scaled: Contour
    scale: float
    number: int
    start: np.ndarray
    plane: Placement
    task: Task
    ik: IKOptions
    method: str
    derive_tool: bool

    def start_on(self, engine, guess):
        """The IK of the contour's start (its position alone when the tool is derived) on ``engine`` from ``guess``."""
        try:
            return ik_dls(self.ctx.robot, Task("position", self.plane) if self.derive_tool else self.task,
                          self.start[None], guess, engine=engine)[0]
        except ContourError:
            raise Failure("IK failed at the start", f"no IK solution at the start (x, y) = "
                                                    f"({self.start[0]:.4f}, {self.start[1]:.4f})") from None

    def task_at(self, at_start):
        """The task checked from start angles ``at_start``: with the tool the arm has there when it is derived."""
        if not self.derive_tool:
            return self.task
        tool = _tool_at(self.ctx.robot, self.plane, at_start, self.start[2])
        return Task(self.ctx.kind, replace(self.plane, tool=_nested(tool)))

    def check(self, guess, starts, full):
        """Check the candidate from IK start guess ``guess``.

        A DLS start already in ``starts`` (up to turns of unlimited joints) returns
        :data:`_SEEN`; a new one is appended. Returns None when ``full`` is false
        and the coarse check passes on the screening engine, else the
        :class:`PlacementResult` of the study's engine. Raises Failure, with
        ``progress`` 1 when the coarse checks passed and the full check failed.
        """
        ctx, robot, search = self.ctx, self.ctx.robot, self.ctx.search
        coarse_passed = False
        try:
            task_k, at_start = self.task, guess
            if self.method == "dls":
                at_start = self.start_on(ctx.screen, guess)
                # Guesses that land on a start already checked (up to turns of unlimited
                # joints, which no check sees) would fail the same way.
                key = np.where(ctx.free, np.mod(at_start, 2 * np.pi), at_start)
                if starts and (np.abs(np.asarray(starts) - key) <= 1e-7).all(axis=1).any():
                    return _SEEN
                starts.append(key)
                task_k = self.task_at(at_start)
            theta0 = coarse_check(robot, self.scaled, task_k, at_start, self.method,
                                  replace(self.ik, engine=ctx.screen), search, ctx.lo, ctx.hi)
            coarse_passed = True
            if not full:
                return None
            if self.method == "dls" and ctx.screen != ctx.ik.engine:
                coarse_passed = False
                at_start = self.start_on(ctx.ik.engine, guess)
                task_k = self.task_at(at_start)
                theta0 = coarse_check(robot, self.scaled, task_k, at_start, self.method, self.ik, search, ctx.lo,
                                      ctx.hi)
                coarse_passed = True
            traj, sv, clearance = full_check(robot, self.scaled, task_k, theta0, self.ik, search, ctx.lo, ctx.hi,
                                             ctx.lookup_margin, search.min_singular_value)
            return PlacementResult(self.scaled, task_k, float(self.scale), tuple(float(x) for x in theta0), "auto",
                                   sv, clearance, self.number, traj,
                                   self.ik.elbow if self.method == "closed_form" else None)
        except Failure as exc:
            fail = exc
        except SegmentError as exc:
            fail = Failure("master reverses in a segment", str(exc))
        except ContourError as exc:
            fail = Failure("full trajectory check", str(exc))
        if coarse_passed:
            fail.progress = 1.0
        raise fail


def _candidate(ctx, opt, s, number, label, scaled, path, start) -> _Candidate:
    """Option ``opt`` at scale ``s`` (contour ``scaled``, its (x, y) ``path``); raises Failure beyond the reach."""
    R = ctx.R
    o = ctx.origin + opt.height * ctx.n + R[:, :2] @ (opt.centre_of(s) - ctx.c)
    plane = Placement(tuple(float(x) for x in o), _nested(R), _nested(ctx.base_tool if opt.tool is None else opt.tool))
    pts = plane.to_world(path)
    far = np.linalg.norm(pts - ctx.base_point, axis=1).max()
    if far > ctx.r_max * (1 - 1e-3):
        raise Failure("beyond the reach", f"a point {far:.3f} m from the base, reach {ctx.r_max:.3f} m",
                      option=label)
    task = Task(ctx.kind, plane)
    ik = ctx.ik if opt.elbow is None else replace(ctx.ik, elbow=opt.elbow)
    method = ik_method(ctx.robot, task, ik)
    derive_tool = (method == "dls" and not ctx.planar and ctx.kind in ("planar", "pose") and ctx.search.tool is None
                   and opt.tool is None)
    return _Candidate(ctx, scaled, s, number, start, plane, task, ik, method, derive_tool)


class _Attempts:
    """The candidates one search checks: how many, at which scales, their failures and the best result so far."""

    def __init__(self, ctx: _Context):
        self.ctx = ctx
        self.tried = 0
        self.guesses = 0  # IK start guesses checked (the budget's count)
        self.exhausted = False  # stopped at search.max_guesses
        self.scales_tried = set()
        self.failures = []
        self.best = None
        self.best_opt = None
        self._scaled = {}

    def at_scale(self, s):
        """The contour at scale ``s``, its path's (x, y) for the reach test and its start pose (cached by scale)."""
        if s not in self._scaled:
            ctx = self.ctx
            scaled = scale_contour(ctx.contour, s, ctx.c, ctx.search.duration_power) if s != 1.0 else ctx.contour
            self._scaled[s] = scaled, scaled.sample_path(50)[:, :2], scaled.pose(np.array([0.0])).p[0]
        return self._scaled[s]

    def attempt(self, opt: Option, s, full):
        """Check option ``opt`` at scale ``s`` from each IK start guess in turn (a closed form: the first only).

        Returns what the first guess that passes gives (:meth:`_Candidate.check`);
        raises the Failure of the guess that came closest when none passes.
        """
        self.tried += 1
        self.scales_tried.add(s)
        label = opt.label(s)
        scaled, path, start = self.at_scale(s)
        cand = _candidate(self.ctx, opt, s, self.tried, label, scaled, path, start)
        self.guesses += len(self.ctx.seeds) if cand.method == "dls" else 1
        if cand.method == "dls" and self.ctx.compiled:
            outcome = self._screened(cand, label, full)
            if outcome is not _UNDECIDED:
                return outcome
        closest, starts = None, []
        for g, guess in enumerate(self.ctx.seeds if cand.method == "dls" else self.ctx.seeds[:1]):
            try:
                outcome = cand.check(guess, starts, full)
            except Failure as fail:
                fail.option = label + (f", IK start guess {g + 1}" if cand.method == "dls" else "")
                if closest is None or fail.progress > closest.progress:
                    closest = fail
                continue
            if outcome is not _SEEN:
                return outcome
        raise closest  # at least the first guess was checked

    def _screened(self, cand, label, full):
        """:meth:`attempt` of a DLS candidate with its guesses screened on the compiled twin in one call.

        The same decisions guess by guess (:func:`~pdsc.motion.placement.checks.screen_guesses`):
        a guess that passes is checked as :meth:`_Candidate.check` checks it; of the others only
        the closest is stated, by the Python checks at the node where it failed
        (:func:`~pdsc.motion.placement.checks.coarse_failure`). Returns what :meth:`attempt`
        returns, or :data:`_UNDECIDED` where the Python checks pass that node (the Python loop
        then decides); raises the closest Failure.
        """
        ctx = self.ctx
        status, segment, node, sign, theta, starts = screen_guesses(
            ctx.robot, cand.scaled, cand.task, ctx.seeds, cand.start, cand.derive_tool, ctx.free, ctx.search, ctx.lo,
            ctx.hi)
        n, segments = ctx.search.coarse_nodes, len(cand.scaled.segments)
        closest, progress = None, -1.0  # a Failure, or the index of a guess whose failure is not stated yet
        for g, guess in enumerate(ctx.seeds):
            if status[g] == SEEN:
                continue
            if status[g] == PASSED:
                try:
                    outcome = cand.check(guess, [], full)
                except Failure as fail:
                    fail.option = f"{label}, IK start guess {g + 1}"
                    if closest is None or fail.progress > progress:
                        closest, progress = fail, fail.progress
                    continue
                if outcome is not _SEEN:
                    return outcome
                continue
            p = 0.0 if status[g] == START_FAILED else (segment[g] + node[g] / n) / segments
            if closest is None or p > progress:
                closest, progress = int(g), p
        if isinstance(closest, int):
            g = closest
            if status[g] == START_FAILED:
                closest = Failure("IK failed at the start", f"no IK solution at the start (x, y) = "
                                                            f"({cand.start[0]:.4f}, {cand.start[1]:.4f})")
            else:
                closest = coarse_failure(ctx.robot, cand.scaled, cand.task_at(starts[g]), ctx.search, ctx.lo, ctx.hi,
                                         status[g], segment[g], node[g], sign[g], theta[g])
                if closest is None:
                    return _UNDECIDED
            closest.option = f"{label}, IK start guess {g + 1}"
        raise closest  # at least the first guess was checked

    def run(self, options, scales, until=None):
        """Try each option at ``scales``, largest first, down to the best scale found so far.

        Stops with an option at its first passing scale, and altogether once a
        result has the first of ``scales`` or ``until`` candidates have been checked.
        """
        for opt in options:
            for s in scales:
                if self.best is not None and s <= self.best.scale * (1 + 1e-9):
                    break
                if (until is not None and self.tried >= until) or self.spent():
                    return
                try:
                    self.best, self.best_opt = self.attempt(opt, s, full=True), opt
                    break
                except Failure as exc:
                    self.failures.append(exc)
            if self.best is not None and self.best.scale >= scales[0]:
                return

    def spent(self):
        """Whether the next candidate's guesses would exceed the budget (``search.max_guesses``)."""
        if self.guesses + len(self.ctx.seeds) > self.ctx.search.max_guesses:
            self.exhausted = True
        return self.exhausted

    def run_by_scale(self, options, scales):
        """Try ``options`` at each of ``scales``, largest first, all options at one scale before the next.

        Stops at the first candidate that passes. The result is the one :meth:`run`
        finds on the same candidates: there each option stops at its own largest
        passing scale and a later one only replaces it at a strictly larger scale, so
        the result is the first option (in order) at the largest scale any passes, as
        here. Here no option is tried below that scale, so no full check of a result
        that a larger scale would replace is made. The failures are kept in :meth:`run`'s
        order (by option, then scale), so that a search that finds nothing reports the
        same.
        """
        failed = []
        try:
            for si, s in enumerate(scales):
                for oi, opt in enumerate(options):
                    if self.spent():
                        return
                    try:
                        self.best, self.best_opt = self.attempt(opt, s, full=True), opt
                        return
                    except Failure as exc:
                        failed.append((oi, si, exc))
        finally:
            self.failures += [exc for _, _, exc in sorted(failed, key=lambda f: f[:2])]

    def search_grid(self):
        """The first candidates at the grid's scales down to ``first_min_scale``, then the extended search."""
        ctx, search = self.ctx, self.ctx.search
        rules = [centre_rules(ctx.c, search, ctx.r_max, h, ctx.n, ctx.origin, ctx.base_point) for h in ctx.heights]
        first = [Option(h, name, rule) for h, hr in zip(ctx.heights, rules) for name, rule in hr]
        grid = search.scales()
        floor = max(search.first_min_scale, search.min_scale) * (1 - 1e-12)
        self.run_by_scale(first, [s for s in grid if s >= floor])
        if self.best is None and search.extend and search.scale is None:
            more = extra_options(ctx.robot, search, ctx.kind, ctx.ik, ctx.planar, ctx.heights, ctx.r_max, ctx.c,
                                 ctx.n, ctx.origin, ctx.base_point)
            self.run(more, grid, until=self.tried + search.max_extra_candidates)
            if self.best is None:
                self.run_by_scale(first, [s for s in grid if s < floor])

    def refine(self) -> PlacementResult:
        """The best result, its scale bisected towards the next larger grid scale (``search.refine_steps`` steps)."""
        best, search = self.best, self.ctx.search
        if search.scale is None and best.scale < search.max_scale:
            lo_s, hi_s = best.scale, min(best.scale / search.scale_factor, search.max_scale)
            for _ in range(search.refine_steps):
                if self.spent():
                    break
                mid = 0.5 * (lo_s + hi_s)
                try:
                    self.attempt(self.best_opt, mid, full=False)
                    lo_s = mid
                except Failure:
                    hi_s = mid
            if lo_s > best.scale and not self.spent():
                try:
                    best = self.attempt(self.best_opt, lo_s, full=True)
                except Failure:
                    pass
        return best
