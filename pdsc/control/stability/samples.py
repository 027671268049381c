"""The theorem along a trajectory: samples of M_ss, C_ss and the choice of K (:mod:`pdsc.control.stability`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pdsc.model.dynamics import stacked_terms
from pdsc.errors import GainError, PdscError
from pdsc.control.stability._common import _readonly
from pdsc.control.stability.conditions import StabilityReport, k_dependent_objective, theorem_margins
from pdsc.control.stability.gains import TheoremGains

__all__ = ["TheoremSamples", "check_stability", "KSuggestion", "K_DEPENDENT", "suggest_K"]


# ------------------------------------------------------------------ along a trajectory
@dataclass(frozen=True)
class TheoremSamples:
    """What the theorem needs at each sample: master motion and the slave blocks M_ss, C_ss.

    Attributes
    ----------
    t, qd_m, qdd_m : (N,) arrays
    M_ss, C_ss : (N, n, n) arrays
    """

    t: np.ndarray
    qd_m: np.ndarray
    qdd_m: np.ndarray
    M_ss: np.ndarray
    C_ss: np.ndarray

    @classmethod
    def from_robot(cls, robot, t, theta, theta_dot, qdd_m, qd_m=None) -> "TheoremSamples":
        """M_ss and C_ss of ``robot`` at the given states (desired or actual).

        Parameters
        ----------
        t : (N,) array
        theta, theta_dot : (N, nv) arrays
            Joint angles and velocities. For the desired trajectory the slaves'
            velocities are ``qd_m q_sd'`` (Eq. 3), the desired joint velocities.
        qdd_m : (N,) array
            Master acceleration.
        qd_m : (N,) array, optional
            Master velocity; default ``theta_dot[:, robot.master]``. If given it must
            agree with that column.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        theta = np.asarray(theta, dtype=float)
        theta_dot = np.asarray(theta_dot, dtype=float)
        N, nv = t.shape[0], robot.nv
        for name, arr in (("theta", theta), ("theta_dot", theta_dot)):
            if arr.shape != (N, nv):
                raise PdscError(f"{name}: expected shape ({N}, {nv}) (samples x joints of {robot.name}), "
                                f"got {arr.shape}")
        master_column = theta_dot[:, robot.master]
        if qd_m is None:
            qd_m = master_column
        else:
            qd_m = np.asarray(qd_m, dtype=float)
            if qd_m.shape != (N,):
                raise PdscError(f"qd_m: expected {N} samples, got shape {qd_m.shape}")
            gap = np.abs(qd_m - master_column)
            if np.any(gap > 1e-9 * (1.0 + np.abs(master_column))):
                i = int(np.argmax(gap))
                raise PdscError(f"qd_m disagrees with theta_dot[:, master] at t = {t[i]:.6g} s: "
                                f"{qd_m[i]:.9g} vs {master_column[i]:.9g} rad/s")
        qdd_m = np.asarray(qdd_m, dtype=float)
        if qdd_m.shape != (N,):
            raise PdscError(f"qdd_m: expected {N} samples, got shape {qdd_m.shape}")
        M, C = stacked_terms(robot, theta, theta_dot)
        ss = np.ix_(robot.slaves, robot.slaves)
        return cls(t, np.array(qd_m, float), qdd_m, M[:, ss[0], ss[1]], C[:, ss[0], ss[1]])

    def check(self, gains: TheoremGains, reading="derived") -> StabilityReport:
        return theorem_margins(self.t, self.qd_m, self.qdd_m, self.M_ss, self.C_ss, gains, reading)

    def suggest_K(self, gains: TheoremGains, reading="derived", k_range=(1e-3, 1e7), n_grid=101) -> "KSuggestion":
        """See :func:`suggest_K`."""
        return _suggest_K(self, gains, reading, k_range, n_grid)


def check_stability(robot, t, theta, theta_dot, qdd_m, Kps, Kds, B, K, *, qd_m=None,
                    reading="derived") -> StabilityReport:
    """Evaluate every condition of the theorem, Eq. (15), along a desired trajectory.

    Parameters
    ----------
    robot : pdsc.model.robot.Robot
    t : (N,) array
    theta, theta_dot : (N, nv) arrays
        Desired joint angles and velocities (C_ss is taken at the desired state,
        ``qd_s = qd_m q_sd'``).
    qdd_m : (N,) array
        Desired master acceleration.
    Kps, Kds, B : scalar, (n,) diagonal or (n, n)
        Slave gains (n = robot.n_slaves).
    K : scalar, (n,) diagonal or (n, n) symmetric > 0
        The constant K of Eq. (28), chosen by the user (see :func:`suggest_K`).
    qd_m : (N,) array, optional
        Desired master velocity; default ``theta_dot[:, robot.master]``.
    reading : {"derived", "printed"}
        Form of conditions 2, 4, 5 (module docstring).

    Returns
    -------
    StabilityReport
    """
    gains = TheoremGains.from_values(Kps, Kds, B, K, robot.n_slaves)
    return TheoremSamples.from_robot(robot, t, theta, theta_dot, qdd_m, qd_m).check(gains, reading)


# ------------------------------------------------------------------ choosing K
@dataclass(frozen=True)
class KSuggestion:
    """The best K = k I for given gains along a trajectory.

    Attributes
    ----------
    k : float
        The best scale found (K = k I).
    margin : float
        The smallest margin of C2, C4, C5 over the samples at that k (the
        objective), in N m/rad.
    feasible : bool
        Whether all five conditions hold at every sample with K = k I.
    reason : str
        Why no K works (empty when feasible).
    report : StabilityReport
        The conditions at the suggested K.
    k_grid, objective : arrays
        The scanned scales and the objective on them, evaluated on the critical
        samples of the search (see :func:`suggest_K`): equal to the objective over
        all samples near the optimum, an upper bound of it elsewhere.
    """

    k: float
    margin: float
    feasible: bool
    reason: str
    report: StabilityReport = field(repr=False)
    k_grid: np.ndarray = field(repr=False)
    objective: np.ndarray = field(repr=False)

    @property
    def K(self) -> np.ndarray:
        return self.k * np.eye(self.report.gains.n)


K_DEPENDENT = ("C2", "C4", "C5")


def _maximise_margin(samples, gains, reading, grid, points=33, xtol=1e-10):
    """The grid's best k, refined within one grid step either side of it; with the objective on the grid.

    Each K-dependent margin is concave in k (lambda_min of an affine matrix, minus a
    norm of one), so their minimum over samples is unimodal and its maximum over
    K = k I lies in that bracket. A grid of ``points`` over the bracket, re-centred
    on its best point, narrows it by (points - 1) / 2 per round, each round one
    batched evaluation, until it is narrower than ``xtol`` times its upper end
    (about 8 rounds; a bounded scalar search, as in the tests, finds the same k to
    that tolerance, without importing SciPy's optimize, which every worker process
    would pay for).
    """

    def objective(ks):
        # The K-dependent margins only (C2, C4, C5), for every k at once.
        return k_dependent_objective(samples.t, samples.qd_m, samples.qdd_m, samples.M_ss, samples.C_ss, gains,
                                     ks, reading)

    values = objective(grid)
    i = int(np.argmax(values))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    k_best, best = float(grid[i]), float(values[i])
    while b - a > xtol * b:
        ks = np.linspace(a, b, points)
        v = objective(ks)
        j = int(np.argmax(v))
        if v[j] > best:
            k_best, best = float(ks[j]), float(v[j])
        a, b = ks[max(j - 1, 0)], ks[min(j + 1, points - 1)]
    return k_best, best, values


def _limiting_samples(report):
    """Indices of the samples at which each K-dependent margin of ``report`` is smallest."""
    return {int(np.nanargmin(report[c].margin)) for c in K_DEPENDENT if np.isfinite(report[c].margin).any()}


def _suggest_K(samples, gains, reading, k_range, n_grid):
    """See :func:`suggest_K`.

    The objective (the smallest K-dependent margin over the samples) is scanned and
    refined on a small set of critical samples, grown until the maximiser over them
    is one over all samples (cutting planes): the objective over a subset is at
    least the objective over all samples at every k, so a maximiser of the former at
    which both agree maximises the latter. Each round costs one evaluation on all
    samples, whatever the number of candidate k; the active samples at the optimum
    are few, and a round or two suffices.
    """
    lo, hi = map(float, k_range)
    if not 0 < lo < hi:
        raise GainError(f"k_range must satisfy 0 < low < high, got {k_range!r}")
    n = gains.n
    grid = np.geomspace(lo, hi, int(n_grid))
    report = samples.check(gains.with_K(np.sqrt(lo * hi) * np.eye(n)), reading)
    critical = _limiting_samples(report) or set(range(len(samples.t)))
    while True:
        sel = np.array(sorted(critical))
        subset = TheoremSamples(samples.t[sel], samples.qd_m[sel], samples.qdd_m[sel], samples.M_ss[sel],
                                samples.C_ss[sel])
        k_best, best, values = _maximise_margin(subset, gains, reading, grid)
        report = samples.check(gains.with_K(k_best * np.eye(n)), reading)
        missing = _limiting_samples(report) - critical
        full = min(report[c].worst for c in K_DEPENDENT)
        if not missing or full >= best:
            break
        critical |= missing
    best = full
    reasons = []
    for c in ("C1", "C3"):
        cond = report[c]
        if not cond.holds:
            reasons.append(f"{c} ({cond.statement}) does not depend on K and fails, first at "
                           f"t = {cond.first_failure:.6g} s (worst margin {cond.worst:.6g} "
                           f"at t = {cond.worst_time:.6g} s)")
    if best <= 0:
        limiting = min(K_DEPENDENT, key=lambda c: report[c].worst)
        cond = report[limiting]
        reasons.append(f"no K = k I with k in [{lo:.3g}, {hi:.3g}] makes C2, C4, C5 hold at every sample: the best, "
                       f"k = {k_best:.6g}, leaves {limiting} at margin {cond.worst:.6g} (t = {cond.worst_time:.6g} s)")
    return KSuggestion(float(k_best), float(best), report.holds_all, "; ".join(reasons), report,
                       _readonly(grid), _readonly(values))


def suggest_K(robot, t, theta, theta_dot, qdd_m, Kps, Kds, B, *, qd_m=None, reading="derived",
              k_range=(1e-3, 1e7), n_grid=101) -> KSuggestion:
    """The K = k I that maximises the smallest margin of conditions 2, 4 and 5.

    Conditions 1 and 3 do not depend on K; if they fail, no K helps and the
    suggestion says so. The scale k is scanned on a log grid over ``k_range``
    and refined by a bounded scalar search (the objective is concave in k), on
    a set of critical samples grown until the optimum over them is the optimum
    over all samples (cutting planes; a few evaluations on all samples,
    whatever ``n_grid``).

    Parameters
    ----------
    robot, t, theta, theta_dot, qdd_m, Kps, Kds, B, qd_m, reading :
        As in :func:`check_stability`.
    k_range : (float, float)
        Range of k scanned.
    n_grid : int
        Points of the log grid.

    Returns
    -------
    KSuggestion
    """
    gains = TheoremGains.from_values(Kps, Kds, B, 1.0, robot.n_slaves)
    samples = TheoremSamples.from_robot(robot, t, theta, theta_dot, qdd_m, qd_m)
    return _suggest_K(samples, gains, reading, k_range, n_grid)
