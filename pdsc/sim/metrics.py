"""Error measures of a run: tracking, synchronization and contour errors.

Each is summarised by the mean and standard deviation of its absolute value
and its maximum absolute value, over all samples of the whole contour
(``docs/readings.md#error-statistics``). The SD is the population one (ddof = 0): the samples are the
whole run, not a draw from it.

**Reading** (Sec. 5 of the paper; ``docs/readings.md#pd-sampling``): the time-domain controllers are sampled at
the log rate (1 kHz); the position-domain controllers "sample the master
position equidistantly, with the same total number of samples". With
``pd_sampling="master"`` (the default for them) each master segment gets as
many samples as the log has in its time interval, at equidistant values of the
master's measured progress (first passage of each value); ``"time"`` samples
them like the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdsc.control.laws import synchronization_matrix
from pdsc.model.kinematics import ee_positions

__all__ = ["QUANTITIES", "ErrorSeries", "RunMetrics", "master_sample_times", "compute_metrics"]

QUANTITIES = ("contour_error", "tracking_error", "sync_error", "slave_error")


@dataclass(frozen=True)
class ErrorSeries:
    """One error quantity: samples (N, k) and the joints (1-based) its columns belong to."""

    quantity: str
    values: np.ndarray
    joints: tuple

    @property
    def mean(self):
        return np.abs(self.values).mean(axis=0)

    @property
    def sd(self):
        return np.abs(self.values).std(axis=0)

    @property
    def max(self):
        return np.abs(self.values).max(axis=0)


@dataclass(frozen=True)
class RunMetrics:
    """Error measures of one (contour, controller) run.

    Attributes
    ----------
    t : (N,) sample times (not equidistant under master sampling)
    contour_error, tracking_error, sync_error : ErrorSeries
    slave_error : ErrorSeries or None
        e_s(q_m) = q_sd(q_m) - q_s, for the position-domain controllers.
    ee_plane : (N, 2) actual end-effector positions in the contour's plane
    sampling : str
    ee_nearest : (N, 2) or None
        The contour's nearest points to ``ee_plane`` (found with the contour error;
        the path figures draw the error from them).
    """

    contour: str
    controller: str
    t: np.ndarray
    contour_error: ErrorSeries
    tracking_error: ErrorSeries
    sync_error: ErrorSeries
    slave_error: ErrorSeries | None
    ee_plane: np.ndarray
    sampling: str
    ee_nearest: np.ndarray | None = None

    def series(self):
        return [s for s in (self.contour_error, self.tracking_error, self.sync_error, self.slave_error) if s]

    def rows(self):
        """Rows (contour, controller, quantity, joint, mean, sd, max); joint '' for the contour error."""
        out = []
        for s in self.series():
            size = np.abs(s.values)  # once for the three (the properties each take it again)
            mean, sd, mx = size.mean(axis=0), size.std(axis=0), size.max(axis=0)
            for i, j in enumerate(s.joints):
                out.append((self.contour, self.controller, s.quantity, "" if j is None else j,
                            float(mean[i]), float(sd[i]), float(mx[i])))
        return out

    def to_frame(self):
        import pandas as pd
        return pd.DataFrame(self.rows(), columns=["contour", "controller", "quantity", "joint", "mean", "sd", "max"])


def master_sample_times(result, reference):
    """Times at which the measured master passes equidistant positions, per master segment."""
    t, th_m = result.t, result.theta[:, reference.robot.master]
    out = []
    for seg in reference.segments:
        last = seg is reference.segments[-1]
        sel = (t >= seg.t_start) & ((t <= seg.t_end) if last else (t < seg.t_end))
        if sel.sum() < 2:
            out.append(t[sel])
            continue
        ts = t[sel]
        progress = np.maximum.accumulate(seg.direction * th_m[sel])
        grid = np.linspace(progress[0], progress[-1], sel.sum())
        # First passage: the earliest time the running maximum reaches each grid value.
        idx = np.searchsorted(progress, grid, side="left").clip(1, len(ts) - 1)
        p0, p1 = progress[idx - 1], progress[idx]
        frac = np.where(p1 > p0, (grid - p0) / np.where(p1 > p0, p1 - p0, 1.0), 0.0).clip(0, 1)
        out.append(ts[idx - 1] + frac * (ts[idx] - ts[idx - 1]))
        out[-1][0] = ts[0]
    return np.concatenate(out)


def _interp_rows(t_new, t, arr):
    return np.stack([np.interp(t_new, t, arr[:, j]) for j in range(arr.shape[1])], axis=1)


def compute_metrics(result, trajectory, task, reference=None, sync_over="all", pd_sampling="master",
                    nearest=True) -> RunMetrics:
    """Error measures of a :class:`~pdsc.sim.engine.SimulationResult`.

    Parameters
    ----------
    result : SimulationResult
    trajectory : JointTrajectory
    task : pdsc.model.kinematics.Task
        Gives the plane in which the contour error is measured.
    reference : PositionDomainReference, optional
        For the position-domain controllers: their slave errors e_s(q_m) and
        master-equidistant sampling.
    sync_over : {"all", "slaves"}
        Joints over which synchronization errors are taken (PSC and TDC-PD: all;
        the position-domain controllers: the slaves, on e_s(q_m)).
    pd_sampling : {"master", "time"}
        See the module docstring; used only with a reference.
    nearest : bool
        Keep the contour's nearest points (``ee_nearest``, for the path figures);
        False skips them (a sweep keeps only the statistics).
    """
    robot = trajectory.robot
    t = result.t
    theta = result.theta
    sampling = "time"
    if reference is not None and pd_sampling == "master":
        t_s = master_sample_times(result, reference)
        theta = _interp_rows(t_s, t, theta)
        t = t_s
        sampling = "master"
    elif pd_sampling not in ("master", "time"):
        raise ValueError(f"pd_sampling must be 'master' or 'time', got {pd_sampling!r}")
    theta_d = trajectory.angles(t)
    e = theta_d - theta
    nv = robot.nv
    ee = task.placement.to_plane(ee_positions(robot, theta))
    distance, nearest = trajectory.contour.nearest_points(ee, points_too=nearest)
    contour_err = ErrorSeries("contour_error", distance[:, None], (None,))
    tracking = ErrorSeries("tracking_error", e, tuple(range(1, nv + 1)))
    slave = None
    if reference is not None:
        q_sd = reference.sample(t, theta[:, robot.master])[0]
        e_s = q_sd - theta[:, robot.slaves]
        slave = ErrorSeries("slave_error", e_s, tuple(int(j) + 1 for j in robot.slaves))
    if sync_over == "slaves":
        base = slave.values if slave is not None else e[:, robot.slaves]
        joints = tuple(int(j) + 1 for j in robot.slaves)
    else:
        base, joints = e, tuple(range(1, nv + 1))
    sync = ErrorSeries("sync_error", base @ synchronization_matrix(base.shape[1]).T, joints)
    return RunMetrics(result.contour, result.controller, t, contour_err, tracking, sync, slave, ee, sampling, nearest)
