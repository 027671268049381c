"""Position-domain references (pdsc.motion.reference): the lookup against the time-domain trajectory
(Eqs. 1-4), where the master is split, stalling/reversing masters, and the smooth saturation."""

import functools
import re

import numpy as np
import pytest
from scipy.optimize import brentq

from pdsc.motion.contours import Contour, FunctionSegment, paper_contour, quintic
from pdsc.errors import SegmentError
from pdsc.model.kinematics import Planar3R, Task, ik_planar_3r
from pdsc.motion.reference import PositionDomainReference
from pdsc.model.robot import load_robot
from pdsc.motion.trajectory import IKOptions, JointTrajectory

NAMES = ["zigzag", "diamond", "circle", "epitrochoid"]
L1, L2, L3 = 0.50, 0.50, 0.30  # Table 1


@functools.lru_cache(maxsize=None)
def arm():
    return load_robot()


@functools.lru_cache(maxsize=None)
def reference(name, nodes=801):
    jt = JointTrajectory(arm(), paper_contour(name), options=IKOptions(nodes_per_segment=nodes))
    return PositionDomainReference(jt)


def node_times(contour, n):
    """Exact times of the IK nodes u = i / (n - 1) of every segment (the quintic inverted by root finding)."""
    u = np.linspace(0, 1, n)
    tau = np.array([0.0] + [brentq(lambda x, ui=ui: quintic(x)[0] - ui, 0, 1, xtol=1e-16) for ui in u[1:-1]] + [1.0])
    return np.concatenate([b + seg.duration * tau for b, seg in zip(contour.boundaries, contour.segments)])


def residuals(ref, t):
    """Eqs. (1), (3), (4) along the desired motion: lookup at the desired master angle vs the time domain."""
    theta, theta_dot, theta_ddot = ref.trajectory.sample(t)
    q_sd, d1, d2, sigma = ref.sample(t, theta[:, 0])
    qd_m, qdd_m = theta_dot[:, [0]], theta_ddot[:, [0]]
    return (q_sd - theta[:, 1:],
            d1 * qd_m - theta_dot[:, 1:],
            d2 * qd_m**2 + qdd_m * d1 - theta_ddot[:, 1:],
            theta, theta_dot, theta_ddot, sigma)


def master_velocity_fd(contour, t, elbow=1, h=1e-5):
    """The master's velocity from central differences of the closed-form IK of the exact poses."""
    g = Planar3R.of(arm(), Task())
    out = []
    for ti in np.atleast_1d(t):
        th = ik_planar_3r(g, contour.pose(np.array([ti - h, ti + h])).p, elbow)
        out.append((th[1, 0] - th[0, 0]) / (2 * h))
    return np.array(out)


# ---------------------------------------------------------------- lookup consistency
@pytest.mark.parametrize("name", NAMES)
def test_lookup_is_exact_at_the_nodes(name):
    ref = reference(name)
    t = node_times(ref.trajectory.contour, IKOptions().nodes_per_segment)
    e0, e1, e2, _, theta_dot, theta_ddot, _ = residuals(ref, t)
    assert np.abs(e0).max() < 1e-12
    assert np.abs(e1).max() < 1e-11 * np.abs(theta_dot).max()
    assert np.abs(e2).max() < 1e-9 * np.abs(theta_ddot).max()


@pytest.mark.parametrize("name", NAMES)
def test_lookup_is_consistent_along_the_whole_contour(name):
    ref = reference(name)
    t = np.linspace(0.0, ref.trajectory.duration, 4001)
    e0, e1, e2, theta, theta_dot, theta_ddot, sigma = residuals(ref, t)
    # Between nodes the lookup interpolates in q_m, the trajectory in u: errors of a quintic
    # Hermite, O(h^6), O(h^5), O(h^4) (the convergence test below); the epitrochoid, whose master
    # nearly stalls near t = 1.6 s (q_s'' ~ 2400), is the worst at 1e-10, 1.3e-7, 3e-4 of these scales.
    assert np.abs(e0).max() < 1e-9
    assert np.abs(e1).max() < 1e-6 * np.abs(theta_dot).max()
    assert np.abs(e2).max() < 1e-4 * np.abs(theta_ddot).max()
    # The reported direction is the sign of qd_m wherever the master moves.
    moving = np.abs(theta_dot[:, 0]) > 1e-6
    assert np.all(sigma[moving] == np.sign(theta_dot[moving, 0]))
    # Scalar and vectorised lookups agree.
    for i in range(0, len(t), 97):
        _, v, d, dd = ref.lookup(t[i], theta[i, 0])
        np.testing.assert_allclose(np.concatenate([v, d, dd]),
                                   np.concatenate(ref.sample(t[i], theta[i, 0])[:3]).ravel(), rtol=1e-12, atol=1e-12)


def test_lookup_error_converges_as_a_quintic_hermite():
    errs = []
    for n in (401, 801):
        e0, e1, e2, *_ = residuals(reference("epitrochoid", n), np.linspace(0.0, 4.0, 4001))
        errs.append([np.abs(e).max() for e in (e0, e1, e2)])
    ratio = np.array(errs[0]) / np.array(errs[1])
    # Halving the node spacing: 2^6, 2^5, 2^4 in theory; at least half of each.
    assert ratio[0] > 32 and ratio[1] > 16 and ratio[2] > 8


# ---------------------------------------------------------------- where the master is split
SPLITS = {  # contour: (time intervals, contour segments merged) of the master segments
    "zigzag": ([(0, 1), (1, 2), (2, 3), (3, 4)], [(0,), (1,), (2,), (3,)]),
    "diamond": ([(0, 3), (3, 6)], [(0, 1), (2, 3)]),
    "circle": ([(0, 8)], [(0,)]),
    "epitrochoid": ([(0, 4)], [(0,)]),
}


@pytest.mark.parametrize("name", NAMES)
def test_master_is_split_where_it_reverses(name):
    ref = reference(name)
    c = ref.trajectory.contour
    intervals, merged = SPLITS[name]
    assert [(s.t_start, s.t_end) for s in ref.segments] == intervals
    assert [s.contour_segments for s in ref.segments] == merged
    for s in ref.segments:
        # Independently: the sign of the master's velocity from the exact IK, inside the interval.
        t = np.linspace(s.t_start, s.t_end, 2003)[1:-1]
        t = t[np.min(np.abs(t[:, None] - c.boundaries[None, :]), axis=1) > 1e-3]
        assert np.all(np.sign(master_velocity_fd(c, t)) == s.direction)
        q_m = ref.trajectory.sample(np.linspace(s.t_start, s.t_end, 20001))[0][:, 0]
        assert s.q_min == pytest.approx(q_m.min(), abs=1e-12) and s.q_max == pytest.approx(q_m.max(), abs=1e-12)
    # Consecutive master segments have opposite directions (merging is complete).
    d = [s.direction for s in ref.segments]
    assert all(a != b for a, b in zip(d, d[1:]))
    assert ref.describe().count("\n") == len(ref.segments) - 1


def test_unmerged_segments_are_the_contour_segments():
    merged = reference("diamond")
    ref = PositionDomainReference(merged.trajectory, merge_segments=False)
    c = ref.trajectory.contour
    assert [(s.t_start, s.t_end) for s in ref.segments] == [(c.boundaries[k], c.boundaries[k + 1]) for k in range(4)]
    assert [s.contour_segments for s in ref.segments] == [(0,), (1,), (2,), (3,)]
    assert [s.direction for s in ref.segments] == [-1, -1, 1, 1]
    # The same table on each contour segment: the lookups agree where both are on that segment's piece.
    t = np.linspace(0.05, 5.95, 60)
    q_m = ref.trajectory.sample(t)[0][:, 0]
    for a, b in zip(ref.sample(t, q_m)[:3], merged.sample(t, q_m)[:3]):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # Beyond the end of contour segment 1 the unmerged lookup holds its end; the merged one runs into piece 2.
    # (The master decreases on segment 1: its end is q_min.)
    s1 = ref.segments[0]
    beyond = s1.q_min - 0.01
    held = ref.lookup(1.4, beyond)[1]
    np.testing.assert_allclose(held, s1.pieces[0](np.array([s1.q_min - ref.margin * np.tanh(0.01 / ref.margin)]))[0],
                               atol=1e-15)
    assert np.max(np.abs(merged.lookup(1.4, beyond)[1] - held)) > 1e-3


def test_segment_schedule_is_by_time():
    ref = reference("zigzag")
    assert [ref.segment_at(t) for t in (-1.0, 0.0, 0.999, 1.0, 2.5, 3.0, 4.0, 9.0)] == [0, 0, 0, 1, 2, 3, 3, 3]
    # A master angle that belongs to another segment's range does not switch the segment.
    seg, *_ = ref.lookup(0.5, ref.segments[3].q_max)
    assert seg is ref.segments[0]


@pytest.mark.parametrize("name, segment, interval", [("diamond", 2, "1.500 .. 3.000"),
                                                     ("epitrochoid", 1, "0.000 .. 4.000")])
def test_master_reversing_inside_a_segment_is_an_error_naming_it(name, segment, interval):
    c = paper_contour(name)
    jt = JointTrajectory(arm(), c, options=IKOptions(elbow=-1))
    with pytest.raises(SegmentError, match=rf"reverses inside contour segment {segment} \(t = {interval} s\)") as exc:
        PositionDomainReference(jt)
    t_near = float(re.search(r"near t = ([\d.]+) s", str(exc.value)).group(1))
    # The turning point, found independently: the root of the exact IK's master velocity.
    t0, t1 = c.boundaries[segment - 1], c.boundaries[segment]
    t = np.linspace(t0, t1, 801)[1:-1]
    v = master_velocity_fd(c, t, elbow=-1)
    i = np.flatnonzero(np.sign(v) != np.sign(v[0]))[0]
    t_turn = brentq(lambda x: master_velocity_fd(c, x, elbow=-1)[0], t[i - 1], t[i])
    assert t_near == pytest.approx(t_turn, abs=5e-3)


def _still_master_path(u, q1=0.3):
    """Poses of the Table 1 arm with joint 1 at ``q1`` while joints 2 and 3 move (by hand-written FK)."""
    u = np.asarray(u, dtype=float)
    q12 = q1 + 1.0 + 0.6 * u
    q123 = q12 - 0.5 - 0.4 * u
    x = L1 * np.cos(q1) + L2 * np.cos(q12) + L3 * np.cos(q123)
    y = L1 * np.sin(q1) + L2 * np.sin(q12) + L3 * np.sin(q123)
    return np.stack([x, y, q123], 1)


def test_master_that_does_not_move_is_an_error_naming_the_interval():
    still = FunctionSegment(_still_master_path, 1.5)
    jt = JointTrajectory(arm(), Contour("still", (still,)))
    assert np.abs(jt.sample(np.linspace(0, 1.5, 101))[1][:, 0]).max() < 1e-8
    with pytest.raises(SegmentError, match=r"'joint1' does not move in contour segment 1 \(t = 0.000 .. 1.500 s\)"):
        PositionDomainReference(jt)
    # The same stretch after a segment in which the master turns joint 1 from 0.1 to 0.3 rad: segment 2.
    lead_in = FunctionSegment(lambda u: _still_master_path(np.zeros_like(u), q1=0.1 + 0.2 * np.asarray(u)), 0.8)
    jt = JointTrajectory(arm(), Contour("moves_then_still", (lead_in, still)))
    with pytest.raises(SegmentError, match=r"does not move in contour segment 2 \(t = 0.800 .. 2.300 s\)"):
        PositionDomainReference(jt)


# ---------------------------------------------------------------- saturation beyond the range
def held_lookup(s, w, q):
    """The lookup of docs/readings.md ("Lookup saturation") written out: r(q) = q_sd(sat(q)), sat = bound + w tanh((q - bound) / w) beyond the
    range, and r', r'' by the chain rule (the piece's own derivatives times sat', sat'')."""
    bound = s.q_max if q > s.q_max else s.q_min if q < s.q_min else None
    if bound is None:
        x, s1, s2 = q, 1.0, 0.0
    else:
        th = np.tanh((q - bound) / w)
        x, s1, s2 = bound + w * th, 1.0 - th**2, -2.0 * th * (1.0 - th**2) / w
    piece = s.pieces[int(s.piece_at(x))]
    v, d, dd = piece(x)[0], piece(x, 1)[0], piece(x, 2)[0]
    return x, v, d * s1, dd * s1**2 + d * s2


def beyond(s, w, at_bound=True):
    """Measured master angles inside, at (unless ``at_bound`` is False) and beyond both ends of a segment's
    range."""
    for bound, out in ((s.q_max, +1), (s.q_min, -1)):
        for k in (-3.0, 0.0, 0.3, 1.0, 3.0, 30.0, 1e5):
            if k == 0.0 and not at_bound:
                continue
            yield bound + out * k * w


@pytest.mark.parametrize("name", NAMES)
def test_lookup_beyond_the_range_holds_the_end_values_by_the_chain_rule(name):
    ref = reference(name)
    w = ref.margin
    for s in ref.segments:
        t = 0.5 * (s.t_start + s.t_end)
        for q in beyond(s, w):
            x, v, d, dd = held_lookup(s, w, q)
            assert s.q_min - w <= x <= s.q_max + w
            _, v2, d2, dd2 = ref.lookup(t, q)
            scale = 1.0 + np.abs(dd).max()
            np.testing.assert_allclose(v2, v, atol=1e-14)
            np.testing.assert_allclose(d2, d, atol=1e-12 * scale)
            np.testing.assert_allclose(dd2, dd, atol=1e-12 * scale)
            sv, sd, sdd, _ = ref.sample(np.array([t]), np.array([q]))
            np.testing.assert_allclose(sv[0], v, atol=1e-14)
            np.testing.assert_allclose(sd[0], d, atol=1e-12 * scale)
            np.testing.assert_allclose(sdd[0], dd, atol=1e-12 * scale)
        # far beyond the range the slaves are held: the reference's slope in q_m vanishes
        for far in (s.q_max + 50 * w, s.q_min - 50 * w):
            _, v_far, d_far, dd_far = ref.lookup(t, far)
            assert np.abs(d_far).max() < 1e-30 and np.abs(dd_far).max() < 1e-25
            end = s.q_max if far > s.q_max else s.q_min
            np.testing.assert_allclose(v_far, held_lookup(s, w, end)[1], atol=w * (np.abs(held_lookup(s, w, end)[2]).max() + 1))


@pytest.mark.parametrize("name", ["zigzag", "diamond", "circle"])
def test_lookup_derivatives_match_finite_differences_inside_and_beyond_the_range(name):
    ref = reference(name)
    w = ref.margin
    for s in ref.segments:
        t = 0.5 * (s.t_start + s.t_end)
        # r''' jumps by about 2 r' / w^2 at the bound itself (r'' is continuous there, see the C2
        # test), which a central difference straddling the bound cannot resolve
        for q in beyond(s, w, at_bound=False):
            h = 1e-3 * w
            _, vp, dp, _ = ref.lookup(t, q + h)
            _, vm, dm, _ = ref.lookup(t, q - h)
            _, _, d, dd = ref.lookup(t, q)
            scale = 1.0 + np.abs(d).max() + w * np.abs(dd).max()
            np.testing.assert_allclose((vp - vm) / (2 * h), d, atol=1e-6 * scale)
            np.testing.assert_allclose((dp - dm) / (2 * h), dd, atol=1e-6 * (1.0 + np.abs(dd).max()) + 1e-6 * scale / w)


@pytest.mark.parametrize("name", ["zigzag", "circle"])
def test_saturated_lookup_is_c2_at_the_bounds(name):
    ref = reference(name)
    for s in ref.segments:
        t = 0.5 * (s.t_start + s.t_end)
        for bound, out in ((s.q_max, +1), (s.q_min, -1)):
            # Inside the range the lookup is the interpolant itself.
            _, v_in, d_in, dd_in = ref.lookup(t, bound)
            eps = 1e-3 * ref.margin**2
            _, v_out, d_out, dd_out = ref.lookup(t, bound + out * eps)
            scale = np.abs(v_in).max() + np.abs(d_in).max() + np.abs(dd_in).max()
            np.testing.assert_allclose(v_out, v_in, atol=1e-8 * scale)
            np.testing.assert_allclose(d_out, d_in, atol=1e-6 * scale)
            # the saturation's second derivative vanishes at the bound; its third, -2 / margin^2, enters
            # at O(eps / margin^2)
            np.testing.assert_allclose(dd_out, dd_in, atol=1e-2 * scale)


# ------------------------------------------------------------------ the hand-over at a master reversal
def test_the_hand_over_at_a_reversal_reached_short_of_the_turning_point():
    """The diamond's master turns at t = 3 s; measured 0.6 mrad short of the turning point, the two
    segments' tables differ there, and the lookup passes from the old to the new with the quintic law."""
    ref = PositionDomainReference(reference("diamond").trajectory, reversal_blend=0.02)
    assert reference("diamond").reversal_blend == 0.0  # the default: at the instant
    tau = ref.reversal_blend
    old, new = ref.segments
    t_k = new.t_start
    assert (t_k, old.direction, new.direction) == (3.0, -1, 1) and tau > 0
    turn = old.q_min
    assert new.q_min == pytest.approx(turn, abs=1e-12)
    p_old, p_new = old.pieces[-1], new.pieces[0]
    # Both tables pass through the turning point; short of it they part, to first order by the slopes' difference.
    np.testing.assert_allclose(p_old(np.array([turn]))[0], p_new(np.array([turn]))[0], atol=1e-12)
    q = turn + 6e-4
    r_old, r_new = (np.array([p(np.array([q]), k)[0] for k in range(3)]) for p in (p_old, p_new))
    jump = r_new[0] - r_old[0]
    np.testing.assert_allclose(jump, (p_new(np.array([turn]), 1)[0] - p_old(np.array([turn]), 1)[0]) * 6e-4,
                               rtol=0.05, atol=1e-6)
    assert np.abs(jump).max() > 1e-4
    pieces = [len(old.pieces) - 1, 0]

    def at(t):
        return ref.evaluate(t, q, pieces)

    # Up to and at the switch: the old segment's table, no time derivative.
    for t in (t_k - 1e-9, t_k):
        sigma, v, d, dd, rt, rtq = at(t)
        assert sigma == -1.0
        for got, want in zip((v, d, dd), r_old):
            np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
        assert np.all(rt == 0) and np.all(rtq == 0)
    # Half-way: beta = 1/2, beta' = 30/16 / tau (Eq. 41 at tau/T = 1/2); the direction passes through 0.
    sigma, v, d, dd, rt, rtq = at(t_k + 0.5 * tau)
    assert sigma == pytest.approx(0.0, abs=1e-12)
    for got, a, b in zip((v, d, dd), r_old, r_new):
        np.testing.assert_allclose(got, 0.5 * (a + b), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(rt, 1.875 / tau * jump, rtol=1e-12)
    np.testing.assert_allclose(rtq, 1.875 / tau * (r_new[1] - r_old[1]), rtol=1e-12)
    # C2 in time at the switch: beta = u^3 (10 - 15 u + 6 u^2), u = (t - t_k) / tau, leaves 0 as u^3.
    v = at(t_k + 1e-2 * tau)[1]
    np.testing.assert_allclose(v - r_old[0], 1e-6 * (10 - 0.15 + 6e-4) * jump, rtol=1e-6)
    # r_t is dr/dt (central differences), r_tq its q_m-derivative.
    t = t_k + 0.3 * tau
    h = 1e-6 * tau
    np.testing.assert_allclose(at(t)[4], (at(t + h)[1] - at(t - h)[1]) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(at(t)[5], (at(t + h)[2] - at(t - h)[2]) / (2 * h), rtol=1e-5)
    # After the blend: the new segment's own table.
    for t in (t_k + tau, t_k + 2 * tau):
        sigma, v, d, dd, rt, rtq = at(t)
        assert sigma == 1.0 and np.all(rt == 0) and np.all(rtq == 0)
        for got, want in zip((v, d, dd), r_new):
            np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
    # The vectorised sample (pieces by position) is the same function.
    ts = t_k + tau * np.array([-0.5, 0.0, 1e-4, 0.3, 0.5, 0.9, 1.0, 3.0])
    got = ref.sample(ts, np.full(len(ts), q))
    for i, t in enumerate(ts):
        for g, want in zip(got[:3], at(t)[1:4]):
            np.testing.assert_allclose(g[i], want, rtol=1e-13, atol=1e-13)
    # reversal_blend = 0: the switch at the instant (the table jumps by `jump` at t_k).
    hard = PositionDomainReference(ref.trajectory, reversal_blend=0.0)
    np.testing.assert_allclose(hard.evaluate(t_k - 1e-9, q, pieces)[1], r_old[0], atol=1e-14)
    np.testing.assert_allclose(hard.evaluate(t_k, q, pieces)[1], r_new[0], atol=1e-14)


def test_a_hand_over_longer_than_a_segment_is_refused():
    with pytest.raises(SegmentError, match=r"reversal_blend = 1\.5 s .* master segment 2 \(t = 1\.000 \.\. 2\.000 s\)"):
        PositionDomainReference(reference("zigzag").trajectory, reversal_blend=1.5)
