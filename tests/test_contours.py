"""Contours (pdsc.motion.contours): the quintic of Eq. (41), the paper's four contours, user contours,
bad input, and the contour-error geometry (distance to the desired path)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pdsc.motion.contours import (Contour, LineSegment, circle, diamond, epitrochoid, paper_contour,
                           quintic, zigzag)
from pdsc.errors import ContourError

PAPER = {"zigzag": zigzag, "diamond": diamond, "circle": circle, "epitrochoid": epitrochoid}


def fd5(f, t, h):
    """Five-point central differences of ``f`` at ``t``: first and second derivative, error O(h^4)."""
    fm2, fm1, f0, fp1, fp2 = (f(t + k * h) for k in (-2, -1, 0, 1, 2))
    return (fm2 - 8 * fm1 + 8 * fp1 - fp2) / (12 * h), (-fm2 + 16 * fm1 - 30 * f0 + 16 * fp1 - fp2) / (12 * h * h)


def away_from_boundaries(contour, t, gap):
    return t[np.min(np.abs(t[:, None] - contour.boundaries[None, :]), axis=1) > gap]


# ---------------------------------------------------------------- the quintic, Eq. (41)
def test_quintic_boundary_conditions_are_exact():
    r, dr, ddr = quintic(np.array([0.0, 1.0]))
    assert r.tolist() == [0.0, 1.0]
    assert dr.tolist() == [0.0, 0.0]
    assert ddr.tolist() == [0.0, 0.0]


def test_quintic_matches_eq41_and_its_derivatives():
    tau = np.linspace(0.0, 1.0, 1001)
    r, dr, ddr = quintic(tau)
    # Round-off of either evaluation order: eps * (10 + 15 + 6) ~ 7e-15.
    np.testing.assert_allclose(r, 10 * tau**3 - 15 * tau**4 + 6 * tau**5, rtol=0, atol=1e-14)
    inner = tau[2:-2]
    d1, d2 = fd5(lambda x: quintic(x)[0], inner, 1e-3)
    np.testing.assert_allclose(dr[2:-2], d1, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ddr[2:-2], d2, rtol=0, atol=1e-8)
    # The pose rests before the start and after the end.
    r, dr, ddr = quintic(np.array([-0.5, 1.5]))
    assert r.tolist() == [0.0, 1.0] and dr.tolist() == [0.0, 0.0] and ddr.tolist() == [0.0, 0.0]


# ---------------------------------------------------------------- the paper's contours
@pytest.mark.parametrize("name, duration, corners, phi", [
    ("zigzag", 4.0, [(0.50, 0.10), (0.60, 0.40), (0.70, 0.10), (0.80, 0.40), (0.90, 0.10)], 1.047),
    ("diamond", 6.0, [(0.70, 0.70), (0.90, 0.50), (0.70, 0.30), (0.50, 0.50), (0.70, 0.70)], 1.047),
])
def test_linear_contours_pass_the_spec_points(name, duration, corners, phi):
    c = paper_contour(name)
    assert c.duration == pytest.approx(duration, abs=1e-15)
    assert c.kind == "linear"
    times = np.linspace(0.0, duration, len(corners))
    s = c.pose(times)
    np.testing.assert_allclose(s.p[:, :2], corners, rtol=0, atol=1e-15)
    # Rest-to-rest at every corner (Eq. 41 per segment).
    np.testing.assert_allclose(s.dp, 0.0, atol=1e-15)
    np.testing.assert_allclose(s.ddp, 0.0, atol=1e-15)
    # Straight lines between the corners at the quintic's mid point, constant phi throughout.
    mid = c.pose(times[:-1] + 0.5 * np.diff(times)).p
    np.testing.assert_allclose(mid[:, :2], 0.5 * (np.array(corners[:-1]) + corners[1:]), atol=1e-15)
    np.testing.assert_allclose(c.pose(np.linspace(0, duration, 777)).p[:, 2], phi, atol=1e-15)


@pytest.mark.parametrize("name, duration, start, phi, peak", [
    ("circle", 8.0, (0.60, 0.0), 1.047, (0.77, 0.88)),
    ("epitrochoid", 4.0, (0.62, 0.30), 0.524, (1.56, 2.12)),
])
def test_nonlinear_contours_match_the_spec(name, duration, start, phi, peak):
    c = paper_contour(name)
    assert c.duration == duration and c.kind == "nonlinear"
    s = c.pose(np.array([0.0, duration]))
    np.testing.assert_allclose(s.p, [(*start, phi)] * 2, rtol=0, atol=1e-12)
    t = np.linspace(0.0, duration, 400001)
    v = c.pose(t).dp
    # The spec prints two decimals: agree to half a unit of the last one.
    np.testing.assert_allclose(np.abs(v[:, :2]).max(axis=0), peak, rtol=0, atol=0.005)


def test_circle_peak_speed_closed_form():
    # |v| = R * 2 pi * r'(tau) / T, largest at tau = 1/2 where r' = 15/8 and the velocity is along y.
    v = circle().pose(np.linspace(0.0, 8.0, 8001)).dp
    expected = 0.6 * 2 * np.pi * 15 / 8 / 8.0
    assert np.abs(v[:, 1]).max() == pytest.approx(expected, rel=1e-12)
    assert np.linalg.norm(v[:, :2], axis=1).max() == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("name", list(PAPER))
def test_pose_derivatives_match_finite_differences(name):
    c = PAPER[name]()
    h = 1e-3
    t = away_from_boundaries(c, np.random.default_rng(3).uniform(0, c.duration, 300), 3 * h)
    s = c.pose(t)
    d1, d2 = fd5(lambda x: c.pose(x).p, t, h)
    scale_v, scale_a = np.abs(s.dp).max(), np.abs(s.ddp).max()
    # Truncation h^4 f^(5) / 30 and round-off ~eps / h^2 are both < 1e-8 of the scales here.
    np.testing.assert_allclose(s.dp, d1, rtol=0, atol=1e-8 * scale_v)
    np.testing.assert_allclose(s.ddp, d2, rtol=0, atol=1e-7 * scale_a)


def test_paper_contour_by_name_and_unknown_name():
    for name, make in PAPER.items():
        assert paper_contour(name) == make()
    with pytest.raises(ContourError, match="unknown contour 'spiral'") as exc:
        paper_contour("spiral")
    assert "zigzag" in str(exc.value) and "epitrochoid" in str(exc.value)


# ---------------------------------------------------------------- user contours
def test_polyline_durations_and_poses():
    poses = [(0.4, 0.0, 0.0), (0.5, 0.2, 0.3), (0.3, 0.3, 0.3), (0.3, 0.1, -0.2)]
    durations = [0.5, 1.2, 2.0]
    c = Contour.polyline(poses, durations)
    np.testing.assert_allclose(c.boundaries, [0.0, 0.5, 1.7, 3.7])
    s = c.pose(c.boundaries)
    np.testing.assert_allclose(s.p, poses, atol=1e-15)
    # Mid-segment: half-way, at the quintic's peak rate 15/8 per unit of tau, zero acceleration.
    a, b = np.array(poses[:-1]), np.array(poses[1:])
    T = np.array(durations)
    s = c.pose(c.boundaries[:-1] + 0.5 * T)
    np.testing.assert_allclose(s.p, 0.5 * (a + b), atol=1e-15)
    np.testing.assert_allclose(s.dp, (b - a) * 15 / 8 / T[:, None], atol=1e-14)
    np.testing.assert_allclose(s.ddp, 0.0, atol=1e-13)
    # One duration for all segments.
    np.testing.assert_allclose(Contour.polyline(poses, 0.7).boundaries, [0, 0.7, 1.4, 2.1])


def _circle_func(R=0.6, phi=1.047):
    w = 2 * np.pi

    def f(u):
        return np.stack([R * np.cos(w * u), R * np.sin(w * u), np.full_like(u, phi)], 1)

    def df(u):
        return np.stack([-R * w * np.sin(w * u), R * w * np.cos(w * u), 0 * u], 1)

    def ddf(u):
        return np.stack([-R * w**2 * np.cos(w * u), -R * w**2 * np.sin(w * u), 0 * u], 1)

    return f, df, ddf


def test_parametric_contour_with_and_without_derivatives():
    f, df, ddf = _circle_func()
    ref = circle()
    t = np.linspace(0.0, 8.0, 2001)
    r = ref.pose(t)
    exact = Contour.parametric(f, 8.0, dfunc=df, ddfunc=ddf).pose(t)
    for got, want in zip((exact.p, exact.dp, exact.ddp), (r.p, r.dp, r.ddp)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)
    # Fourth-order differences with h = 1e-3: documented ~1e-9 relative on smooth paths.
    approx = Contour.parametric(f, 8.0).pose(t)
    np.testing.assert_allclose(approx.p, r.p, rtol=0, atol=1e-15)
    np.testing.assert_allclose(approx.dp, r.dp, rtol=0, atol=1e-9 * np.abs(r.dp).max())
    np.testing.assert_allclose(approx.ddp, r.ddp, rtol=0, atol=1e-9 * np.abs(r.ddp).max())
    # and the difference is really there (the fallback is used, not the analytic path)
    assert np.abs(approx.dp - r.dp).max() > 0


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("duration", [0.0, -1.5, float("nan")])
def test_bad_durations_are_named(duration):
    with pytest.raises(ContourError, match=rf"segment 2 has duration {duration}; it must be > 0"):
        Contour.polyline([(0, 0, 0), (1, 0, 0), (1, 1, 0)], [1.0, duration], name="mine")
    with pytest.raises(ContourError, match=rf"'mine'.*duration {duration}"):
        Contour.parametric(_circle_func()[0], duration, name="mine")


def test_bad_shapes_are_named():
    with pytest.raises(ContourError, match=r"poses must be \(K\+1, 3\).*got shape \(2, 2\)"):
        Contour.polyline([(0, 0), (1, 0)], 1.0)
    with pytest.raises(ContourError, match=r"got shape \(1, 3\)"):
        Contour.polyline([(0, 0, 0)], 1.0)
    with pytest.raises(ContourError, match=r"got shape \(3,\)"):
        Contour.polyline(np.zeros(3), 1.0)
    with pytest.raises(ContourError, match=r"2 segment\(s\) need one duration or 2; got 3"):
        Contour.polyline([(0, 0, 0), (1, 0, 0), (1, 1, 0)], [1.0, 2.0, 3.0])
    bad = Contour.parametric(lambda u: np.zeros((len(u), 2)), 1.0)
    with pytest.raises(ContourError, match=r"shape \(N, 3\) = \(x, y, phi\); got \(1, 2\)"):
        bad.pose(0.3)
    with pytest.raises(ContourError, match="has no segment"):
        Contour("empty", ())
    with pytest.raises(ContourError, match="needs d = 0"):
        epitrochoid().segments[0].circle_distance([[0.0, 0.0]])


# ---------------------------------------------------------------- contour error geometry
def test_circle_distance_matches_closed_form():
    pts = np.random.default_rng(0).uniform(-1.0, 1.0, (3000, 2))
    c = circle()
    expected = np.abs(np.linalg.norm(pts, axis=1) - 0.6)
    np.testing.assert_allclose(c.segments[0].circle_distance(pts), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(c.distance(pts), expected, rtol=0, atol=1e-12)


def test_epitrochoid_distance_matches_brute_force():
    c = epitrochoid()
    u = np.linspace(0.0, 1.0, 500_001)
    path = c.segments[0].path(u)
    dense = path.p[:, :2]
    spacing = np.linalg.norm(np.diff(dense, axis=0), axis=1).max()
    (dx, dy), (ddx, ddy) = path.dp[:, :2].T, path.ddp[:, :2].T
    kappa = (np.abs(dx * ddy - dy * ddx) / np.hypot(dx, dy) ** 3).max()
    rng = np.random.default_rng(1)
    pts = np.concatenate([rng.uniform(-0.3, 0.9, (1500, 2)),
                          dense[rng.integers(0, len(dense), 500)] + rng.normal(0, 0.01, (500, 2))])
    brute = cKDTree(dense).query(pts)[0]
    got = c.distance(pts)
    # The nearest sample is at most spacing / 2 along the path from the true foot point, so the sampled
    # minimum overestimates the true one by at most (spacing / 2)^2 (1 + kappa d) / (2 d), and by at
    # most spacing / 2 as d -> 0; the refined distance can never exceed the sampled one.
    assert np.all(got <= brute + 1e-13)
    d = np.maximum(got, 1e-12)
    bound = np.minimum(spacing**2 * (1 + kappa * d) / (8 * d), spacing / 2) + 1e-13
    assert np.all(brute - got <= bound)


def _dense_reference_distance(xy_of_u, pts, n_dense=400_001):
    """Distance to the path ``xy_of_u(u) -> (N, 2)``, independently of pdsc: the two nearest of a dense
    sampling (both ends of a closed path where it closes), each followed by golden-section search of
    the squared distance between its neighbours; the smaller result."""
    u = np.linspace(0.0, 1.0, n_dense)

    def f(v):
        return ((xy_of_u(v) - pts) ** 2).sum(1)

    g = (np.sqrt(5.0) - 1.0) / 2.0
    best = np.full(len(pts), np.inf)
    for i in cKDTree(xy_of_u(u)).query(pts, k=2)[1].T:
        lo, hi = u[np.maximum(i - 1, 0)], u[np.minimum(i + 1, n_dense - 1)]
        for _ in range(80):
            a, b = hi - g * (hi - lo), lo + g * (hi - lo)
            left = f(a) < f(b)
            hi, lo = np.where(left, b, hi), np.where(left, lo, a)
        best = np.minimum(best, f(0.5 * (lo + hi)))
    return np.sqrt(best)


def _trochoid_xy(R1, R2, d, a, b):
    R = R1 + R2

    def xy(u):
        return np.stack([R * np.cos(2 * np.pi * u) - d * np.cos(2 * np.pi * R / R2 * u) + a,
                         R * np.sin(2 * np.pi * u) - d * np.sin(2 * np.pi * R / R2 * u) + b], 1)
    return xy


def _ellipse(u):
    return np.stack([0.4 * np.cos(2 * np.pi * u) + 0.1, 0.2 * np.sin(2 * np.pi * u), np.zeros_like(u)], 1)


@pytest.mark.parametrize("case", ["epitrochoid", "circle", "parametric ellipse"])
def test_curve_distance_exact_against_a_dense_independent_reference(case):
    if case == "parametric ellipse":
        c = Contour.parametric(_ellipse, 2.0)
        xy, centre, size = (lambda u: _ellipse(u)[:, :2]), np.array([0.1, 0.0]), 0.4
    else:
        c = PAPER[case]()
        s = c.segments[0]
        xy, centre, size = _trochoid_xy(s.R1, s.R2, s.d, s.a, s.b), np.array([s.a, s.b]), s.R1 + s.R2 + s.d
    rng = np.random.default_rng(7)
    on = xy(rng.uniform(0, 1, 600))
    pts = np.concatenate([centre + rng.uniform(-1.5 * size, 1.5 * size, (1500, 2)),   # far and inside
                          on[:300] + rng.normal(0, 1e-3, (300, 2)),                   # near, like the runs
                          on[300:] + rng.normal(0, 1e-6, (300, 2)),
                          xy(np.array([0.0, 1.0, 1e-7, 1 - 1e-7]))])                   # at the closing point
    ref = _dense_reference_distance(xy, pts)
    np.testing.assert_allclose(c.distance(pts), ref, rtol=0, atol=1e-9)
    proj = c.project(pts)
    np.testing.assert_allclose(np.linalg.norm(proj - pts, axis=1), ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", list(PAPER))
def test_distance_is_zero_on_the_path_and_project_lands_on_it(name):
    c = PAPER[name]()
    rng = np.random.default_rng(2)
    # Include the last stretch before the end: on a closed path it ends where it starts.
    t = np.concatenate([rng.uniform(0, c.duration, 500), c.duration * (1 - np.geomspace(1e-5, 0.02, 50))])
    on = c.pose(t).p[:, :2]
    assert c.distance(on).max() < 1e-12
    np.testing.assert_allclose(c.project(on), on, atol=1e-12)
    off = on + rng.normal(0, 0.05, on.shape)
    proj = c.project(off)
    assert c.distance(proj).max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(off - proj, axis=1), c.distance(off), rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", list(PAPER))
def test_nearest_points_is_distance_and_project_in_one(name):
    """One search for both (the metrics keep the nearest points for the path figures): the
    same numbers as distance() and project() called apart, to the last bit."""
    c = PAPER[name]()
    rng = np.random.default_rng(3)
    off = c.pose(rng.uniform(0, c.duration, 400)).p[:, :2] + rng.normal(0, 0.03, (400, 2))
    dist, near = c.nearest_points(off)
    np.testing.assert_array_equal(dist, c.distance(off))
    np.testing.assert_array_equal(near, c.project(off))
    assert c.nearest_points(off, points_too=False)[1] is None


def test_line_segment_distance_hand_computed():
    seg = LineSegment((0.0, 0.0, 0.0), (3.0, 4.0, 0.0), 1.0)  # length 5, direction (0.6, 0.8)
    e, n = np.array([0.6, 0.8]), np.array([0.8, -0.6])
    pts = np.array([
        (1.5, 2.0) + 2 * n,            # beside the middle: perpendicular distance 2
        (3.0, 4.0) + 1 * e,            # beyond the end along the line: 1
        -1 * e,                        # before the start along the line: 1
        (3.0, 4.0) + 3 * e + 4 * n,    # beyond the end and off the line: 5 (to the end point)
        (4.0, -3.0),                   # perpendicular at the start: 5
        (0.6, 0.8),                    # on the segment
    ])
    dist, u = seg.nearest(pts)
    np.testing.assert_allclose(dist, [2.0, 1.0, 1.0, 5.0, 5.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(u, [0.5, 1.0, 0.0, 1.0, 0.0, 0.2], rtol=0, atol=1e-15)
    # A zero-length segment is a point.
    dot = LineSegment((1.0, 1.0, 0.0), (1.0, 1.0, 0.0), 1.0)
    assert dot.nearest([[4.0, 5.0]])[0][0] == pytest.approx(5.0, abs=1e-15)


def test_polyline_distance_is_the_nearest_segment():
    c = zigzag()
    pts = np.array([(0.7, 0.5),     # above the middle peak region: nearest corners (0.6, 0.4), (0.8, 0.4)
                    (0.6, 0.1),     # between the first two legs, equally far from both
                    (0.45, 0.1),    # before the start along x
                    (0.75, 0.25)])  # on the third leg
    leg = np.hypot(0.1, 0.3)
    expected = [np.sqrt(0.02), 0.1 * 0.3 / leg, 0.05, 0.0]
    np.testing.assert_allclose(c.distance(pts), expected, rtol=0, atol=1e-15)
