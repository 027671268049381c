"""Joint-space desired trajectories (pdsc.motion.trajectory) and the quintic Hermite interpolant
(pdsc.motion.interpolation): derivatives against finite differences, the scalar and vectorised paths,
and the interpolant against SciPy's BPoly."""

import functools

import numpy as np
import pytest
from scipy.interpolate import BPoly

from pdsc.motion.contours import Contour, TrochoidSegment, paper_contour
from pdsc.motion.interpolation import QuinticHermite
from pdsc.model.kinematics import Placement, Planar3R, Task, ee_placement, ik_planar_3r
from pdsc.model.robot import load_robot
from pdsc.motion.trajectory import IKOptions, JointTrajectory

NAMES = ["zigzag", "diamond", "circle", "epitrochoid"]


@functools.lru_cache(maxsize=None)
def arm(name=None):
    return load_robot(name)


@functools.lru_cache(maxsize=None)
def trajectory(name):
    return JointTrajectory(arm(), paper_contour(name))


def fd5(f, t, h):
    """Five-point central differences: first and second derivative, error O(h^4)."""
    fm2, fm1, f0, fp1, fp2 = (f(t + k * h) for k in (-2, -1, 0, 1, 2))
    return (fm2 - 8 * fm1 + 8 * fp1 - fp2) / (12 * h), (-fm2 + 16 * fm1 - 30 * f0 + 16 * fp1 - fp2) / (12 * h * h)


def interior_times(contour, n, gap, seed):
    t = np.random.default_rng(seed).uniform(0, contour.duration, n)
    return t[np.min(np.abs(t[:, None] - contour.boundaries[None, :]), axis=1) > gap]


# ---------------------------------------------------------------- joint trajectories
@pytest.mark.parametrize("name", NAMES)
def test_sample_derivatives_match_finite_differences_of_positions(name):
    jt = trajectory(name)
    h = 1e-3
    t = interior_times(jt.contour, 300, 3 * h, seed=10)
    theta, theta_dot, theta_ddot = jt.sample(t)
    d1, d2 = fd5(lambda x: jt.sample(x)[0], t, h)
    # Truncation h^4 f^(5) / 30 and h^4 f^(6) / 90, round-off ~eps |theta| / h^2: both far below these.
    np.testing.assert_allclose(theta_dot, d1, rtol=0, atol=1e-7 * np.abs(theta_dot).max())
    np.testing.assert_allclose(theta_ddot, d2, rtol=0, atol=1e-6 * np.abs(theta_ddot).max())


@pytest.mark.parametrize("name", NAMES)
def test_sample_derivatives_match_finite_differences_of_the_exact_ik(name):
    # Independent of the interpolant: the closed-form IK of the contour's exact poses.
    jt = trajectory(name)
    c = jt.contour
    geometry = Planar3R.of(arm(), Task())
    h = 1e-3
    t = interior_times(c, 200, 3 * h, seed=11)
    theta, theta_dot, theta_ddot = jt.sample(t)
    # Solve along t + k h for each t, so the unwrapping is along the stencil.
    stencils = np.array([ik_planar_3r(geometry, c.pose(ti + h * np.arange(-2, 3)).p) for ti in t])
    fm2, fm1, f0, fp1, fp2 = np.moveaxis(stencils, 1, 0)
    shift = 2 * np.pi * np.round((f0 - theta) / (2 * np.pi))
    np.testing.assert_allclose(f0 - shift, theta, rtol=0, atol=1e-11)
    d1 = (fm2 - 8 * fm1 + 8 * fp1 - fp2) / (12 * h)
    d2 = (-fm2 + 16 * fm1 - 30 * f0 + 16 * fp1 - fp2) / (12 * h * h)
    np.testing.assert_allclose(theta_dot, d1, rtol=0, atol=1e-7 * np.abs(theta_dot).max())
    np.testing.assert_allclose(theta_ddot, d2, rtol=0, atol=1e-6 * np.abs(theta_ddot).max())


@pytest.mark.parametrize("name", NAMES)
def test_segment_boundaries_are_at_rest(name):
    jt = trajectory(name)
    _, theta_dot, theta_ddot = jt.sample(jt.contour.boundaries)
    assert np.abs(theta_dot).max() < 1e-12 and np.abs(theta_ddot).max() < 1e-12


@pytest.mark.parametrize("name", NAMES)
def test_at_equals_sample(name):
    jt = trajectory(name)
    b = jt.contour.boundaries
    t = np.concatenate([np.random.default_rng(12).uniform(0, jt.duration, 200), b, b[1:-1] - 1e-12,
                        b[1:-1] + 1e-12, [-0.5, jt.duration + 0.5]])
    th, thd, thdd = jt.sample(t)
    for i, ti in enumerate(t):
        a = jt.at(float(ti))
        np.testing.assert_allclose(a[0], th[i], rtol=0, atol=1e-13)
        np.testing.assert_allclose(a[1], thd[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a[2], thdd[i], rtol=0, atol=1e-10)


@functools.lru_cache(maxsize=None)
def redundant(robot_name, kind):
    """A small circle in a horizontal plane through a well-conditioned configuration of a redundant arm."""
    robot = arm(robot_name)
    theta0 = robot.random_angles(np.random.default_rng(11), spread=1.0)
    M = ee_placement(robot, theta0)
    placement = Placement(origin=tuple(M.translation - [0.05, 0.0, 0.0]), rotation=np.eye(3), tool=M.rotation)
    small = Contour("small_circle", (TrochoidSegment(0.04, 0.01, 0.0, 0.0, 0.0, 0.0, 2.0),), "nonlinear")
    return JointTrajectory(robot, small, Task(kind, placement), IKOptions(theta0=tuple(theta0)))


@pytest.mark.parametrize("robot_name, kind", [("ur5", "position"), ("panda", "pose")])
def test_redundant_arm_trajectory_is_one_consistent_path(robot_name, kind):
    # Joint rates of a redundant arm are not unique; whichever path is chosen, its sampled
    # velocities and accelerations must be the derivatives of its sampled positions.
    jt = redundant(robot_name, kind)
    robot, task = jt.robot, jt.task
    assert task.dim < robot.nv and jt.ik_method == "dls"
    h = 1e-3
    t = interior_times(jt.contour, 100, 3 * h, seed=13)
    theta, theta_dot, theta_ddot = jt.sample(t)
    d1, d2 = fd5(lambda x: jt.sample(x)[0], t, h)
    np.testing.assert_allclose(theta_dot, d1, rtol=0, atol=1e-7 * np.abs(theta_dot).max())
    np.testing.assert_allclose(theta_ddot, d2, rtol=0, atol=1e-6 * np.abs(theta_ddot).max())
    # and it realises the contour's task rates (J theta_dot = v, J theta_ddot + Jdot theta_dot = a).
    s = jt.contour.pose(t)
    for i in range(len(t)):
        v, a = task.desired(s.p[i], s.dp[i], s.ddp[i])
        J = task.jacobian(robot, theta[i])
        np.testing.assert_allclose(J @ theta_dot[i], v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(J @ theta_ddot[i] + task.drift(robot, theta[i], theta_dot[i]), a, rtol=0, atol=1e-7)
        np.testing.assert_allclose(task.residual(robot, theta[i], s.p[i]), 0.0, atol=1e-9)


# ---------------------------------------------------------------- the quintic Hermite interpolant
def _bpoly(x, y, dy, ddy):
    return [BPoly.from_derivatives(x, np.stack([y[:, j], dy[:, j], ddy[:, j]], 1)) for j in range(y.shape[1])]


def test_quintic_hermite_matches_scipy_bpoly():
    rng = np.random.default_rng(14)
    x = np.sort(rng.uniform(-2.0, 3.0, 15))
    y, dy, ddy = (rng.normal(0, s, (15, 3)) for s in (1.0, 3.0, 10.0))
    qh = QuinticHermite(x, y, dy, ddy)
    ref = _bpoly(x, y, dy, ddy)
    span = x[-1] - x[0]
    xs = np.concatenate([rng.uniform(x[0], x[-1], 2000), x, x[0] - 0.05 * span * rng.random(20),
                         x[-1] + 0.05 * span * rng.random(20)])
    for nu in range(3):
        want = np.stack([p(xs, nu) for p in ref], 1)
        got = qh(xs, nu)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
        scalar = np.array([qh.eval3(xi)[nu] for xi in xs])
        np.testing.assert_allclose(scalar, got, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # Interpolation: nodal values and derivatives are reproduced.
    for nu, want in enumerate((y, dy, ddy)):
        np.testing.assert_allclose(qh(x, nu), want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    # All three at once: the same numbers, to the bit.
    for nu, got in enumerate(qh.derivatives(xs)):
        np.testing.assert_array_equal(got, qh(xs, nu))


def test_sampled_desired_motion_is_remembered_per_time_grid_and_handed_out_as_copies(zigzag):
    traj, _ = zigzag
    grids = [np.linspace(0.0, traj.duration, n) for n in (101, 102, 103, 104, 105)]
    fresh = [traj._sample(t) for t in grids]
    for _ in range(2):
        for t, want in zip(grids, fresh):
            got = traj.sample(t)
            for a, b in zip(got, want):
                np.testing.assert_array_equal(a, b)
            got[0][:] = np.nan  # the caller's copy: the next call is not changed
    assert len(traj._sampled) == 4
    # The same times in another array object (and a scalar) hit or miss alike.
    np.testing.assert_array_equal(traj.sample(grids[-1].copy())[1], fresh[-1][1])
    np.testing.assert_allclose(traj.sample(0.7)[0][0], traj.at(0.7)[0], rtol=1e-14)


def test_angles_are_the_sampled_angles_to_the_bit_remembered_or_not(zigzag):
    traj, _ = zigzag
    t = np.sort(np.random.default_rng(5).uniform(-0.1, traj.duration + 0.1, 777))  # beyond both ends too
    fresh = traj.angles(t)
    want = traj._sample(t)[0]
    np.testing.assert_array_equal(fresh, want)
    traj.sample(t)
    kept = traj.angles(t)
    np.testing.assert_array_equal(kept, want)
    kept[:] = np.nan  # a copy: the remembered grid is not changed
    np.testing.assert_array_equal(traj.angles(t), want)


def test_quintic_hermite_bad_input():
    y = np.zeros((3, 1))
    # A repeated node (a corner) is not one interpolant: position-domain references keep a piece per side.
    for x in ([0.0, 0.5, 0.5], [0.0, 1.0, 0.5], [1.0, 1.0, 1.0]):
        with pytest.raises(ValueError, match="at least two strictly increasing nodes"):
            QuinticHermite(x, y, y, y)
    with pytest.raises(ValueError, match="at least two strictly increasing nodes"):
        QuinticHermite([0.0], y[:1], y[:1], y[:1])
    with pytest.raises(ValueError, match="nu must be 0, 1 or 2"):
        QuinticHermite([0.0, 1.0, 2.0], y, y, y)(0.5, 3)
