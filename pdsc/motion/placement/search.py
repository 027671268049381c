"""Putting a contour into an arm's workspace: scaling, a plane, an automatic search.

The paper's contours are given in the plane of its 3R arm, in metres, relative
to the arm's base. Another arm needs them

- **scaled** (:func:`scale_contour`): a new :class:`~pdsc.motion.contours.Contour`
  whose geometry is shrunk or grown about its centre, durations kept or scaled;
- **placed** (:class:`~pdsc.model.kinematics.Placement`): the contour's plane put in
  the world by an origin and an orientation, with the end-effector orientation
  the task holds (the ``tool`` of the placement);
- **checked** (:func:`check_placement`): inverse kinematics along the whole
  path succeeds, the joints stay inside their limits, the task Jacobian stays
  away from singularities, the master joint moves monotonically inside every
  contour segment (else :class:`~pdsc.motion.reference.PositionDomainReference` would
  raise :class:`~pdsc.errors.SegmentError`), and no slave races the master
  (bounded |dq_s/dq_m|).

:func:`place_contour` searches candidate planes, heights, centres and scales for
the largest scale at which a placement passes every check, and raises
:class:`~pdsc.errors.ContourError` listing why the candidates failed when none
does.

**Reading**: the default plane is the one *normal to the master joint's axis*,
through that axis, with its x axis pointing from the axis towards the end
effector at the home configuration. For the paper's arm this is its own plane
(world x-z, normal -y), so the paper's placement comes out unchanged; for a
spatial arm with a vertical base axis it is a horizontal plane. In that plane a
straight segment that avoids the axis always turns the master monotonically,
and the paper's closed contours (circle, epitrochoid) wind once around it: the
two properties the position domain needs.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from pdsc.motion.contours import Contour, LineSegment, PathSample, Segment, TrochoidSegment
from pdsc.errors import ContourError, PlacementError, SegmentError
from pdsc.model import kinematics
from pdsc.model.kinematics import IK_ENGINES, TASKS, Placement, Task, ik_dls
from pdsc.motion.placement.checks import Failure, coarse_check, full_check, ik_method
from pdsc.motion.trajectory import IKOptions

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
WORLD = pin.ReferenceFrame.WORLD


# ------------------------------------------------------------------------ scaling
def contour_centre(contour: Contour, n_per_segment: int = 2001) -> np.ndarray:
    """Centre of a contour: the middle of the bounding box of its (x, y) path.

    Sampled densely; 2001 samples a segment include u = 1/4, 1/2, 3/4, so the
    bounding box of a circle is exact.
    """
    p = contour.sample_path(n_per_segment)[:, :2]
    return 0.5 * (p.min(axis=0) + p.max(axis=0))


@dataclass(frozen=True)
class ScaledSegment(Segment):
    """Any segment with its (x, y) scaled by ``scale`` about ``centre``; phi unchanged."""

    base: Segment
    scale: float
    centre: tuple
    duration: float

    def path(self, u):
        s = self.base.path(u)
        k = np.array([self.scale, self.scale, 1.0])
        c = np.array([self.centre[0], self.centre[1], 0.0])
        return PathSample(c + (s.p - c) * k, s.dp * k, s.ddp * k)


def _scale_segment(seg, scale, c, time_factor):
    duration = seg.duration * time_factor
    if isinstance(seg, LineSegment):
        def moved(pose):
            return (c[0] + scale * (pose[0] - c[0]), c[1] + scale * (pose[1] - c[1]), *pose[2:])
        return LineSegment(moved(seg.start), moved(seg.end), duration)
    if isinstance(seg, TrochoidSegment):
        # (R1 + R2) / R2 is scale-free, so the scaled curve is the same trochoid.
        return TrochoidSegment(seg.R1 * scale, seg.R2 * scale, seg.d * scale, c[0] + scale * (seg.a - c[0]),
                               c[1] + scale * (seg.b - c[1]), seg.phi, duration)
    return ScaledSegment(seg, float(scale), (float(c[0]), float(c[1])), duration)


def scale_contour(contour: Contour, scale: float, centre=None, duration_power: float = 0.0, name=None) -> Contour:
    """A contour with its geometry scaled by ``scale`` about its centre.

    Parameters
    ----------
    contour : Contour
    scale : float
        > 0; 1 returns an equal contour.
    centre : (2,) array_like, optional
        The fixed point of the scaling; default :func:`contour_centre`.
    duration_power : float
        Segment durations are multiplied by ``scale ** duration_power``: 0 (default)
        keeps them, so speeds scale with the contour and accelerations too; 1 keeps
        the speeds; 0.5 keeps the accelerations.
    name : str, optional
        Default: the contour's own name (the results stay keyed by it).

    Line segments stay :class:`LineSegment` and trochoids :class:`TrochoidSegment`
    (so their exact distance functions are kept); other segments are wrapped in
    :class:`ScaledSegment`.
    """
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0):
        raise ContourError(f"contour {contour.name!r}: scale must be finite and > 0, got {scale!r}")
    c = contour_centre(contour) if centre is None else np.asarray(centre, dtype=float)
    factor = scale ** float(duration_power)
    return Contour(name or contour.name, tuple(_scale_segment(s, scale, c, factor) for s in contour.segments),
                   contour.kind)


# ------------------------------------------------------------------------ the arm's geometry
def home_angles(robot) -> np.ndarray:
    """Joint angles zero, clipped into the joint limits (the reference configuration)."""
    lo, hi = robot.angle_limits
    return np.clip(np.zeros(robot.nv), lo, hi)


def _joint_id(robot, v_index):
    return next(j for j in range(1, robot.model.njoints) if robot.model.joints[j].idx_v == v_index)


def joint_axis(robot, v_index, theta=None):
    """World point on, and unit direction of, the axis of joint ``v_index`` at ``theta`` (default home)."""
    theta = home_angles(robot) if theta is None else np.asarray(theta, dtype=float)
    jid = _joint_id(robot, v_index)
    pin.computeJointJacobians(robot.model, robot.data, robot.configuration(theta))
    J = pin.getJointJacobian(robot.model, robot.data, jid, WORLD)
    axis = J[3:, v_index]
    return robot.data.oMi[jid].translation.copy(), axis / np.linalg.norm(axis)


def master_plane(robot, theta=None):
    """The default contour plane (see the module docstring): (point on the master axis, 3x3 rotation).

    The rotation's columns are e1 (from the axis towards the end effector), e2 = n x e1
    and n, the master's axis direction.
    """
    theta = home_angles(robot) if theta is None else theta
    point, n = joint_axis(robot, robot.master, theta)
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    d = robot.data.oMf[robot.ee_frame_id].translation - point
    e1 = d - (d @ n) * n
    if np.linalg.norm(e1) < 1e-6:
        # End effector on the axis (an arm standing upright): any perpendicular will do.
        ref = np.eye(3)[int(np.argmin(np.abs(n)))]
        e1 = ref - (ref @ n) * n
    e1 = e1 / np.linalg.norm(e1)
    return point, np.column_stack([e1, np.cross(n, e1), n])


def reach(robot, theta=None) -> float:
    """An upper bound of the end effector's distance from the first joint: the sum of the link lengths."""
    theta = home_angles(robot) if theta is None else theta
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    pts = [robot.data.oMi[j].translation for j in range(1, robot.model.njoints)]
    pts.append(robot.data.oMf[robot.ee_frame_id].translation)
    return float(sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))


def moves_in_plane(robot, rotation, n_samples=4, seed=0) -> bool:
    """Whether the end effector can only move in planes with this orientation (a planar arm)."""
    R = np.asarray(rotation, dtype=float)
    rng = np.random.default_rng(seed)
    for k in range(n_samples):
        th = home_angles(robot) if k == 0 else robot.random_angles(rng)
        J = pin.computeFrameJacobian(robot.model, robot.data, robot.configuration(th), robot.ee_frame_id, LWA)
        # Out-of-plane velocity and rotation about in-plane axes.
        if max(np.abs(R[:, 2] @ J[:3]).max(), np.abs(R[:, :2].T @ J[3:]).max()) > 1e-9:
            return False
    return True


def default_task_kind(robot) -> str:
    """The task a study uses on ``robot`` unless told otherwise.

    A planar arm: ``"planar"`` (position and angle in its plane, the paper's task)
    with 3 or more joints, ``"planar_position"`` with 2. A spatial arm: ``"pose"``
    with 6 or more joints, ``"position"`` with fewer.
    """
    if moves_in_plane(robot, master_plane(robot)[1]):
        return "planar" if robot.nv >= 3 else "planar_position"
    return "pose" if robot.nv >= 6 else "position"


def effective_limits(robot, full_turn_unlimited=True):
    """Joint limits for the placement check.

    **Reading**: a revolute joint whose URDF range is a full turn or more
    (``upper - lower >= 2 pi - 0.01``, so that the common +-3.14 counts) is read as unlimited when
    ``full_turn_unlimited``: such limits (the bundled arm's +-pi, UR's +-2 pi) say
    that the joint turns freely, and the paper's own circle turns the bundled arm's
    joint 1 through 6.3 rad.
    """
    lo, hi = (a.copy() for a in robot.angle_limits)
    if full_turn_unlimited:
        free = (hi - lo) >= 2 * np.pi - 0.01
        lo[free], hi[free] = -np.inf, np.inf
    return lo, hi


# ------------------------------------------------------------------------ the search
_AXES = {"x": (1.0, 0, 0), "-x": (-1.0, 0, 0), "y": (0, 1.0, 0), "-y": (0, -1.0, 0), "z": (0, 0, 1.0),
         "-z": (0, 0, -1.0)}


@dataclass(frozen=True)
class PlacementSearch:
    """Settings of the placement checks and of the automatic search.

    Parameters
    ----------
    rotation : 3x3 nested tuple or None
        Orientation of the contour's plane (columns e1, e2, normal); default
        :func:`master_plane`.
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
        How durations follow the scale (:func:`scale_contour`).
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
        See :func:`effective_limits`.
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
        bad = [a for a in self.tool_axes if a not in _AXES]
        if bad:
            raise ContourError(f"placement search: unknown tool axis {bad[0]!r}; choose from {', '.join(_AXES)}")
        if self.coarse_nodes < 3 or self.seeds < 1:
            raise ContourError("placement search: coarse_nodes must be >= 3 and seeds >= 1")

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
    :func:`master_plane`), the centres being (1) the contour's coordinates scaled
    about the plane origin (a homothety about the master axis: the paper's contours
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
    kind = kind or default_task_kind(robot)
    if kind not in TASKS:
        raise ContourError(f"unknown task {kind!r}; choose one of {', '.join(TASKS)}")
    dim = Task(kind).dim
    if dim > robot.nv:
        raise ContourError(f"the {kind!r} task prescribes {dim} coordinates; {robot.name} has {robot.nv} joints "
                           f"(use a task with at most {robot.nv}, e.g. 'planar_position' for a 2-joint arm)")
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
    origin = axis_point if search.origin is None else np.asarray(search.origin, dtype=float)
    n = R[:, 2]
    r_max = reach(robot)
    heights = _heights(robot, search, origin, n, r_max, planar)
    c = contour_centre(contour)
    base_tool = np.eye(3) if search.tool is None else np.asarray(search.tool, dtype=float)
    lo, hi = effective_limits(robot, search.full_turn_unlimited)
    free = ~np.isfinite(lo) & ~np.isfinite(hi)
    rng = np.random.default_rng(search.rng_seed)
    seeds = [home_angles(robot)] + [robot.random_angles(rng) for _ in range(search.seeds - 1)]
    base_point = robot.model.jointPlacements[1].translation
    failures, scales_tried = [], set()
    tried = 0

    # Most candidates fail: the compiled IK rejects them faster. One that passes the
    # coarse check is checked again on the study's own engine, whose start, tool and
    # trajectory the result keeps.
    screen = search.screen_engine if kinematics.native_ik_available() else ik.engine

    @functools.lru_cache(maxsize=None)
    def at_scale(s):
        """The contour at scale ``s``, its path's (x, y) for the reach test and its start pose."""
        scaled = scale_contour(contour, s, c, search.duration_power) if s != 1.0 else contour
        return scaled, scaled.sample_path(50)[:, :2], scaled.pose(np.array([0.0])).p[0]

    def attempt(opt: _Option, s, full):
        nonlocal tried
        tried += 1
        scales_tried.add(s)
        label = opt.label(s)
        scaled, path, start = at_scale(s)
        o = origin + opt.height * n + R[:, :2] @ (opt.centre_of(s) - c)
        plane = Placement(tuple(float(x) for x in o), _nested(R), _nested(base_tool if opt.tool is None else opt.tool))
        pts = plane.to_world(path)
        far = np.linalg.norm(pts - base_point, axis=1).max()
        if far > r_max * (1 - 1e-3):
            raise Failure("beyond the reach", f"a point {far:.3f} m from the base, reach {r_max:.3f} m",
                          option=label)
        task = Task(kind, plane)
        ik_k = ik if opt.elbow is None else replace(ik, elbow=opt.elbow)
        method = ik_method(robot, task, ik_k)
        derive_tool = (method == "dls" and not planar and kind in ("planar", "pose") and search.tool is None
                       and opt.tool is None)

        def start_on(engine, guess):
            try:
                return ik_dls(robot, Task("position", plane) if derive_tool else task, start[None], guess,
                              engine=engine)[0]
            except ContourError:
                raise Failure("IK failed at the start", f"no IK solution at the start (x, y) = "
                                                        f"({start[0]:.4f}, {start[1]:.4f})") from None

        def task_at(at_start):
            if not derive_tool:
                return task
            return Task(kind, replace(plane, tool=_nested(_tool_at(robot, plane, at_start, start[2]))))

        closest, starts = None, []
        for g, guess in enumerate(seeds if method == "dls" else seeds[:1]):
            coarse_passed = False
            try:
                task_k, at_start = task, guess
                if method == "dls":
                    at_start = start_on(screen, guess)
                    # Guesses that land on a start already checked (up to turns of unlimited
                    # joints, which no check sees) would fail the same way.
                    key = np.where(free, np.mod(at_start, 2 * np.pi), at_start)
                    if starts and (np.abs(np.asarray(starts) - key) <= 1e-7).all(axis=1).any():
                        continue
                    starts.append(key)
                    task_k = task_at(at_start)
                theta0 = coarse_check(robot, scaled, task_k, at_start, method, replace(ik_k, engine=screen), search,
                                      lo, hi)
                coarse_passed = True
                if not full:
                    return None
                if method == "dls" and screen != ik.engine:
                    coarse_passed = False
                    at_start = start_on(ik.engine, guess)
                    task_k = task_at(at_start)
                    theta0 = coarse_check(robot, scaled, task_k, at_start, method, ik_k, search, lo, hi)
                    coarse_passed = True
                traj, sv, clearance = full_check(robot, scaled, task_k, theta0, ik_k, search, lo, hi,
                                                 lookup_margin, search.min_singular_value)
                return PlacementResult(scaled, task_k, float(s), tuple(float(x) for x in theta0), "auto", sv,
                                       clearance, tried, traj, ik_k.elbow if method == "closed_form" else None)
            except Failure as exc:
                fail = exc
            except SegmentError as exc:
                fail = Failure("master reverses in a segment", str(exc))
            except ContourError as exc:
                fail = Failure("full trajectory check", str(exc))
            if coarse_passed:
                fail.progress = 1.0
            fail.option = label + (f", IK start guess {g + 1}" if method == "dls" else "")
            if closest is None or fail.progress > closest.progress:
                closest = fail
        raise closest  # at least the first guess was checked

    best, best_opt = None, None

    def run(options, scales, until=None):
        nonlocal best, best_opt
        for opt in options:
            for s in scales:
                if best is not None and s <= best.scale * (1 + 1e-9):
                    break
                if until is not None and tried >= until:
                    return
                try:
                    best, best_opt = attempt(opt, s, full=True), opt
                    break
                except Failure as exc:
                    failures.append(exc)
            if best is not None and best.scale >= scales[0]:
                return

    rules = [_centre_rules(c, search, r_max, h, n, origin, base_point) for h in heights]
    first = [_Option(h, name, rule) for h, hr in zip(heights, rules) for name, rule in hr]
    grid = search.scales()
    floor = max(search.first_min_scale, search.min_scale) * (1 - 1e-12)
    run(first, [s for s in grid if s >= floor])
    if best is None and search.extend and search.scale is None:
        more = _extra_options(robot, search, kind, ik, planar, heights, r_max, c, n, origin, base_point)
        run(more, grid, until=tried + search.max_extra_candidates)
        if best is None:
            run(first, [s for s in grid if s < floor])
    if best is None:
        raise _placement_error(robot, contour, kind, tried, failures, scales_tried)
    if search.scale is None and best.scale < search.max_scale:
        lo_s, hi_s = best.scale, min(best.scale / search.scale_factor, search.max_scale)
        for _ in range(search.refine_steps):
            mid = 0.5 * (lo_s + hi_s)
            try:
                attempt(best_opt, mid, full=False)
                lo_s = mid
            except Failure:
                hi_s = mid
        if lo_s > best.scale:
            try:
                best = attempt(best_opt, lo_s, full=True)
            except Failure:
                pass
    return replace(best, candidates=tried)


def _heights(robot, search, origin, n, r_max, planar):
    if search.heights is not None:
        return tuple(float(h) for h in search.heights)
    th = home_angles(robot)
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(th))
    if planar or search.origin is not None:
        # The arm's own plane: where its end effector is.
        return (float((robot.data.oMf[robot.ee_frame_id].translation - origin) @ n),) if planar else (0.0,)
    shoulder = origin
    for j in range(robot.nv):
        if j == robot.master:
            continue
        p, a = joint_axis(robot, j, th)
        if abs(a @ n) < 1 - 1e-6:
            shoulder = p
            break
    h0 = float((shoulder - origin) @ n)
    return (h0, h0 - 0.3 * r_max, h0 + 0.3 * r_max)


def _centre_rules(c, search, r_max, h, n, origin, base_point):
    """(name, function scale -> where the contour's centre goes, in plane coordinates about the origin)."""
    # With its centre on the axis a closed contour winds once around it (about its
    # own centre the epitrochoid's polar angle grows monotonically).
    rules = [("scaled about the axis", lambda s: s * c), ("as given", lambda s: c),
             ("on the axis", lambda s: np.zeros(2))]
    # In-plane reach at this height, from the base.
    off = (origin + h * n - base_point) @ n
    r_plane = np.sqrt(max(r_max**2 - off**2, 0.0))
    angle0 = np.arctan2(c[1], c[0]) if np.linalg.norm(c) > 1e-9 else 0.0
    for k in range(search.ring_directions):
        a = angle0 + 2 * np.pi * k / search.ring_directions
        p = search.ring_radius * r_plane * np.array([np.cos(a), np.sin(a)])
        rules.append((f"at ({p[0]:.2f}, {p[1]:.2f}) m", lambda s, p=p: p))
    return rules


@dataclass(frozen=True)
class _Option:
    """One way of placing a contour, but for its scale."""

    height: float
    centre: str
    centre_of: object
    tool: np.ndarray | None = None
    tool_name: str = ""
    elbow: int | None = None

    def label(self, scale):
        out = f"scale {scale:.3g}, plane height {self.height:+.3f} m, centre {self.centre}"
        if self.tool_name:
            out += f", tool {self.tool_name}"
        if self.elbow is not None:
            out += f", elbow {self.elbow:+d}"
        return out


def _tool_with_axis_along_normal(axis):
    """A tool orientation (plane frame <- end-effector frame) taking end-effector ``axis`` to the plane's -normal."""
    return pin.Quaternion.FromTwoVectors(np.asarray(_AXES[axis], dtype=float),
                                         np.array([0.0, 0.0, -1.0])).matrix()


def _extra_options(robot, search, kind, ik, planar, heights, r_max, c, n, origin, base_point):
    """What a user would try next: the other elbow, tools along the normal, other heights."""
    rules = {h: _centre_rules(c, search, r_max, h, n, origin, base_point)[:3] for h in heights}
    out = []
    if ik.method in ("auto", "closed_form") and kind == "planar" and robot.nv == 3:
        out += [_Option(h, name, rule, elbow=-ik.elbow) for h in heights
                for name, rule in _centre_rules(c, search, r_max, h, n, origin, base_point)]
    if not planar and kind in ("pose", "planar") and search.tool is None:
        h = heights[0]
        out += [_Option(h, name, rule, _tool_with_axis_along_normal(a), f"{a} along -normal")
                for a in search.tool_axes for name, rule in rules[h]]
    if not planar and search.heights is None and search.origin is None:
        for k in search.extra_heights:
            h = heights[0] + k * r_max
            out += [_Option(h, name, rule) for name, rule in _centre_rules(c, search, r_max, h, n, origin,
                                                                           base_point)[:3]]
    return out


_FEWER = {"pose": "position", "planar": "planar_position"}


def _hint(reason, kind):
    """What to try when the check ``reason`` fails."""
    fewer = f"the {_FEWER[kind]!r} task (--task {_FEWER[kind]})" if kind in _FEWER else None
    if reason.startswith(("beyond the reach", "full trajectory")):
        return "a smaller contour (--max-scale)"
    if reason.startswith("IK failed"):
        return "a plane of your own (--placement given --origin X Y Z --plane-x ... --plane-y ...)"
    if reason.startswith("joint limit"):
        return fewer or "a plane of your own (--placement given --origin X Y Z ...)"
    if reason.startswith("near a singularity"):
        return fewer or "another plane (--plane-x ... --plane-y ...)"
    return "another master joint (--master)"


def _placement_error(robot, contour, kind, tried, failures, scales) -> PlacementError:
    """The report of a search that found nothing: checks most often failed, closest candidates, what to try."""
    tally = {}
    for f in failures:
        tally.setdefault(f.reason, []).append(f)
    ranked = sorted(tally.items(), key=lambda kv: -len(kv[1]))
    table = [{"reason": r, "count": len(fs), "example": str(fs[0]), "example_option": fs[0].option}
             for r, fs in ranked]
    closest, seen = [], set()
    for f in sorted(failures, key=lambda f: -f.progress):
        if f.reason not in seen and len(closest) < 3 and f.progress > 0:
            seen.add(f.reason)
            closest.append({"progress": round(float(f.progress), 3), "option": f.option, "reason": f.reason,
                            "message": str(f)})
    tips = list(dict.fromkeys(_hint(r, kind) for r in [c["reason"] for c in closest] + [t["reason"] for t in table]))
    lines = [f"no placement of contour {contour.name!r} on {robot.name} ({kind} task, master "
             f"{robot.joint_names[robot.master]!r}): {tried} candidates failed, scales {min(scales):.3g}.."
             f"{max(scales):.3g}", "checks failed most often (candidates), with an example:"]
    lines += [f"  {t['reason']} ({t['count']}): {t['example']}" for t in table[:4]]
    if len(table) > 4:
        lines.append("  also " + ", ".join(f"{t['reason']} ({t['count']})" for t in table[4:]))
    if closest:
        lines.append("closest candidates (share of the path that passed the checks):")
        lines += [f"  {c['progress']:.0%}: {c['option']} -> {c['message']}" for c in closest]
    lines.append("try " + "; or ".join(tips))
    return PlacementError("\n".join(lines), contour.name, robot.name, tried, table, closest, tips)
