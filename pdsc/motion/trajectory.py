"""Joint-space desired trajectories q_d(t), qd_d(t), qdd_d(t) from a contour.

Every contour segment is a path p(u) traversed with u = r(t/T). Inverse
kinematics is solved at nodes of u; at each node the joint path's derivatives
with respect to u follow from the task Jacobian,

    theta'  = J^+ p'(u),     theta'' = J^+ (p''(u) - Jdot(theta, theta') theta'),

and a quintic Hermite interpolant in u carries them between nodes. For a
redundant arm (task dimension < joints) the nodes follow the minimum-norm flow
theta' = J^+ p'(u), so that positions and derivatives describe one path, and
theta'' gains that flow's null-space term. Time
derivatives then come from the chain rule with the timing law's analytic
derivatives: nothing is differentiated numerically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdsc.motion.contours import Contour
from pdsc.errors import ContourError
from pdsc.motion.interpolation import QuinticHermite
from pdsc.model.kinematics import IK_ENGINES, Planar3R, Task, ik_dls, ik_planar_3r, min_norm_flow, node_derivatives
from pdsc.util.linalg import lstsq
from pdsc.util.validation import check_number

__all__ = ["IKOptions", "JointTrajectory", "flow_rates"]


@dataclass(frozen=True)
class IKOptions:
    """How the joint path is solved.

    Parameters
    ----------
    method : {"auto", "closed_form", "dls"}
        ``auto`` uses the closed form for a planar 3R arm on the planar task,
        damped least squares otherwise.
    elbow : {+1, -1}
        Elbow branch of the closed form (sign of q2). **Reading**: +1 (q2 >= 0),
        see :func:`pdsc.model.kinematics.ik_planar_3r` and ``docs/readings.md#elbow-branch``.
    theta0 : tuple or None
        Initial guess for DLS at the contour's start (default: the neutral angles).
    nodes_per_segment : int
        IK nodes per segment; the quintic interpolant's error falls as h^6.
    min_singular_value : float
        Smallest task-Jacobian singular value accepted along the path; below it
        the contour is rejected as passing (too close to) a singularity.
    engine : {"python", "native"}
        Where the DLS steps and the minimum-norm flow run
        (:data:`pdsc.model.kinematics.IK_ENGINES`). ``"native"`` is several times faster
        and agrees with ``"python"`` to about 1e-14 rad at the nodes, but not bit
        for bit, and the closed loops' adaptive steps carry such differences into the
        third or fourth digit of the statistics (``docs/results.md``);
        ``"python"``, the default, is the reference implementation; ``"native"`` is for
        speed where those digits do not matter. The placement search screens its
        candidates on ``"native"`` either way.
    """

    method: str = "auto"
    elbow: int = 1
    theta0: tuple | None = None
    nodes_per_segment: int = 801
    min_singular_value: float = 1e-3
    engine: str = "python"

    def __post_init__(self):
        # method and elbow are checked where they are used (JointTrajectory, ik_planar_3r).
        object.__setattr__(self, "nodes_per_segment",
                           check_number("IK nodes_per_segment", self.nodes_per_segment, low=2, integer=True))
        object.__setattr__(self, "min_singular_value",
                           check_number("IK min_singular_value", self.min_singular_value, low=0.0))
        if self.engine not in IK_ENGINES:
            raise ContourError(f"unknown IK engine {self.engine!r}; choose {' or '.join(IK_ENGINES)}")


#: Time grids whose desired motion a trajectory remembers (JointTrajectory.sample).
_SAMPLED_GRIDS = 4


class JointTrajectory:
    """Desired joint angles of ``robot`` along ``contour`` for ``task``.

    Attributes
    ----------
    nodes : list of tuples
        Per contour segment, the IK nodes ``(u, theta, dtheta_du, d2theta_du2)``:
        path parameters (K,) and joint angles and their u-derivatives (K, nv).
    splines : list of QuinticHermite
        theta(u) per segment, through the nodes.
    singular_values : list of arrays
        Per contour segment, the smallest singular value of the task Jacobian at each node (K,).
    ik_method : {"closed_form", "dls"}
    elbow : int or None
        The elbow branch of the closed form (None for DLS), reported in results.
    """

    def __init__(self, robot, contour: Contour, task: Task | None = None, options: IKOptions = IKOptions()):
        self.robot = robot
        self.contour = contour
        self.task = task or Task()
        self.options = options
        method = options.method
        if method == "auto":
            method = "closed_form" if _is_planar_3r(robot, self.task) else "dls"
        if method not in ("closed_form", "dls"):
            raise ContourError(f"unknown IK method {options.method!r}; choose auto, closed_form or dls")
        self.ik_method = method
        self.elbow = options.elbow if method == "closed_form" else None
        self.nodes = self._solve_nodes()
        self.splines = [QuinticHermite(u, th, d1, d2) for u, th, d1, d2 in self.nodes]
        self._bounds = contour.boundaries.tolist()
        self._durations = [s.duration for s in contour.segments]
        self._sampled = {}

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_sampled"] = {}  # a cache, rebuilt where it is used
        return state

    # ------------------------------------------------------------------ construction
    def _solve_nodes(self):
        c, robot, task, opt = self.contour, self.robot, self.task, self.options
        u = np.linspace(0.0, 1.0, opt.nodes_per_segment)
        samples = [seg.path(u) for seg in c.segments]
        times = np.concatenate([c.time_of(k, u) for k in range(len(c.segments))])
        poses = np.concatenate([s.p for s in samples])
        redundant = task.dim < robot.nv
        if self.ik_method == "closed_form":
            theta = ik_planar_3r(Planar3R.of(robot, task), poses, opt.elbow, times)
        else:
            theta0 = np.zeros(robot.nv) if opt.theta0 is None else np.asarray(opt.theta0, dtype=float)
            if redundant:
                theta = self._min_norm_path(samples, times, ik_dls(robot, task, poses[:1], theta0, times[:1],
                                                                   engine=opt.engine)[0])
            else:
                theta = ik_dls(robot, task, poses, theta0, times, engine=opt.engine)
        nodes, self.singular_values = [], []
        n = len(u)
        native = opt.engine == "native" and self.ik_method == "dls"
        for k, s in enumerate(samples):
            th = theta[k * n:(k + 1) * n]
            if native:
                sv, d1, d2 = node_derivatives(robot, task, th, task.rates(s.dp), task.rates(s.ddp))
            else:
                Js = np.array([task.jacobian(robot, x) for x in th])
                # Stacked: LAPACK runs on each matrix as it would one at a time.
                sv = np.linalg.svd(Js, compute_uv=False)[:, -1]
            bad = np.flatnonzero(sv < opt.min_singular_value)
            if bad.size:
                i = bad[0]
                raise ContourError(
                    f"contour {c.name!r} passes near a singularity of {robot.name}: at t = {times[k * n + i]:.4f} s "
                    f"(segment {k + 1}), (x, y, phi) = ({s.p[i, 0]:.4f}, {s.p[i, 1]:.4f}, {s.p[i, 2]:.4f}), "
                    f"the task Jacobian's smallest singular value is {sv[i]:.2e}")
            self.singular_values.append(sv)
            if native:
                nodes.append((u, th, d1, d2))
                continue
            # theta' = J^+ v and theta'' = J^+ (v' - Jdot theta'), all nodes in one call each.
            rates = task.rates(s.dp)
            d1 = lstsq(Js, rates)
            d2 = lstsq(Js, task.rates(s.ddp) - np.array([task.drift(robot, th[i], d1[i]) for i in range(n)]))
            if redundant:
                # d/du (J^+ v) = J^+ (v' - Jdot theta') + (I - J^+ J) Jdot^T (J J^T)^-1 v: the
                # minimum-norm flow also turns in the null space.
                Jps, eye = np.linalg.pinv(Js), np.eye(robot.nv)
                for i in range(n):
                    J = Js[i]
                    dJ = task.jacobian_rate(robot, th[i], d1[i])
                    d2[i] += (eye - Jps[i] @ J) @ dJ.T @ np.linalg.solve(J @ J.T, rates[i])
            nodes.append((u, th, d1, d2))
        self._check_continuity(nodes, times)
        return nodes

    def _min_norm_path(self, samples, times, theta_start):
        """Joint path of a redundant arm: the minimum-norm flow theta' = J^+ p'(u) from ``theta_start``.

        Pose-by-pose IK warm-started along the path lands each node somewhere on the
        null-space manifold of its pose, which the nodes' derivatives J^+ p' do not
        describe: the interpolant then oscillates between nodes (joint accelerations
        off by percents). Integrating the flow (RK4 between nodes, each node then
        polished by DLS to the IK tolerance) makes positions and derivatives one path.
        """
        robot, task = self.robot, self.task
        theta, out, n = theta_start, [], len(samples[0].p)
        u = np.linspace(0.0, 1.0, n)
        for k, (seg, s) in enumerate(zip(self.contour.segments, samples)):
            nodes = min_norm_flow(robot, task, *flow_rates(task, seg, u), s.p, theta, times[k * n:(k + 1) * n],
                                  engine=self.options.engine)
            out.extend(nodes)
            theta = nodes[-1]
        return np.array(out)

    def _check_continuity(self, nodes, times):
        # A branch flip or 2 pi jump shows as a step between nodes far larger than the
        # joint path's own derivative predicts.
        n = len(nodes[0][0])
        for k, (u, th, d1, _) in enumerate(nodes):
            du = np.diff(u)[:, None]
            predicted = 0.5 * (d1[1:] + d1[:-1]) * du
            jump = np.abs(np.diff(th, axis=0) - predicted)
            scale = np.abs(predicted) + 1e-3
            bad = np.argwhere(jump > 10 * scale + 1e-6)
            if bad.size:
                i, j = bad[0]
                raise ContourError(
                    f"joint path of {self.robot.joint_names[j]!r} jumps at t = {times[k * n + i]:.4f} s "
                    f"(segment {k + 1}): IK branch flip or wrap; try another elbow branch or initial guess")
        for k in range(1, len(nodes)):
            gap = np.abs(nodes[k][1][0] - nodes[k - 1][1][-1]).max()
            if gap > 1e-6:
                raise ContourError(f"joint path jumps by {gap:.3g} rad between segments {k} and {k + 1}")

    # ------------------------------------------------------------------ evaluation
    @property
    def duration(self) -> float:
        return self.contour.duration

    def _locate(self, t):
        b = self._bounds
        k = len(self._durations) - 1
        for i in range(1, len(b) - 1):
            if t < b[i]:
                k = i - 1
                break
        T = self._durations[k]
        tau = min(max((t - b[k]) / T, 0.0), 1.0)
        t2 = tau * tau
        r = t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
        dr = 30.0 * t2 * (1.0 - tau) ** 2 / T
        ddr = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T**2
        return k, r, dr, ddr

    def at(self, t: float):
        """Desired joint angles, velocities and accelerations at one time (fast path)."""
        k, u, ud, udd = self._locate(t)
        th, d1, d2 = self.splines[k].eval3(u)
        return th, d1 * ud, d2 * ud * ud + d1 * udd

    def sample(self, t):
        """Desired (theta, theta_dot, theta_ddot), each (N, nv), at times ``t`` (N,).

        The last few time grids asked for are remembered: the runs of a sweep log,
        and measure their errors, at the same times.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        key = t.tobytes()
        found = self._sampled.get(key)
        if found is None:
            found = self._sample(t)
            # Rebound, not edited in place: a thread iterating the old dict is not disturbed.
            self._sampled = {**dict(list(self._sampled.items())[1 - _SAMPLED_GRIDS:]), key: found}
        return tuple(a.copy() for a in found)

    def angles(self, t):
        """Desired joint angles (N, nv) at times ``t`` (N,): :meth:`sample`'s first, without the rates."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        found = self._sampled.get(t.tobytes())
        if found is not None:
            return found[0].copy()
        th = np.empty((len(t), self.robot.nv))
        for sel, sp, u, _, _ in self._pieces(t):
            th[sel] = sp(u)
        return th

    def _sample(self, t):
        th = np.empty((len(t), self.robot.nv))
        thd = np.empty_like(th)
        thdd = np.empty_like(th)
        for sel, sp, u, ud, udd in self._pieces(t):
            v, d1, d2 = sp.derivatives(u)
            th[sel] = v
            thd[sel] = d1 * ud[:, None]
            thdd[sel] = d2 * ud[:, None] ** 2 + d1 * udd[:, None]
        return th, thd, thdd

    def _pieces(self, t):
        # Per segment with samples: which of times t, its spline, and its u, u', u'' there.
        k, u, ud, udd = self.contour.locate(t)
        for i, sp in enumerate(self.splines):
            sel = k == i
            if sel.any():
                yield sel, sp, u[sel], ud[sel], udd[sel]


def _is_planar_3r(robot, task):
    try:
        Planar3R.of(robot, task)
    except Exception:
        return False
    return True


def flow_rates(task, seg, u):
    """The task rates of segment ``seg`` at the starts, middles and ends of the steps between nodes ``u``, and the steps.

    What :func:`pdsc.model.kinematics.min_norm_flow` takes: (rates at u[i-1], at u[i-1] + h/2,
    at u[i-1] + h, each (len(u) - 1, task dim)), h = diff(u).
    """
    a = u[:-1]
    h = u[1:] - a
    rates = [task.rates(seg.path(x).dp) for x in (a, a + h / 2, a + h)]
    return (*rates, h)
