"""The four controllers, one step at fixed states, against the laws of the spec written out here.

Every expected torque is computed in the test from the spec's formulas
(the paper's Sec. 3-4 under the readings of docs/readings.md) with hand-written matrices; the module is
used only for the inputs of the laws (the desired motion q_d(t) and the
position-domain lookup q_sd(q_m)).
"""

import numpy as np
import pytest

from pdsc.motion.contours import paper_contour
from pdsc.control.laws import (CONTROLLERS, GAIN_PRESETS, Gains, MasterRateFloor, PositionDomainSynchronizationControl,
                              PositionSynchronizationControl, TimeDomainPD, gain_preset, make_controller,
                              position_domain_pd, synchronization_matrix)
from pdsc.errors import GainError
from pdsc.motion.reference import PositionDomainReference
from pdsc.motion.trajectory import JointTrajectory

T3 = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 0.0, 1.0]])
T2 = np.array([[1.0, -1.0], [-1.0, 1.0]])

# Sec. 5.1.4 of the paper (docs/readings.md, "Paper gains").
PAPER_GAINS = {
    "linear": dict(Kp=(9090, 8300, 6720), Kd=(9870, 7900, 7475), Ks=(9.6, 4.9, 1.2), B=(6.5, 6.7, 8.5)),
    "nonlinear": dict(Kp=(6895, 7500, 7530), Kd=(4850, 7350, 8580), Ks=(580, 765, 690), B=(13.1, 13.4, 12.9)),
}


def perturbed_state(traj, t, rng, scale=1e-3, vscale=1e-2):
    q, v, _ = traj.at(t)
    return q + scale * rng.standard_normal(3), v + vscale * rng.standard_normal(3)


def desired(traj, t):
    q, v, _ = traj.sample(np.array([t]))
    return q[0], v[0]


def slave_law(gains, ref, t, theta, theta_dot, v_min=0.05, B=None, form="max"):
    """Eq. (12) with the divisor of docs/readings.md ("Master rate floor"): Kps (I+BT) e_s + Kds (I+BT) ed_s / w."""
    Kp, Kd = np.asarray(gains.Kp), np.asarray(gains.Kd)
    B = np.asarray(gains.B if B is None else B, dtype=float)
    q_sd, dq_sd, _, sigma = ref.sample(np.array([t]), np.array([theta[0]]))
    q_sd, dq_sd, sigma = q_sd[0], dq_sd[0], sigma[0]
    e_s = q_sd - theta[1:]
    ed_s = dq_sd * theta_dot[0] - theta_dot[1:]
    if form == "max":
        w = max(sigma * theta_dot[0], v_min)
    else:
        w = np.hypot(max(sigma * theta_dot[0], 0.0), v_min)
    IBT = np.eye(2) + np.diag(B[1:]) @ T2
    return np.diag(Kp[1:]) @ IBT @ e_s + np.diag(Kd[1:]) @ IBT @ ed_s / w, (e_s, ed_s, sigma, IBT)


def master_law(gains, traj, t, theta, theta_dot):
    q, v = desired(traj, t)
    return gains.Kp[0] * (q[0] - theta[0]) + gains.Kd[0] * (v[0] - theta_dot[0])


# ------------------------------------------------------------------ synchronization matrix
@pytest.mark.parametrize("n", range(2, 11))
def test_synchronization_matrix_properties(n):
    T = synchronization_matrix(n)
    rng = np.random.default_rng(n)
    e = rng.standard_normal(n)
    # eps_i = e_i - e_(i+1), cyclic.
    np.testing.assert_allclose(T @ e, e - np.roll(e, -1), atol=1e-15)
    # Positive semidefinite (symmetric part), with z^T T z = 1/2 sum (z_i - z_(i+1))^2.
    S = 0.5 * (T + T.T)
    assert np.linalg.eigvalsh(S).min() > -1e-12
    assert e @ T @ e == pytest.approx(0.5 * np.sum((e - np.roll(e, -1)) ** 2), rel=1e-12)
    # Null space: equal errors, and nothing else.
    np.testing.assert_allclose(T @ np.ones(n), 0.0, atol=1e-15)
    assert np.linalg.matrix_rank(T) == n - 1
    assert np.all(np.diag(T) == 1) and np.count_nonzero(T) == 2 * n


def test_synchronization_matrix_small_sizes():
    np.testing.assert_array_equal(synchronization_matrix(3), T3)
    np.testing.assert_array_equal(synchronization_matrix(2), T2)
    np.testing.assert_array_equal(synchronization_matrix(1), [[0.0]])
    with pytest.raises(ValueError, match="n >= 1, got 0"):
        synchronization_matrix(0)


# ------------------------------------------------------------------ gains
@pytest.mark.parametrize("kind", ["linear", "nonlinear"])
def test_presets_are_the_papers_table(kind):
    g = gain_preset(kind)
    for name, values in PAPER_GAINS[kind].items():
        assert getattr(g, name) == tuple(float(v) for v in values), name
    assert GAIN_PRESETS[kind] == g


@pytest.mark.parametrize("field, values, message", [
    ("Kp", (1.0, 0.0, 1.0), r"gain Kp\[2\] = 0.0 must be > 0"),
    ("Kd", (1.0, 1.0, -3.0), r"gain Kd\[3\] = -3.0 must be > 0 and finite"),
    ("B", (1.0, -0.5, 1.0), r"gain B\[2\] = -0.5 must be >= 0"),
    ("Ks", (np.nan, 1.0, 1.0), r"gain Ks\[1\] = nan must be >= 0 and finite"),
    ("Kd", (1.0, 1.0), r"gain Kd has 2 entries; Kp has 3"),
    ("B", (1.0, 1.0, 1.0, 1.0), r"gain B has 4 entries; Kp has 3"),
])
def test_bad_gains_name_the_gain_and_joint(field, values, message):
    kw = dict(Kp=(1.0, 1.0, 1.0), Kd=(1.0, 1.0, 1.0), Ks=(1.0, 1.0, 1.0), B=(1.0, 1.0, 1.0))
    kw[field] = values
    with pytest.raises(GainError, match=message):
        Gains(**kw)


def test_gains_of_the_wrong_size_for_the_robot(zigzag):
    traj, ref = zigzag
    g = Gains(Kp=(1.0, 1.0), Kd=(1.0, 1.0), Ks=(0.0, 0.0), B=(0.0, 0.0))
    for build in (lambda: TimeDomainPD(g, traj), lambda: PositionSynchronizationControl(g, traj),
                  lambda: PositionDomainSynchronizationControl(g, traj, ref)):
        with pytest.raises(GainError, match="gains are given for 2 joints, the robot has 3"):
            build()


def test_unknown_names_raise():
    with pytest.raises(GainError, match="unknown gain preset 'curvy'"):
        gain_preset("curvy")
    with pytest.raises(GainError, match="v_min = 0.0 must be > 0"):
        MasterRateFloor(v_min=0.0)
    with pytest.raises(GainError, match="unknown floor form 'soft'"):
        MasterRateFloor(form="soft")


def test_unknown_controller_and_coupling(zigzag):
    traj, ref = zigzag
    with pytest.raises(GainError, match="unknown controller 'PID'"):
        make_controller("PID", gain_preset("linear"), traj, ref)
    with pytest.raises(GainError, match="unknown PSC coupling 'derivative'"):
        PositionSynchronizationControl(gain_preset("linear"), traj, "derivative")


# ------------------------------------------------------------------ TDC-PD and PSC
@pytest.mark.parametrize("t", [0.2, 0.5, 1.37, 3.9])
def test_tdc_pd_one_step(zigzag, t):
    traj, _ = zigzag
    g = gain_preset("linear")
    theta, theta_dot = perturbed_state(traj, t, np.random.default_rng(1))
    q, v = desired(traj, t)
    expected = np.diag(g.Kp) @ (q - theta) + np.diag(g.Kd) @ (v - theta_dot)
    np.testing.assert_allclose(TimeDomainPD(g, traj).torque(t, theta, theta_dot, np.zeros(0)), expected, rtol=1e-9)


@pytest.mark.parametrize("t", [0.4, 2.5, 6.1])
def test_psc_default_form_one_step(circle, t):
    traj, _ = circle
    g = gain_preset("nonlinear")
    theta, theta_dot = perturbed_state(traj, t, np.random.default_rng(2))
    q, v = desired(traj, t)
    e, ed = q - theta, v - theta_dot
    eps, epsd = T3 @ e, T3 @ ed
    B = np.diag(g.B)
    e_star, ed_star = e + B @ eps, ed + B @ epsd
    expected = np.diag(g.Kp) @ e_star + np.diag(g.Kd) @ ed_star + np.diag(g.Ks) @ eps
    psc = PositionSynchronizationControl(g, traj)
    assert psc.n_internal == 0
    np.testing.assert_allclose(psc.torque(t, theta, theta_dot, np.zeros(0)), expected, rtol=1e-9)
    # The coupling matters: without it the law is a PD plus Ks eps.
    assert np.abs(expected - (np.diag(g.Kp) @ e + np.diag(g.Kd) @ ed + np.diag(g.Ks) @ eps)).max() > 1.0


@pytest.mark.parametrize("t", [0.4, 2.5])
def test_psc_integral_form_one_step(circle, t):
    traj, _ = circle
    g = gain_preset("nonlinear")
    rng = np.random.default_rng(3)
    theta, theta_dot = perturbed_state(traj, t, rng)
    z = 1e-3 * rng.standard_normal(3)
    q, v = desired(traj, t)
    e, ed = q - theta, v - theta_dot
    eps = T3 @ e
    B = np.diag(g.B)
    # e* = e + B int T^T eps dt, so ed* = ed + B T^T eps.
    e_star, ed_star = e + B @ z, ed + B @ T3.T @ eps
    expected = np.diag(g.Kp) @ e_star + np.diag(g.Kd) @ ed_star + np.diag(g.Ks) @ eps
    psc = PositionSynchronizationControl(g, traj, "integral")
    assert psc.n_internal == 3
    np.testing.assert_allclose(psc.torque(t, theta, theta_dot, z), expected, rtol=1e-9)
    rate = psc.internal_rate(t, theta, theta_dot, z)[0]
    np.testing.assert_allclose(rate, T3.T @ eps, rtol=1e-9, atol=1e-15)
    assert "integral" in psc.describe()["coupling"]


# ------------------------------------------------------------------ PDSC / PDC-PD
@pytest.mark.parametrize("t", [0.3, 0.5, 0.8])
def test_pdsc_one_step_eq12_and_eq13_increasing_master(zigzag, t):
    traj, ref = zigzag
    g = gain_preset("linear")
    theta, theta_dot = perturbed_state(traj, t, np.random.default_rng(4))
    assert theta_dot[0] > 0.2  # the first zigzag segment: master increasing, well above the floor
    pdsc = PositionDomainSynchronizationControl(g, traj, ref)
    tau = pdsc.torque(t, theta, theta_dot, np.zeros(0))
    expected_s, (e_s, ed_s, sigma, IBT) = slave_law(g, ref, t, theta, theta_dot)
    assert sigma == 1
    np.testing.assert_allclose(tau[1:], expected_s, rtol=1e-9)
    # Eq. (13): tau_s = Kps e*_s + Kds ed*_s / qd_m with e* = e + B eps, eps = T e.
    B = np.diag(g.B[1:])
    e_star = e_s + B @ T2 @ e_s
    ed_star = ed_s + B @ T2 @ ed_s
    eq13 = np.diag(g.Kp[1:]) @ e_star + np.diag(g.Kd[1:]) @ ed_star / theta_dot[0]
    np.testing.assert_allclose(tau[1:], eq13, rtol=1e-9)
    # Master row: time-domain PD.
    assert tau[0] == pytest.approx(master_law(g, traj, t, theta, theta_dot), rel=1e-10)


@pytest.mark.parametrize("t", [1.3, 1.5, 1.7])
def test_pdsc_decreasing_master_divides_by_its_progress(zigzag, t):
    traj, ref = zigzag
    g = gain_preset("linear")
    theta, theta_dot = perturbed_state(traj, t, np.random.default_rng(5))
    assert theta_dot[0] < -0.2
    pdsc = PositionDomainSynchronizationControl(g, traj, ref)
    tau = pdsc.torque(t, theta, theta_dot, np.zeros(0))
    expected_s, (e_s, ed_s, sigma, IBT) = slave_law(g, ref, t, theta, theta_dot)
    assert sigma == -1
    np.testing.assert_allclose(tau[1:], expected_s, rtol=1e-9)
    # w = -qd_m = |qd_m|: Eq. (13)'s derivative term times sigma = -1.
    Kps_bar, Kds_bar = np.diag(g.Kp[1:]) @ IBT, np.diag(g.Kd[1:]) @ IBT
    np.testing.assert_allclose(tau[1:], Kps_bar @ e_s - Kds_bar @ ed_s / theta_dot[0], rtol=1e-9)


@pytest.mark.parametrize("t, qd_m, divisor", [
    (0.5, 0.01, 0.05),     # increasing segment, master below the floor
    (0.5, -0.3, 0.05),     # increasing segment, master moving backwards (gravity at a start)
    (0.5, 0.0, 0.05),
    (1.5, 0.3, 0.05),      # decreasing segment, master moving the wrong way
    (1.5, -0.02, 0.05),    # decreasing segment, below the floor
    (1.5, -0.3, 0.3),      # decreasing segment, above the floor: |qd_m|
])
def test_master_rate_floor(zigzag, t, qd_m, divisor):
    traj, ref = zigzag
    g = gain_preset("linear")
    theta, theta_dot = perturbed_state(traj, t, np.random.default_rng(6))
    theta_dot[0] = qd_m
    pdsc = PositionDomainSynchronizationControl(g, traj, ref, MasterRateFloor(v_min=0.05))
    tau = pdsc.torque(t, theta, theta_dot, np.zeros(0))
    _, (e_s, ed_s, _, IBT) = slave_law(g, ref, t, theta, theta_dot)
    expected = np.diag(g.Kp[1:]) @ IBT @ e_s + np.diag(g.Kd[1:]) @ IBT @ ed_s / divisor
    np.testing.assert_allclose(tau[1:], expected, rtol=1e-9)


def test_floor_is_continuous_and_leaves_no_kick_at_standstill(zigzag):
    traj, ref = zigzag
    g = gain_preset("linear")
    pdsc = PositionDomainSynchronizationControl(g, traj, ref, MasterRateFloor(v_min=0.05))
    theta, theta_dot = perturbed_state(traj, 0.5, np.random.default_rng(7))
    # Continuous across qd_m = v_min.
    below, above = theta_dot.copy(), theta_dot.copy()
    below[0], above[0] = 0.05 - 1e-9, 0.05 + 1e-9
    t_b = pdsc.torque(0.5, theta, below, np.zeros(0))[1:]
    t_a = pdsc.torque(0.5, theta, above, np.zeros(0))[1:]
    assert np.abs(t_b - t_a).max() < 1e-6 * np.abs(t_a).max()
    # All joints at rest: the whole quotient ed_s / w is regularised, so the derivative term
    # is 0 (regularising only qd_s / qd_m would leave a kick of order Kds q_sd').
    rest = np.zeros(3)
    tau = pdsc.torque(0.5, theta, rest, np.zeros(0))
    q_sd = ref.sample(np.array([0.5]), np.array([theta[0]]))[0][0]
    IBT = np.eye(2) + np.diag(g.B[1:]) @ T2
    np.testing.assert_allclose(tau[1:], np.diag(g.Kp[1:]) @ IBT @ (q_sd - theta[1:]), rtol=1e-10)


@pytest.mark.parametrize("qd_m", [0.0, 0.03, 0.2, 1.4, -0.4])
def test_smooth_floor_form(zigzag, qd_m):
    traj, ref = zigzag
    g = gain_preset("linear")
    theta, theta_dot = perturbed_state(traj, 0.5, np.random.default_rng(8))
    theta_dot[0] = qd_m
    pdsc = PositionDomainSynchronizationControl(g, traj, ref, MasterRateFloor(v_min=0.05, form="smooth"))
    expected, _ = slave_law(g, ref, 0.5, theta, theta_dot, form="smooth")
    np.testing.assert_allclose(pdsc.torque(0.5, theta, theta_dot, np.zeros(0))[1:], expected, rtol=1e-9)


@pytest.mark.parametrize("t", [0.5, 1.5, 2.4])
def test_pdc_pd_is_pdsc_with_zero_B(zigzag, t):
    traj, ref = zigzag
    g = gain_preset("linear")
    rng = np.random.default_rng(9)
    theta, theta_dot = perturbed_state(traj, t, rng)
    pdc = position_domain_pd(g, traj, ref)
    assert isinstance(pdc, PositionDomainSynchronizationControl) and pdc.name == "PDC-PD"
    zero_B = PositionDomainSynchronizationControl(g.with_B(0.0), traj, ref)
    tau = pdc.torque(t, theta, theta_dot, np.zeros(0))
    np.testing.assert_array_equal(tau, zero_B.torque(t, theta, theta_dot, np.zeros(0)))
    for a, b in zip(pdc.partials(t, theta, theta_dot, np.zeros(0)), zero_B.partials(t, theta, theta_dot, np.zeros(0))):
        np.testing.assert_array_equal(a, b)
    # PDC-PD's law: tau_s = Kps e_s + Kds e_s', master on the time-domain PD.
    _, (e_s, ed_s, sigma, _) = slave_law(g, ref, t, theta, theta_dot)
    w = max(sigma * theta_dot[0], 0.05)
    np.testing.assert_allclose(tau[1:], np.diag(g.Kp[1:]) @ e_s + np.diag(g.Kd[1:]) @ ed_s / w, rtol=1e-9)
    assert tau[0] == pytest.approx(master_law(g, traj, t, theta, theta_dot), rel=1e-10)
    # And the coupling is what PDSC adds.
    pdsc = PositionDomainSynchronizationControl(g, traj, ref)
    assert np.abs(pdsc.torque(t, theta, theta_dot, np.zeros(0))[1:] - tau[1:]).max() > 1.0


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("t", [0.02, 0.5, 1.5, 3.99])
def test_zero_torque_on_the_desired_motion(zigzag, name, t):
    # On the desired state every error vanishes (for the position-domain laws, the
    # lookup q_sd(q_md(t)) must reproduce q_sd(t) and q_sd' qd_md = qd_sd).
    traj, ref = zigzag
    q, v = desired(traj, t)
    ctrl = make_controller(name, gain_preset("linear"), traj, ref)
    tau = ctrl.torque(t, q, v, np.zeros(ctrl.n_internal))
    assert np.abs(tau).max() < 1e-3  # vs O(10) N m for a 1 mrad error


# ------------------------------------------------------------------ partial derivatives
def finite_difference_partials(ctrl, t, theta, theta_dot, z, h=1e-7):
    def f(th, thd, zz):
        return ctrl.torque(t, th, thd, zz)

    def g(th, thd, zz):
        return ctrl.internal_rate(t, th, thd, zz)[0]

    out = []
    for fun in (f, g):
        blocks = []
        for k, x in enumerate((theta, theta_dot, z)):
            cols = []
            for i in range(len(x)):
                xp, xm = x.copy(), x.copy()
                xp[i] += h
                xm[i] -= h
                args_p = [theta, theta_dot, z]
                args_m = [theta, theta_dot, z]
                args_p[k], args_m[k] = xp, xm
                cols.append((fun(*args_p) - fun(*args_m)) / (2 * h))
            blocks.append(np.array(cols).T.reshape(len(fun(theta, theta_dot, z)), len(x)))
        out.append(blocks)
    return out


def partial_cases():
    for name in CONTROLLERS:
        for t in (0.3, 1.6):
            yield name, "zigzag", t, {}
    yield "PSC", "circle", 2.0, {"psc_coupling": "integral"}
    yield "PDSC", "circle", 2.0, {}
    yield "PDSC", "zigzag", 0.5, {"floor": MasterRateFloor(0.05, "smooth")}


@pytest.mark.parametrize("name, contour, t, kw", list(partial_cases()))
def test_partials_match_finite_differences(zigzag, circle, name, contour, t, kw):
    traj, ref = {"zigzag": zigzag, "circle": circle}[contour]
    ctrl = make_controller(name, gain_preset("linear" if contour == "zigzag" else "nonlinear"), traj, ref, **kw)
    rng = np.random.default_rng(10)
    theta, theta_dot = perturbed_state(traj, t, rng)
    if "floor" in kw:
        theta_dot[0] = 0.03  # inside the smooth floor's transition
    z = 1e-3 * rng.standard_normal(ctrl.n_internal)
    A, D, Z = ctrl.partials(t, theta, theta_dot, z)
    (fA, fD, fZ), (gA, gD, gZ) = finite_difference_partials(ctrl, t, theta, theta_dot, z)
    for got, fd in ((A, fA), (D, fD), (Z, fZ)):
        assert got.shape == fd.shape
        np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(fd).max(initial=0.0)))
    _, zq, zv, zz = ctrl.internal_rate(t, theta, theta_dot, z)
    for got, fd in ((zq, gA), (zv, gD), (zz, gZ)):
        np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-8)


def beyond_range_states(traj, ref, rng):
    """States whose measured master lies inside, at and beyond both ends of every master segment's range."""
    w = ref.margin
    for seg in ref.segments:
        for bound, out, t in ((seg.q_max, +1, seg.t_end - 1e-3), (seg.q_min, -1, seg.t_start + 1e-3)):
            for k in (-2.0, 0.5, 2.0, 20.0):
                theta, theta_dot = perturbed_state(traj, t, rng)
                theta[0] = bound + out * k * w
                theta_dot[0] = 0.4 * seg.direction
                yield t, theta, theta_dot


def held_slave_law(gains, ref, t, theta, theta_dot, B, v_min=0.05, segment=None):
    """Eq. (12) with the lookup of docs/readings.md ("Lookup saturation") written out: beyond the range, the slave reference is
    q_sd(sat(q_m)) and its desired velocity q_sd'(sat(q_m)) sat'(q_m) qd_m, sat a tanh band of width margin;
    on the scheduled segment at t, or on ``segment``."""
    seg = ref.segments[ref.segment_at(t) if segment is None else segment]
    q, w_band = theta[0], ref.margin
    bound = seg.q_max if q > seg.q_max else seg.q_min if q < seg.q_min else None
    if bound is None:
        x, s1 = q, 1.0
    else:
        th = np.tanh((q - bound) / w_band)
        x, s1 = bound + w_band * th, 1.0 - th**2
    piece = seg.pieces[int(seg.piece_at(x))]
    e_s = piece(x)[0] - theta[1:]
    ed_s = piece(x, 1)[0] * s1 * theta_dot[0] - theta_dot[1:]
    w = max(seg.direction * theta_dot[0], v_min)
    IBT = np.eye(2) + np.diag(np.asarray(B, dtype=float)[1:]) @ T2
    return np.diag(np.asarray(gains.Kp)[1:]) @ IBT @ e_s + np.diag(np.asarray(gains.Kd)[1:]) @ IBT @ ed_s / w


@pytest.mark.parametrize("name", ["PDC-PD", "PDSC"])
@pytest.mark.parametrize("contour", ["zigzag", "circle"])
def test_torque_beyond_the_range_is_the_chain_ruled_law(zigzag, circle, name, contour):
    traj, ref = {"zigzag": zigzag, "circle": circle}[contour]
    g = gain_preset("linear" if contour == "zigzag" else "nonlinear")
    ctrl = make_controller(name, g, traj, ref)
    B = g.B if name == "PDSC" else (0.0, 0.0, 0.0)
    for t, theta, theta_dot in beyond_range_states(traj, ref, np.random.default_rng(11)):
        ctrl.reset()
        tau = ctrl.torque(t, theta, theta_dot, np.zeros(0))
        expected = held_slave_law(g, ref, t, theta, theta_dot, B)
        np.testing.assert_allclose(tau[1:], expected, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", ["PDC-PD", "PDSC"])
@pytest.mark.parametrize("contour", ["zigzag", "circle"])
def test_partials_match_finite_differences_beyond_the_range(zigzag, circle, name, contour):
    traj, ref = {"zigzag": zigzag, "circle": circle}[contour]
    ctrl = make_controller(name, gain_preset("linear" if contour == "zigzag" else "nonlinear"), traj, ref)
    for t, theta, theta_dot in beyond_range_states(traj, ref, np.random.default_rng(12)):
        ctrl.reset()
        A, D, _ = ctrl.partials(t, theta, theta_dot, np.zeros(0))
        # steps far below the band's width, so that the difference resolves the saturation
        (fA, fD, _), _ = finite_difference_partials(ctrl, t, theta, theta_dot, np.zeros(0), h=1e-4 * ref.margin)
        np.testing.assert_allclose(A, fA, rtol=1e-5, atol=1e-5 * np.abs(fA).max())
        np.testing.assert_allclose(D, fD, rtol=1e-5, atol=1e-5 * np.abs(fD).max())


def test_describe_names_the_readings(zigzag):
    traj, ref = zigzag
    g = gain_preset("linear")
    d = make_controller("PDSC", g, traj, ref, MasterRateFloor(0.07)).describe()
    assert d["master_rate_floor"] == {"v_min": 0.07, "form": "max"} and d["gains"]["B"] == list(g.B)
    assert make_controller("PDC-PD", g, traj, ref).describe()["gains"]["B"] == [0.0, 0.0, 0.0]
    assert make_controller("PSC", g, traj).describe()["coupling"] == "proportional"


def test_a_solver_run_holds_its_segment_to_its_end(robot):
    """The diamond's master reverses at t = 3 s, the end of a solver run. Reached 0.6 mrad short of the
    turning point, the two segments' tables differ there; the run that ends at 3 s evaluates its end in
    its own segment (before, in the next one: the law jumped at the instant the solver had to land on)."""
    traj = JointTrajectory(robot, paper_contour("diamond"))
    ref = PositionDomainReference(traj)
    g = gain_preset("linear")
    ctrl = make_controller("PDSC", g, traj, ref)
    theta = traj.at(3.0)[0]
    theta[0] = ref.segments[0].q_min + 6e-4
    theta_dot = np.array([-4e-4, 1e-3, -2e-3])
    ctrl.reset()
    ctrl.start(1.6)   # a run started after the junction at t = 1.5 s, on the last piece of segment 1
    ctrl.switch(1.6)
    tau_end = ctrl.torque(3.0, theta, theta_dot, np.zeros(0))[1:]
    np.testing.assert_allclose(tau_end, held_slave_law(g, ref, 3.0, theta, theta_dot, g.B, segment=0), rtol=1e-12)
    assert ctrl.switching_surface(3.0, theta) is None  # no junction left in that segment
    ctrl.start(3.0)   # the next run: the next segment
    tau_start = ctrl.torque(3.0, theta, theta_dot, np.zeros(0))[1:]
    np.testing.assert_allclose(tau_start, held_slave_law(g, ref, 3.0, theta, theta_dot, g.B, segment=1), rtol=1e-12)
    assert np.abs(tau_start - tau_end).max() > 100.0
    # Outside a run (after reset) the schedule decides: t = 3 s is the next segment's.
    ctrl.reset()
    np.testing.assert_allclose(ctrl.torque(3.0, theta, theta_dot, np.zeros(0))[1:], tau_start, rtol=1e-14)
