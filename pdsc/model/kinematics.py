"""Kinematics on the Pinocchio model: forward kinematics, task Jacobians, inverse kinematics.

A contour lives in a plane (its coordinates x, y, phi); a :class:`Placement`
puts that plane in the world. A :class:`Task` says which end-effector
coordinates the contour prescribes:

- ``"planar"``: in-plane position and in-plane orientation phi (3 rows), the
  task of the paper's 3R arm;
- ``"position"``: 3-D position (contour in the plane, zero out of it), the
  orientation left free;
- ``"pose"``: 3-D position and the full orientation, the in-plane angle phi
  composed with a fixed tool orientation;
- ``"planar_position"``: in-plane position only (2 rows), for a 2-joint planar
  arm, whose out-of-plane row of the ``"position"`` task is identically zero.

Inverse kinematics is closed-form for a planar 3R arm (:func:`ik_planar_3r`,
selectable elbow branch) and damped least squares on Pinocchio's frame
Jacobian for any arm (:func:`ik_dls`), warm-started along a path.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from pdsc.errors import ContourError, RobotModelError
from pdsc.model.robot import model_text

from pdsc.util.compiled import native as _native

__all__ = [
    "LWA",
    "Placement",
    "TASKS",
    "Task",
    "ee_placement",
    "ee_positions",
    "ee_jacobian",
    "Planar3R",
    "ik_planar_3r",
    "IK_ENGINES",
    "ik_dls",
    "min_norm_flow",
    "node_derivatives",
    "native_ik_available",
    "task_kinematics",
]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_EYE3 = np.eye(3)


@dataclass(frozen=True)
class Placement:
    """Where the contour's plane sits in the world.

    A contour point (x, y) is the world point ``origin + x * e1 + y * e2`` with
    ``e1, e2`` the first two columns of ``rotation``; the plane's normal is
    ``n = e1 x e2`` and phi turns about it. Default: the world x-z plane with
    phi about -y (the bundled arm's plane: the paper's (x, y) is the world's (x, z)).
    ``tool`` is the end-effector's orientation relative to the in-plane frame,
    used by the ``"pose"`` task.
    """

    origin: tuple = (0.0, 0.0, 0.0)
    rotation: tuple = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))
    tool: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    def __post_init__(self):
        R = np.asarray(self.rotation, dtype=float)
        # np.allclose(R.T R, I, atol=1e-9) (rtol 1e-5 on the diagonal), without its overhead.
        if (R.shape != (3, 3) or not (np.abs(R.T @ R - _EYE3) <= 1e-9 + 1e-5 * _EYE3).all()
                or np.linalg.det(R) < 0):
            raise ContourError(f"placement rotation must be a 3x3 rotation matrix; got {R.tolist()}")

    # The arrays of the tuples, made once: the IK evaluates a task hundreds of thousands
    # of times in a placement search. Read-only, as the tuples they stand for.
    @functools.cached_property
    def R(self):
        return _frozen(self.rotation)

    @functools.cached_property
    def _origin(self):
        return _frozen(self.origin)

    @functools.cached_property
    def _tool(self):
        return _frozen(self.tool)

    def to_world(self, xy):
        """World points (N, 3) of plane points (N, 2)."""
        xy = np.atleast_2d(xy)
        return self._origin + xy[:, :1] * self.R[:, 0] + xy[:, 1:2] * self.R[:, 1]

    def to_plane(self, points):
        """Plane coordinates (N, 2) of world points (N, 3) (the out-of-plane part dropped)."""
        d = np.atleast_2d(points) - np.asarray(self.origin)
        return d @ self.R[:, :2]

    def out_of_plane(self, points):
        return (np.atleast_2d(points) - np.asarray(self.origin)) @ self.R[:, 2]

    def orientation(self, phi, tool=None):
        """World orientation of the end effector for in-plane angle phi (with ``tool``, a 3x3
        rotation, instead of the placement's own)."""
        # In the plane's frame, phi is a rotation about its normal (third axis), taking e1 to e2.
        c, s = np.cos(phi), np.sin(phi)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return self.R @ Rz @ (self._tool if tool is None else tool)


def _frozen(values):
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


TASKS = ("planar", "position", "pose", "planar_position")
_ROWS = {"planar": [0, 1, 5], "position": [0, 1, 2], "pose": [0, 1, 2, 3, 4, 5], "planar_position": [0, 1]}


@dataclass(frozen=True)
class Task:
    """The end-effector coordinates a contour prescribes, in a placed plane."""

    kind: str = "planar"
    placement: Placement = field(default_factory=Placement)

    def __post_init__(self):
        if self.kind not in TASKS:
            raise ContourError(f"unknown task {self.kind!r}; choose one of {', '.join(TASKS)}")

    @property
    def dim(self) -> int:
        return {"planar": 3, "position": 3, "pose": 6, "planar_position": 2}[self.kind]

    # Task coordinates are expressed in the plane's frame (e1, e2, n): in-plane
    # position first, then out-of-plane position, then angular rates about e1, e2, n.
    def _rows(self):
        return _ROWS[self.kind]

    def residual(self, robot, theta, pose):
        """Task error (desired - actual) at joint angles ``theta`` for a desired (x, y, phi)."""
        q = robot.configuration(theta)
        pin.framesForwardKinematics(robot.model, robot.data, q)
        oMf = robot.data.oMf[robot.ee_frame_id]
        P = self.placement
        R = P.R
        des_p = P._origin + pose[0] * R[:, 0] + pose[1] * R[:, 1]  # P.to_world, for one point
        lin = R.T @ (des_p - oMf.translation)
        if self.kind == "position" or self.kind == "planar_position":
            return lin[:3 if self.kind == "position" else 2]
        R_des = P.orientation(pose[2])
        # log3(R_des R^T) is the world rotation vector taking the actual orientation to the desired.
        ang = R.T @ pin.log3(R_des @ oMf.rotation.T)
        if self.kind == "planar":
            d = pose[2] - self.planar_angle(oMf.rotation)
            ang[2] = np.arctan2(np.sin(d), np.cos(d))
        return np.concatenate([lin, ang])[self._rows()]

    def planar_angle(self, R_ee):
        """In-plane angle of an end-effector orientation (angle of its tool x axis in the plane)."""
        x_axis = self.placement.R.T @ R_ee @ self.placement._tool.T[:, 0]
        return np.arctan2(x_axis[1], x_axis[0])

    def jacobian(self, robot, theta):
        """Task Jacobian (dim x nv) in the plane's frame."""
        q = robot.configuration(theta)
        J = pin.computeFrameJacobian(robot.model, robot.data, q, robot.ee_frame_id, LWA)
        R = self.placement.R
        Jp = np.vstack([R.T @ J[:3], R.T @ J[3:]])
        return Jp[self._rows()]

    def drift(self, robot, theta, theta_dot):
        """Jdot(theta, theta_dot) theta_dot in task coordinates: the task acceleration at zero joint acceleration."""
        q = robot.configuration(theta)
        v = np.asarray(theta_dot, dtype=float)
        pin.forwardKinematics(robot.model, robot.data, q, v, np.zeros(robot.nv))
        pin.updateFramePlacements(robot.model, robot.data)
        a = pin.getFrameClassicalAcceleration(robot.model, robot.data, robot.ee_frame_id, LWA)
        R = self.placement.R
        return np.concatenate([R.T @ a.linear, R.T @ a.angular])[self._rows()]

    def jacobian_rate(self, robot, theta, theta_dot):
        """Time derivative of the task Jacobian along ``theta_dot`` (dim x nv), in the plane's frame."""
        q = robot.configuration(theta)
        pin.computeJointJacobiansTimeVariation(robot.model, robot.data, q, np.asarray(theta_dot, dtype=float))
        pin.updateFramePlacements(robot.model, robot.data)
        dJ = pin.getFrameJacobianTimeVariation(robot.model, robot.data, robot.ee_frame_id, LWA)
        R = self.placement.R
        return np.vstack([R.T @ dJ[:3], R.T @ dJ[3:]])[self._rows()]

    def rates(self, velocities):
        """Task-space rates (N, dim) of plane (x, y, phi) rates (N, 3), as :meth:`desired` lifts one."""
        v = np.atleast_2d(velocities)
        full = np.zeros((len(v), 6))
        full[:, [0, 1, 5]] = v
        return full[:, self._rows()]

    def desired(self, pose, velocity, acceleration):
        """Task-space desired value rates (velocity, acceleration) of plane (x, y, phi) rates."""
        def lift(v):
            full = np.array([v[0], v[1], 0.0, 0.0, 0.0, v[2]])
            return full[self._rows()]
        return lift(velocity), lift(acceleration)


# ------------------------------------------------------------------------ forward kinematics
def ee_placement(robot, theta) -> pin.SE3:
    """World placement of the end-effector frame."""
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    return pin.SE3(robot.data.oMf[robot.ee_frame_id])


def ee_positions(robot, thetas):
    """World positions (N, 3) of the end effector along joint angles (N, nv).

    Computed by the compiled module in one call (``src/native/kinematics.cpp``, the
    same Pinocchio algorithms), else by a Python loop over the samples.
    """
    thetas = np.asarray(thetas, dtype=float)
    if _native is not None and thetas.ndim == 2 and thetas.shape[1] == robot.nv:
        return _frame_positions(model_text(robot.model), robot.ee_frame_id)(thetas)
    out = np.empty((len(thetas), 3))
    for i, th in enumerate(thetas):
        pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(th))
        out[i] = robot.data.oMf[robot.ee_frame_id].translation
    return out


@functools.lru_cache(maxsize=16)
def _frame_positions(text, frame_id):
    # Keyed by the serialized model: a model changed in place gets a new one.
    return _native.FramePositions(text, frame_id)


def ee_jacobian(robot, theta, frame=LWA):
    """6 x nv frame Jacobian of the end effector (default LOCAL_WORLD_ALIGNED)."""
    return pin.computeFrameJacobian(robot.model, robot.data, robot.configuration(theta), robot.ee_frame_id, frame)


# ------------------------------------------------------------------------ inverse kinematics
@dataclass(frozen=True)
class Planar3R:
    """Link lengths of a planar 3R arm read off its model, for closed-form IK."""

    l1: float
    l2: float
    l3: float

    @classmethod
    def of(cls, robot, task):
        """Check that ``robot`` is a planar 3R arm in the task's plane and read its lengths."""
        if robot.nv != 3 or task.kind != "planar":
            raise RobotModelError(f"{robot.source}: closed-form IK needs a 3-joint arm and the planar task")
        th0 = np.zeros(3)
        J = task.jacobian(robot, th0)
        J6 = ee_jacobian(robot, th0)
        full = np.vstack([task.placement.R.T @ J6[:3], task.placement.R.T @ J6[3:]])
        if np.abs(full[[2, 3, 4]]).max() > 1e-9 or not np.allclose(J[2], 1.0, atol=1e-9):
            raise RobotModelError(f"{robot.source}: not a planar 3R arm with joint axes normal to the task plane")
        pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(th0))
        origins = [robot.data.oMi[j].translation for j in (1, 2, 3)] + [robot.data.oMf[robot.ee_frame_id].translation]
        # The closed form measures (x, y) from joint 1 with the stretched arm along the
        # plane's x axis and phi = q1 + q2 + q3: a plane placed elsewhere needs DLS.
        xy = task.placement.to_plane(np.array(origins))
        steps = np.diff(xy, axis=0)
        phi0 = task.planar_angle(robot.data.oMf[robot.ee_frame_id].rotation)
        if np.abs(xy[0]).max() > 1e-9 or np.abs(steps[:, 1]).max() > 1e-9 or steps[:, 0].min() <= 0 or abs(phi0) > 1e-9:
            raise RobotModelError(f"{robot.source}: the task plane's origin is not on joint 1's axis, or its x axis "
                                  "not along the stretched arm: no closed-form IK")
        l = [float(np.linalg.norm(b - a)) for a, b in zip(origins[:-1], origins[1:])]
        return cls(*l)


def ik_planar_3r(geometry: Planar3R, poses, elbow=+1, times=None):
    """Closed-form IK of a planar 3R arm along poses (N, 3) of (x, y, phi).

    Parameters
    ----------
    elbow : {+1, -1}
        Sign of q2. **Reading**: the paper does not state the branch; q2 >= 0
        (+1) keeps the master monotonic inside every segment of the paper's
        contours (``docs/readings.md#elbow-branch``), so it is the default.
    times : array, optional
        Times of the poses, only to name the first unreachable one in the error.

    Returns
    -------
    (N, 3) joint angles, unwrapped along the sequence (no 2 pi jumps).
    """
    if elbow not in (1, -1):
        raise ContourError(f"elbow must be +1 or -1; got {elbow!r}")
    poses = np.atleast_2d(poses)
    l1, l2, l3 = geometry.l1, geometry.l2, geometry.l3
    wx = poses[:, 0] - l3 * np.cos(poses[:, 2])
    wy = poses[:, 1] - l3 * np.sin(poses[:, 2])
    c2 = (wx**2 + wy**2 - l1**2 - l2**2) / (2 * l1 * l2)
    # |c2| -> 1 is the stretched/folded singularity, where the elbow branch cannot be kept.
    bad = np.flatnonzero(np.abs(c2) > 1 - 1e-9)
    if bad.size:
        i = bad[0]
        when = f"t = {times[i]:.4f} s, " if times is not None else ""
        what = "outside the workspace" if abs(c2[i]) > 1 else "at a singularity (arm stretched or folded)"
        raise ContourError(f"pose unreachable: {when}(x, y, phi) = ({poses[i, 0]:.4f}, {poses[i, 1]:.4f}, "
                           f"{poses[i, 2]:.4f}) is {what}")
    q2 = elbow * np.arccos(c2)
    q1 = np.arctan2(wy, wx) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    q3 = poses[:, 2] - q1 - q2
    return np.unwrap(np.stack([q1, q2, q3], 1), axis=0)


#: Where the DLS steps run: ``"python"`` (NumPy on Pinocchio's Python bindings) or
#: ``"native"`` (``src/native/kinematics.cpp``, the same steps on Pinocchio's C++ API).
IK_ENGINES = ("python", "native")


def ik_dls(robot, task, poses, theta0, times=None, tol=1e-12, max_iter=200, damping=1e-3, engine="python"):
    """Damped-least-squares IK along poses (N, 3), warm-started from the previous solution.

    Each pose is solved by Levenberg-Marquardt steps ``dq = J^T (J J^T + lam^2 I)^-1 e``
    with ``lam`` shrinking as the error falls (Gauss-Newton near the solution,
    so the result is exact to ``tol``), starting from the previous pose's solution
    so the path is continuous. Raises :class:`ContourError` with the first pose
    (and time) that does not converge.

    ``engine`` (:data:`IK_ENGINES`): the compiled steps agree with the Python ones to
    about 1e-14 rad, not bit for bit (LAPACK's and Eigen's sums are ordered
    differently).

    Returns
    -------
    (N, nv) joint angles.
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    theta0 = np.asarray(theta0, dtype=float)
    solver = _task_solver(robot, task, engine)
    if solver is not None:
        out, solved = solver.dls_path(poses, theta0, tol, max_iter, damping)
    else:
        out, solved = np.empty((len(poses), robot.nv)), len(poses)
        theta = theta0.copy()
        for i, pose in enumerate(poses):
            theta = _dls_solve(robot, task, pose, theta, tol, max_iter, damping)
            if theta is None:
                solved = i
                break
            out[i] = theta
    if solved < len(poses):
        raise _unreachable(robot, poses[solved], None if times is None else times[solved])
    # A solve from a distant guess can land several turns away (the bundled arm's q2
    # at 4 pi + 2.3 from theta0 = 0, outside its limits); revolute joints are 2 pi
    # periodic, so shift the whole continuous path to the turn nearest the guess.
    return out - 2 * np.pi * np.round((out[0] - theta0) / (2 * np.pi))


def min_norm_flow(robot, task, rates_a, rates_m, rates_b, h, poses, theta0, times=None, tol=1e-12, max_iter=200,
                  damping=1e-3, engine="python"):
    """Joint nodes of a redundant arm along the minimum-norm flow theta' = J^+ v(u).

    From ``theta0`` (node 0), each node i >= 1 is one RK4 step of length ``h[i-1]``
    with the task rates v at the step's start, middle and end (rows i-1 of
    ``rates_a``, ``rates_m``, ``rates_b``, each (N-1, task dim)), then polished by
    :func:`ik_dls` to ``poses[i]`` from the RK4 value, on ``engine`` (see :func:`ik_dls`).

    Returns
    -------
    (N, nv) joint angles. Raises :class:`ContourError` at the first node whose
    polish does not converge.
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    theta = np.asarray(theta0, dtype=float)
    solver = _task_solver(robot, task, engine)
    if solver is not None:
        out, solved = solver.flow_path(rates_a, rates_m, rates_b, np.asarray(h, dtype=float), poses, theta, tol,
                                       max_iter, damping)
        if solved < len(poses):
            raise _unreachable(robot, poses[solved], None if times is None else times[solved])
        return out
    out = [theta]
    for i in range(1, len(poses)):
        hi = h[i - 1]
        k1 = _flow_rate(robot, task, theta, rates_a[i - 1])
        k2 = _flow_rate(robot, task, theta + hi / 2 * k1, rates_m[i - 1])
        k3 = _flow_rate(robot, task, theta + hi / 2 * k2, rates_m[i - 1])
        k4 = _flow_rate(robot, task, theta + hi * k3, rates_b[i - 1])
        theta = theta + hi / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        theta = ik_dls(robot, task, poses[i:i + 1], theta, None if times is None else times[i:i + 1], tol, max_iter,
                       damping, "python")[0]
        out.append(theta)
    return np.array(out)


def node_derivatives(robot, task, thetas, rates, accelerations):
    """On the ``"native"`` engine: per node, the task Jacobian's smallest singular value, theta' and theta''.

    theta' = J^+ v and theta'' = J^+ (a - Jdot theta') (+ the minimum-norm flow's
    null-space term (I - J^+ J) Jdot^T (J J^T)^-1 v on a redundant arm), at joint
    angles ``thetas`` (N, nv) with task rates and accelerations (N, dim): what
    :class:`pdsc.motion.trajectory.JointTrajectory` computes node by node in Python.

    Returns
    -------
    sv (N,), d1 (N, nv), d2 (N, nv)
    """
    return _task_solver(robot, task, "native").node_derivatives(np.asarray(thetas, dtype=float),
                                                               np.asarray(rates, dtype=float),
                                                               np.asarray(accelerations, dtype=float))


def _flow_rate(robot, task, theta, rate):
    return np.linalg.lstsq(task.jacobian(robot, theta), rate, rcond=None)[0]


def _unreachable(robot, pose, time):
    when = f"t = {time:.4f} s, " if time is not None else ""
    return ContourError(f"pose unreachable for {robot.name}: {when}(x, y, phi) = ({pose[0]:.4f}, {pose[1]:.4f}, "
                        f"{pose[2]:.4f}); IK did not converge (outside the workspace or singular)")


def native_ik_available() -> bool:
    """Whether the ``"native"`` IK engine is built (a module compiled without it has no TaskKinematics)."""
    return hasattr(_native, "TaskKinematics")


def task_kinematics(robot, task):
    """The compiled task kinematics (``pdsc._native.TaskKinematics``) of ``robot``, set to ``task``.

    The one the ``"native"`` engine solves on (one per model and thread); it holds the
    task it was last set to, nothing else between calls.
    """
    return _task_solver(robot, task, "native")


_SOLVERS = threading.local()


def _task_solver(robot, task, engine):
    """The compiled task kinematics of ``robot`` set to ``task`` for the ``"native"`` engine, None for ``"python"``.

    One per model and thread (it holds the task it was set to), keyed by the model's
    serialization (:func:`pdsc.model.robot.model_text`, as the compiled end-effector positions are): a
    model edited in place gets a new one.
    """
    if engine == "python":
        return None
    if engine != "native":
        raise ContourError(f"unknown IK engine {engine!r}; choose {' or '.join(IK_ENGINES)}")
    if not native_ik_available():
        raise ContourError("the 'native' IK engine needs pdsc._native compiled with TaskKinematics (run scripts/install)")
    cache = getattr(_SOLVERS, "cache", None)
    if cache is None:
        cache = _SOLVERS.cache = {}
    key = (model_text(robot.model), robot.ee_frame_id)
    solver = cache.get(key)
    if solver is None:
        solver = _native.TaskKinematics(*key)
        if len(cache) >= 8:
            cache.pop(next(iter(cache)))
        cache[key] = solver
    P = task.placement
    solver.set_task(task._rows(), task.kind == "planar", P.R, P._origin, P._tool)
    return solver


def _dls_solve(robot, task, pose, theta, tol, max_iter, damping):
    e = task.residual(robot, theta, pose)
    err = np.linalg.norm(e)
    lam = damping
    for _ in range(max_iter):
        if err < tol:
            return theta
        J = task.jacobian(robot, theta)
        lam_eff = lam * min(1.0, err)
        try:
            dq = J.T @ np.linalg.solve(J @ J.T + lam_eff**2 * np.eye(len(e)), e)
        except np.linalg.LinAlgError:
            # Exactly singular (a pose on the stretched/folded boundary): not solvable here.
            break
        trial = theta + dq
        e_new = task.residual(robot, trial, pose)
        err_new = np.linalg.norm(e_new)
        if err_new < err:
            theta, e, err = trial, e_new, err_new
            lam = max(lam / 3, 1e-9)
        else:
            lam *= 4
            if lam > 1e3:
                break
    return theta if err < tol * 1e3 and _singular_value(task, robot, theta) > 1e-6 else None


def _singular_value(task, robot, theta):
    return np.linalg.svd(task.jacobian(robot, theta), compute_uv=False)[-1]
