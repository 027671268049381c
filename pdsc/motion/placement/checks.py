"""The checks a placed contour must pass (:mod:`pdsc.motion.placement.search`), each raising a tallied failure.

Along the joint path: inverse kinematics succeeds, the joints stay inside their
limits, the task Jacobian stays away from singularities, the master moves
monotonically inside every segment, no slave races the master (bounded
|dq_s/dq_m|), and the slaves' velocity servo is stable (:func:`servo_margin`).
:func:`coarse_check` runs them on a few nodes a segment (a candidate of the
search), :func:`full_check` on the study's own trajectory and position-domain
reference. A check that fails raises :class:`Failure`.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pinocchio as pin

from pdsc.errors import ContourError, PdscError
from pdsc.model.kinematics import Planar3R, Task, ik_dls, ik_planar_3r, min_norm_flow, task_kinematics
from pdsc.motion.reference import PositionDomainReference
from pdsc.motion.trajectory import JointTrajectory, flow_rates
from pdsc.util.compiled import has as _compiled_has
from pdsc.util.compiled import native as _native

__all__ = ["PASSED", "SEEN", "START_FAILED", "Failure", "coarse_check", "coarse_failure", "compiled_coarse_available",
           "full_check", "ik_method", "limit_clearance", "relative_rate", "screen_guesses", "servo_check",
           "servo_margin"]


class Failure(Exception):
    """A candidate that fails a check; ``reason`` is the tally key."""

    def __init__(self, reason, message, progress=0.0, option=""):
        super().__init__(message)
        self.reason = reason
        self.progress = progress  # fraction of the path checked before it failed: 1 = failed the full check
        self.option = option  # the candidate: scale, plane height, centre, tool, IK start


def ik_method(robot, task, ik):
    """The IK method ``ik`` gives on ``task``: ``ik.method``; ``"auto"``: the closed form where it applies, else DLS."""
    if ik.method != "auto":
        return ik.method
    try:
        Planar3R.of(robot, task)
    except PdscError:
        return "dls"
    return "closed_form"


def limit_clearance(robot, theta, lo, hi, margin, where):
    """Smallest clearance from the limits along ``theta`` (N, nv); raises Failure if below ``margin``."""
    clear = np.minimum(theta - lo, hi - theta)
    worst = np.unravel_index(np.argmin(clear), clear.shape)
    c = float(clear[worst])
    if c < margin:
        j = worst[1]
        raise Failure(f"joint limit of {robot.joint_names[j]!r}",
                       f"joint {robot.joint_names[j]!r} reaches {theta[worst]:.4f} rad {where}, limits "
                       f"[{lo[j]:.4f}, {hi[j]:.4f}] (margin {margin} rad)")
    return c


def relative_rate(robot, d1, where, limit):
    """Largest |dq_s/dq_m| over joint-path derivatives ``d1`` (N, nv); raises Failure above ``limit``."""
    m, sl = robot.master, robot.slaves
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(d1[:, sl] / d1[:, [m]])
    rel = np.where(np.isnan(rel), 0.0, rel)
    i, j = np.unravel_index(np.argmax(rel), rel.shape)
    if rel[i, j] > limit:
        raise Failure("slaves race the master",
                       f"|dq_s/dq_m| of {robot.joint_names[sl[j]]!r} reaches {rel[i, j]:.3g} {where} (limit {limit:g})")
    return float(rel[i, j])


def servo_margin(robot, theta, d1) -> np.ndarray:
    """Stability margin of the slaves' velocity servo at joint angles ``theta`` (N, nv) along path tangents ``d1``.

    Why it matters: the slaves' derivative action Kds e_s' = Kds (q_s' qd_m - qd_s) / w
    (Eq. 13, w the regularised master rate, v_min at a start) is a velocity servo
    of gain Kds / w, far faster than the arm, that holds qd_s = q_s' qd_m. For
    z = qd_s - q_s' qd_m and W = M^-1 its fast dynamics are

        z' = -P (Kds / w) z,    P = W_ss - q_s' W_ms,

    stable only if every eigenvalue of P Kds has a positive real part. By Jacobi's
    identity ``det P = det(W) (M_mm + M_ms q_s')``: where the slaves so held leave
    the master a negative inertia M_mm + M_ms q_s', pushing it back harder than its
    own inertia resists, P has an eigenvalue of the wrong sign and the loop diverges
    at a rate of order Kds / (w M) (UR10's epitrochoid at the search's first
    candidate: M_mm + M_ms q_s' = -1.35 kg m^2, an eigenvalue of +1.1e6 1/s at the
    start, divergence in 40 us). With two or more slaves a positive master inertia
    is not enough, so the whole spectrum is checked.

    **Reading**: Kds is not known when a contour is placed (the gains follow from
    the trajectory); the check takes it proportional to diag(M_ss), the shape of
    the gain rule's (:mod:`pdsc.control.gain_rule`), and returns min Re eig(P diag(M_ss)),
    dimensionless (where q_s' = 0 it is eig(W_ss diag(M_ss)) > 0). Rows where the
    master does not move (d1_m = 0) give +inf.
    """
    theta, d1 = np.atleast_2d(theta), np.atleast_2d(d1)
    m, s = robot.master, robot.slaves
    out = np.full(len(theta), np.inf)
    rows = np.flatnonzero(np.abs(d1[:, m]) >= 1e-12)
    if rows.size == 0:
        return out
    M = np.empty((rows.size, robot.nv, robot.nv))
    for k, i in enumerate(rows):
        M[k] = pin.crba(robot.model, robot.data, robot.configuration(theta[i]))
    # Pinocchio < 4 fills only the upper triangle of crba's M.
    M = np.triu(M) + np.swapaxes(np.triu(M, 1), 1, 2)
    # Stacked: LAPACK runs on each matrix as it would one at a time, one call for all rows.
    W = np.linalg.inv(M)
    d = d1[rows]
    P = W[:, s[:, None], s] - (d[:, s] / d[:, [m]])[:, :, None] * W[:, m, s][:, None, :]
    out[rows] = np.linalg.eigvals(P * np.diagonal(M, axis1=1, axis2=2)[:, s][:, None, :]).real.min(axis=1)
    return out


def servo_check(robot, theta, d1, where, limit):
    """Smallest :func:`servo_margin` along the rows; raises Failure below ``limit``."""
    margin = servo_margin(robot, theta, d1)
    i = int(np.argmin(margin))
    if margin[i] < limit:
        raise Failure("slaves' velocity servo unstable",
                      f"the slaves' velocity servo has margin {margin[i]:.3g} {where} (limit {limit:g}): the "
                      "position-domain loops would diverge")
    return float(margin[i])


@functools.lru_cache(maxsize=64)
def _coarse_samples(contour, n, kind):
    """The coarse nodes u, each segment's path samples there and, for a task ``kind`` (a redundant arm), the
    flow's rates between them (:func:`pdsc.motion.trajectory.flow_rates`): the same for every candidate at one scale."""
    u = np.linspace(0.0, 1.0, n)
    samples = tuple(seg.path(u) for seg in contour.segments)
    rates = None if kind is None else tuple(flow_rates(Task(kind), seg, u) for seg in contour.segments)
    return u, samples, rates


def _next_node(robot, task, rates, i, pose, theta, engine):
    """The joint path's next node, found as :class:`JointTrajectory` finds it.

    A redundant arm follows the minimum-norm flow theta' = J^+ p'(u) (one RK4
    step, then DLS to the IK tolerance), any other arm DLS warm-started from the
    previous node: a candidate that passes here lands on the same IK branch as the
    study's trajectory.
    """
    if task.dim < robot.nv:
        ra, rm, rb, h = rates
        return min_norm_flow(robot, task, ra[i - 1:i], rm[i - 1:i], rb[i - 1:i], h[i - 1:i], np.array([pose, pose]),
                             theta, engine=engine)[1]
    return ik_dls(robot, task, pose[None], theta, engine=engine)[0]


@functools.lru_cache(maxsize=64)
def _coarse_arrays(contour, n, kind, redundant):
    """What the compiled coarse check takes of the coarse nodes: poses (K n, 3), their task rates
    (K n, dim), the flow's step rates (K (n - 1), dim each; empty unless ``redundant``) and steps."""
    u, samples, rates = _coarse_samples(contour, n, kind if redundant else None)
    task = Task(kind)
    poses = np.ascontiguousarray(np.concatenate([s.p for s in samples]))
    node_rates = np.ascontiguousarray(np.concatenate([task.rates(s.dp) for s in samples]))
    if redundant:
        flows = [np.ascontiguousarray(np.concatenate([r[j] for r in rates])) for j in range(3)]
        h = np.asarray(rates[0][3], dtype=float)
    else:
        flows, h = [np.empty((0, task.dim))] * 3, np.empty(0)
    return poses, node_rates, flows, h


def _compiled_coarse(robot, contour, task, theta0, search, lo, hi):
    """:func:`coarse_check` (damped least squares) on the compiled twin; None where its verdict is not Python's.

    The compiled check (``src/pdsc/motion/placement/checks.cpp``) walks the nodes as
    :func:`_coarse_node` does and names the first that fails; that node's failure is then
    stated by the Python checks (:func:`_node_checks`) on its angles, so that the message
    is Python's to the digit. Where they pass it (a value on a threshold to rounding),
    None: the Python twin decides. Returns the start angles and the nodes checked.
    """
    n = search.coarse_nodes
    poses, node_rates, flows, h = _coarse_arrays(contour, n, task.kind, task.dim < robot.nv)
    status, k, i, sign, theta, count = _native.coarse_check(
        task_kinematics(robot, task), poses, node_rates, *flows, h, n, np.asarray(theta0, dtype=float), lo, hi,
        [search.limit_margin, search.min_singular_value, search.max_relative_rate, search.min_servo_margin],
        int(robot.master), [int(j) for j in robot.slaves])
    if status == 0:
        return np.asarray(theta0, dtype=float), count
    fail = coarse_failure(robot, contour, task, search, lo, hi, status, k, i, sign, theta)
    if fail is not None:
        raise fail
    return None


def coarse_failure(robot, contour, task, search, lo, hi, status, k, i, sign, theta):
    """The :class:`Failure` that :func:`coarse_check` raises where the compiled twin failed it.

    ``status`` (the compiled check's, 1 = IK failed) at node ``i`` of segment ``k``, the
    master's direction ``sign`` before it, the node's angles ``theta``: the Python checks of
    that node state the failure. None where they pass it (a value on a threshold to rounding).
    """
    u, samples, _ = _coarse_samples(contour, search.coarse_nodes, None)
    s = samples[k]
    try:
        if status == 1:
            raise Failure("IK failed", f"IK fails in segment {k + 1} at (x, y) = ({s.p[i, 0]:.4f}, {s.p[i, 1]:.4f})")
        _node_checks(robot, task, search, lo, hi, s, u, k, i, np.asarray(theta, dtype=float), sign)
    except Failure as exc:
        exc.progress = (k + i / len(u)) / len(samples)
        return exc
    return None


#: The statuses of :func:`screen_guesses`: the compiled coarse check's (0 passed, 1-6 the check
#: that failed, see ``src/pdsc/motion/placement/checks.hpp``), the start's IK failed, a start seen before.
PASSED, START_FAILED, SEEN = 0, 7, 8


def screen_guesses(robot, contour, task, guesses, start, derive_tool, free, search, lo, hi):
    """The coarse check of one candidate from each IK start guess, on the compiled twin.

    What the search (:class:`pdsc.motion.placement.search._Candidate`) does guess by guess
    in Python: the IK of the ``start`` pose (its position alone when ``derive_tool``) from
    the guess, the start skipped (:data:`SEEN`) where an earlier guess reached it (up to
    turns of the ``free`` joints), the tool derived there, then :func:`coarse_check`.

    Returns
    -------
    status, segment, node, sign : (S,) int arrays
        Per guess: :data:`PASSED`, the compiled check that failed (see :func:`coarse_failure`),
        :data:`START_FAILED` or :data:`SEEN`; where, and the master's direction before it.
    theta, starts : (S, nv) arrays
        The angles where it failed; the start reached.
    """
    n = search.coarse_nodes
    poses, node_rates, flows, h = _coarse_arrays(contour, n, task.kind, task.dim < robot.nv)
    P = task.placement
    return _native.screen_seeds(
        task_kinematics(robot, task), np.asarray(guesses, dtype=float), task._rows(), task.kind == "planar",
        bool(derive_tool), P.R, P._origin, P._tool, np.asarray(start, dtype=float), [bool(f) for f in free], poses,
        node_rates, *flows, h, n, lo, hi,
        [search.limit_margin, search.min_singular_value, search.max_relative_rate, search.min_servo_margin],
        int(robot.master), [int(j) for j in robot.slaves])[:6]


def compiled_coarse_available() -> bool:
    """Whether the compiled coarse check is built (a module compiled before it has none)."""
    return _compiled_has("coarse_check") and _compiled_has("screen_seeds")


def coarse_check(robot, contour, task, theta0, method, ik, search, lo, hi, compiled=True):
    """Quick check on a few nodes a segment: IK, limits, singular values, master direction.

    Returns the start angles; raises Failure at the first violation. A damped-least-squares
    check on the ``"native"`` engine runs on the compiled twin of these checks when
    ``compiled`` (and it is built), node for node the same decisions (see
    :func:`_compiled_coarse`); ``compiled=False`` runs the Python.
    """
    if compiled and method == "dls" and ik.engine == "native" and compiled_coarse_available():
        out = _compiled_coarse(robot, contour, task, theta0, search, lo, hi)
        if out is not None:
            return out[0]
    u, samples, rates = _coarse_samples(contour, search.coarse_nodes,
                                        task.kind if method != "closed_form" and task.dim < robot.nv else None)
    if method == "closed_form":
        try:
            thetas = ik_planar_3r(Planar3R.of(robot, task), np.concatenate([s.p for s in samples]), ik.elbow)
        except ContourError as exc:
            raise Failure("IK failed", str(exc)) from None
        thetas = thetas.reshape(len(samples), len(u), robot.nv)
    theta = np.asarray(theta0, dtype=float)
    for k, s in enumerate(samples):
        sign = 0
        for i in range(len(u)):
            try:
                theta, sign = _coarse_node(robot, task, search, lo, hi, method, thetas if method == "closed_form"
                                           else None, rates and rates[k], s, u, k, i, theta, sign, ik.engine)
            except Failure as exc:
                exc.progress = (k + i / len(u)) / len(samples)
                raise
    return thetas[0, 0] if method == "closed_form" else np.asarray(theta0, dtype=float)


def _coarse_node(robot, task, search, lo, hi, method, thetas, rates, s, u, k, i, theta, sign, engine):
    """The checks of :func:`coarse_check` at node ``i`` of segment ``k``: the node's angles and master direction."""
    if method == "closed_form":
        theta = thetas[k, i]
    elif i > 0:
        try:
            theta = _next_node(robot, task, rates, i, s.p[i], theta, engine)
        except ContourError:
            raise Failure("IK failed", f"IK fails in segment {k + 1} at (x, y) = ({s.p[i, 0]:.4f}, "
                                        f"{s.p[i, 1]:.4f})") from None
    return theta, _node_checks(robot, task, search, lo, hi, s, u, k, i, theta, sign)


def _node_checks(robot, task, search, lo, hi, s, u, k, i, theta, sign):
    """The checks of node ``i`` of segment ``k`` at its angles ``theta``; returns the master's direction so far."""
    where = f"in segment {k + 1}"
    limit_clearance(robot, theta[None], lo, hi, search.limit_margin, where)
    J = task.jacobian(robot, theta)
    sv = np.linalg.svd(J, compute_uv=False)[-1]
    if sv < search.min_singular_value:
        raise Failure("near a singularity", f"task Jacobian singular value {sv:.3g} {where}")
    d1 = np.linalg.lstsq(J, task.desired(s.p[i], s.dp[i], s.ddp[i])[0], rcond=None)[0]
    relative_rate(robot, d1[None], where, search.max_relative_rate)
    servo_check(robot, theta, d1, where, search.min_servo_margin)
    if 0 < i < len(u) - 1:
        now = int(np.sign(d1[robot.master]))
        if sign and now != sign:
            raise Failure("master reverses in a segment",
                           f"master joint {robot.joint_names[robot.master]!r} reverses {where}")
        sign = now or sign
    return sign


def full_check(robot, contour, task, theta0, ik, search, lo, hi, lookup_margin, sv_floor):
    """The study's own trajectory and position-domain reference, then limits and singular values on every node."""
    traj = JointTrajectory(robot, contour, task, replace(ik, theta0=tuple(float(x) for x in theta0)))
    PositionDomainReference(traj, margin=lookup_margin)
    for k, (_, th, d1, _) in enumerate(traj.nodes):
        relative_rate(robot, d1, f"in segment {k + 1}", search.max_relative_rate)
        servo_check(robot, th, d1, f"in segment {k + 1}", search.min_servo_margin)
    nodes = np.concatenate([th for _, th, _, _ in traj.nodes])
    clearance = limit_clearance(robot, nodes, lo, hi, search.limit_margin, "along the path")
    sv = min(float(v.min()) for v in traj.singular_values)
    if sv < sv_floor:
        raise Failure("near a singularity", f"task Jacobian singular value {sv:.3g} along the path")
    return traj, float(sv), float(clearance)
