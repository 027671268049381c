"""Error measures of a run, against forward kinematics, hand-written distances and hand sampling."""

import numpy as np
import pytest

from pdsc.control.laws import gain_preset, make_controller
from pdsc.model.kinematics import Task
from pdsc.sim.metrics import ErrorSeries, compute_metrics, master_sample_times
from pdsc.sim.engine import SimulationResult, simulate
from independent import ee_plane_points, polyline_distance

ZIGZAG = [(0.50, 0.10), (0.60, 0.40), (0.70, 0.10), (0.80, 0.40), (0.90, 0.10)]


@pytest.fixture(scope="module")
def runs(robot, zigzag, circle):
    """Short runs crossing the zigzag's first corner, and the start of the circle."""
    out = {}
    for contour, (traj, ref), t_end in (("zigzag", zigzag, 1.6), ("circle", circle, 1.0)):
        kind = "linear" if contour == "zigzag" else "nonlinear"
        for name in ("TDC-PD", "PDSC"):
            out[contour, name] = simulate(robot, make_controller(name, gain_preset(kind), traj, ref), traj,
                                          t_end=t_end)
    return out


def interp_rows(t_new, t, arr):
    return np.column_stack([np.interp(t_new, t, arr[:, j]) for j in range(arr.shape[1])])


# ------------------------------------------------------------------ contour error
@pytest.mark.parametrize("controller", ["TDC-PD", "PDSC"])
def test_contour_error_is_the_distance_of_the_fk_positions(robot, zigzag, runs, controller):
    traj, ref = zigzag
    res = runs["zigzag", controller]
    m = compute_metrics(res, traj, Task(), ref if controller == "PDSC" else None,
                        "slaves" if controller == "PDSC" else "all")
    theta = interp_rows(m.t, res.t, res.theta)
    ee = ee_plane_points(robot, theta)
    np.testing.assert_allclose(m.ee_plane, ee, atol=1e-12)
    np.testing.assert_allclose(m.contour_error.values[:, 0], polyline_distance(ee, ZIGZAG), atol=1e-12)
    np.testing.assert_allclose(m.contour_error.values[:, 0], traj.contour.distance(ee), atol=1e-12)
    assert m.contour_error.values.max() > 1e-6 and m.contour_error.joints == (None,)


def test_contour_error_on_the_circle_is_the_radial_distance(robot, circle, runs):
    traj, _ = circle
    res = runs["circle", "TDC-PD"]
    m = compute_metrics(res, traj, Task())
    ee = ee_plane_points(robot, res.theta)
    np.testing.assert_allclose(m.contour_error.values[:, 0], np.abs(np.linalg.norm(ee, axis=1) - 0.6), atol=1e-9)


# ------------------------------------------------------------------ summaries
def test_mean_sd_max_are_of_absolute_values():
    rng = np.random.default_rng(0)
    v = rng.standard_normal((500, 3)) - 0.3
    s = ErrorSeries("tracking_error", v, (1, 2, 3))
    a = np.abs(v)
    for j in range(3):
        col = a[:, j]
        assert s.mean[j] == pytest.approx(col.sum() / len(col), rel=1e-12)
        assert s.sd[j] == pytest.approx(np.sqrt(((col - col.mean()) ** 2).sum() / len(col)), rel=1e-12)
        assert s.max[j] == pytest.approx(col.max(), rel=0)
    # Not the signed statistics.
    assert np.all(np.abs(s.mean - v.mean(axis=0)) > 0.1)


def test_rows_and_frame(zigzag, runs):
    traj, ref = zigzag
    m = compute_metrics(runs["zigzag", "PDSC"], traj, Task(), ref, "slaves")
    rows = m.rows()
    assert [(r[2], r[3]) for r in rows] == [("contour_error", ""), ("tracking_error", 1), ("tracking_error", 2),
                                            ("tracking_error", 3), ("sync_error", 2), ("sync_error", 3),
                                            ("slave_error", 2), ("slave_error", 3)]
    assert all(r[:2] == ("zigzag", "PDSC") for r in rows)
    row = rows[1]
    e1 = np.abs(m.tracking_error.values[:, 0])
    assert row[4:] == pytest.approx((e1.mean(), e1.std(), e1.max()), rel=1e-12)
    df = m.to_frame()
    assert list(df.columns) == ["contour", "controller", "quantity", "joint", "mean", "sd", "max"] and len(df) == 8


# ------------------------------------------------------------------ synchronization errors
def test_sync_errors_over_all_joints(zigzag, runs):
    traj, _ = zigzag
    res = runs["zigzag", "TDC-PD"]
    m = compute_metrics(res, traj, Task())
    e = res.theta_d - res.theta
    np.testing.assert_allclose(m.tracking_error.values, e, atol=1e-15)
    expected = np.column_stack([e[:, 0] - e[:, 1], e[:, 1] - e[:, 2], e[:, 2] - e[:, 0]])
    np.testing.assert_allclose(m.sync_error.values, expected, atol=1e-15)
    assert m.sync_error.joints == (1, 2, 3) and m.slave_error is None and m.sampling == "time"


def test_sync_errors_over_the_slaves_use_the_position_domain_errors(zigzag, runs):
    traj, ref = zigzag
    m = compute_metrics(runs["zigzag", "PDSC"], traj, Task(), ref, "slaves")
    es = m.slave_error.values
    np.testing.assert_allclose(m.sync_error.values, np.column_stack([es[:, 0] - es[:, 1], es[:, 1] - es[:, 0]]),
                               atol=1e-15)
    assert m.sync_error.joints == (2, 3) and m.slave_error.joints == (2, 3)


# ------------------------------------------------------------------ slave errors
def test_slave_error_is_the_lookup_minus_the_slave_angles(zigzag, runs):
    traj, ref = zigzag
    res = runs["zigzag", "PDSC"]
    m = compute_metrics(res, traj, Task(), ref, "slaves", pd_sampling="time")
    assert m.sampling == "time" and len(m.t) == len(res.t)
    expected = np.array([ref.lookup(t, th[0])[1] - th[1:] for t, th in zip(res.t, res.theta)])
    np.testing.assert_allclose(m.slave_error.values, expected, atol=1e-12)
    # Distinct from the time-domain slave errors q_sd(t) - q_s(t).
    assert np.abs(m.slave_error.values - m.tracking_error.values[:, 1:]).max() > 1e-6


# ------------------------------------------------------------------ master sampling
def synthetic_result(traj, rng, dip=0.0):
    """A result that follows the desired motion with small errors; optionally the master first moves backwards."""
    t = np.arange(0, 4001) * 1e-3
    q, v, _ = traj.sample(t)
    bump = 1e-3 * np.sin(np.outer(t, [3.0, 5.0, 7.0]) + rng.uniform(0, 6, 3))
    theta = q + bump
    # A backwards excursion of the master just after each segment start (gravity sag).
    for b in traj.contour.boundaries[:-1]:
        sign = np.sign(traj.sample(np.array([b + 0.5]))[1][0, 0])
        theta[:, 0] -= sign * dip * np.exp(-((t - b - 0.02) / 0.01) ** 2)
    z = np.zeros((len(t), 0))
    return SimulationResult(t, theta, v, np.zeros_like(theta), z, q, v, "PDSC", "zigzag")


@pytest.mark.parametrize("dip", [0.0, 2e-3])
def test_master_sampling_is_master_equidistant_with_the_same_count(zigzag, dip):
    traj, ref = zigzag
    res = synthetic_result(traj, np.random.default_rng(1), dip)
    ts = master_sample_times(res, ref)
    assert len(ts) == len(res.t)
    assert np.all(np.diff(ts) >= -1e-12)
    th_m = np.interp(ts, res.t, res.theta[:, 0])
    for seg in ref.segments:
        last = seg is ref.segments[-1]
        sel_log = (res.t >= seg.t_start) & ((res.t <= seg.t_end) if last else (res.t < seg.t_end))
        sel = (ts >= seg.t_start - 1e-12) & ((ts <= seg.t_end) if last else (ts < seg.t_end))
        assert sel.sum() == sel_log.sum()
        progress = seg.direction * th_m[sel]
        logged = seg.direction * res.theta[sel_log, 0]
        # Equidistant in the master's progress, from where it starts to the farthest it gets.
        np.testing.assert_allclose(progress, np.linspace(logged[0], logged.max(), sel.sum()), atol=1e-9)
    # The metrics use these samples: the same count, errors at the interpolated states.
    m = compute_metrics(res, traj, Task(), ref, "slaves")
    assert m.sampling == "master" and len(m.t) == len(res.t)
    np.testing.assert_allclose(m.t, ts)
    expected = traj.sample(ts)[0] - interp_rows(ts, res.t, res.theta)
    np.testing.assert_allclose(m.tracking_error.values, expected, atol=1e-12)


def test_bad_sampling_name(zigzag, runs):
    traj, ref = zigzag
    with pytest.raises(ValueError, match="pd_sampling must be 'master' or 'time', got 'space'"):
        compute_metrics(runs["zigzag", "PDSC"], traj, Task(), ref, "slaves", pd_sampling="space")
