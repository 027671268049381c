"""Perturbations: each part against a closed form, finite differences or an independent construction.

- band-limited noise: exact mean/RMS over its period (orthogonality of the sinusoids), an
  empty spectrum above the bandwidth, near-Gaussian values, analytic rate = finite differences,
  seeded streams;
- quantiser: levels at multiples of the step, |Q(x) - x| <= step/2, RMS error step/sqrt(12)
  (the uniform-quantiser closed form), slope = finite differences;
- saturation and disturbance shapes against their formulas;
- the wrapped controller: the inner law fed the measured state, the filtered derivative
  against the first-order filter's closed-form sinusoidal response, every partial derivative
  against finite differences;
- model error: the payload's change of M and G against the point-mass/sphere closed form on the
  Table 1 arm and against the same payload added as a fixed link in the URDF (Pinocchio merges
  it), inertia scaling against the linearity of M in the inertial parameters, friction scaling
  against Eq. (42) written out; a closed loop on the URDF-built plant matches the ModelError plant.
"""

import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pdsc.motion.contours import paper_contour
from pdsc.control.laws import MasterRateFloor, gain_preset, make_controller
from pdsc.model.dynamics import gravity, mass_matrix
from pdsc.errors import PdscError
from pdsc.model.friction import NoFriction, StribeckFriction
from pdsc.model.kinematics import ee_positions
from pdsc.sim.perturbations import (STREAMS, BandLimitedNoise, Measurement, ModelError, NoiseDisturbance, Perturbation,
                                PerturbedController, Quantizer, SineDisturbance, StepDisturbance, TorqueLimit)
from pdsc.motion.reference import PositionDomainReference
from pdsc.model.robot import Robot, bundled_urdf
from pdsc.sim.engine import SolverOptions, simulate
from pdsc.motion.trajectory import JointTrajectory

LENGTHS = np.array([0.5, 0.5, 0.3])       # Table 1
INERTIAS = np.array([0.1, 0.1, 0.05])     # about each COM, normal to the plane
GRAVITY = 9.81


def period_grid(noise, points_per_component=4):
    """Equidistant samples over exactly one period, finer than Nyquist for the top harmonic."""
    m = points_per_component * noise.n_components
    return np.arange(m) * noise.period / m


# ------------------------------------------------------------------ band-limited noise
def test_noise_mean_and_rms_over_a_period_are_exact():
    noise = BandLimitedNoise(sigma=(1e-3, 2e-4, 5e-5), bandwidth=40.0, n_components=256, seed=3)
    x = noise.signal(3).sample(period_grid(noise))
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-12 * 1e-3)
    np.testing.assert_allclose(np.sqrt((x ** 2).mean(axis=0)), [1e-3, 2e-4, 5e-5], rtol=1e-10)


def test_noise_rate_rms_is_the_closed_form_and_matches_finite_differences():
    noise = BandLimitedNoise(sigma=1e-3, bandwidth=50.0, n_components=128, seed=1)
    sig = noise.signal(2)
    t = period_grid(noise)
    rates = np.array([sig.value_and_rate(ti)[1] for ti in t])
    n, w0 = noise.n_components, 2 * np.pi * noise.bandwidth / noise.n_components
    # mean square of dn/dt = sum_j a^2 w_j^2 / 2 = sigma^2 w0^2 (N + 1)(2N + 1) / 6
    np.testing.assert_allclose(np.sqrt((rates ** 2).mean(axis=0)), 1e-3 * w0 * np.sqrt((n + 1) * (2 * n + 1) / 6),
                               rtol=1e-9)
    h = 1e-6
    for ti in (0.0, 0.1234, 1.7):
        fd = (sig.value_and_rate(ti + h)[0] - sig.value_and_rate(ti - h)[0]) / (2 * h)
        np.testing.assert_allclose(sig.value_and_rate(ti)[1], fd, rtol=1e-6, atol=1e-12)


def test_noise_fast_evaluation_matches_the_direct_sum():
    noise = BandLimitedNoise(sigma=1e-3, n_components=1024, seed=7)
    sig = noise.signal(3)
    t = np.array([0.0, 0.37, 3.9, 9.99])
    fast = np.array([sig.value_and_rate(ti)[0] for ti in t])
    amplitude = np.abs(sig.coefficients)
    direct = np.stack([(amplitude * np.cos(sig.omega * ti + sig.phase)).sum(axis=1) for ti in t])
    np.testing.assert_allclose(fast, direct, atol=1e-14)


def test_noise_spectrum_is_empty_above_the_bandwidth():
    noise = BandLimitedNoise(sigma=1.0, bandwidth=20.0, n_components=64, seed=0)
    x = noise.signal(1).sample(period_grid(noise, 8))[:, 0]
    power = np.abs(np.fft.rfft(x)) ** 2
    # Bin k of one period is the frequency k B / N: bins 1..N carry the signal, nothing above.
    inside, above = power[1:noise.n_components + 1], power[noise.n_components + 1:]
    assert above.max() < 1e-20 * inside.max()
    assert power[0] < 1e-20 * inside.max()
    assert np.all(inside > 0)


def test_noise_values_are_close_to_gaussian():
    noise = BandLimitedNoise(sigma=1.0, n_components=1024, seed=11)
    x = noise.signal(1).sample(period_grid(noise))[:, 0]
    assert abs(np.mean(np.abs(x) < 1.0) - 0.6827) < 0.02
    assert abs(np.mean(np.abs(x) < 2.0) - 0.9545) < 0.01
    assert abs(np.mean(x ** 4) - 3.0) < 0.15


def test_noise_is_seeded_and_its_streams_and_channels_are_independent():
    # Over one period the correlation of two independent phase sets is sum_j cos(dphi_j) / N,
    # of standard deviation 1 / sqrt(2 N) = 0.022 for N = 1024.
    t = period_grid(BandLimitedNoise(1.0), 3)
    a = BandLimitedNoise(1.0, seed=5).signal(3).sample(t)
    b = BandLimitedNoise(1.0, seed=5).signal(3).sample(t)
    c = BandLimitedNoise(1.0, seed=6).signal(3).sample(t)
    d = BandLimitedNoise(1.0, seed=5).signal(3, STREAMS["disturbance"]).sample(t)
    assert np.array_equal(a, b)
    for other in (c, d):
        assert abs(np.corrcoef(a[:, 0], other[:, 0])[0, 1]) < 0.1
    r = np.corrcoef(a.T)
    assert np.abs(r[np.triu_indices(3, 1)]).max() < 0.1


@pytest.mark.parametrize("kwargs, message", [
    (dict(sigma=-1.0), "sigma = -1.0 must be finite and >= 0"),
    (dict(sigma=1.0, bandwidth=0.0), "bandwidth = 0.0 Hz must be > 0"),
    (dict(sigma=1.0, n_components=0), "n_components = 0 must be >= 1"),
])
def test_noise_bad_input(kwargs, message):
    with pytest.raises(PdscError, match=re.escape(message)):
        BandLimitedNoise(**kwargs)


def test_noise_sigma_per_joint_length_is_checked():
    with pytest.raises(PdscError, match="noise sigma has 2 entries; the robot has 3 joints"):
        BandLimitedNoise((1.0, 2.0)).signal(3)


# ------------------------------------------------------------------ quantiser
def test_quantizer_levels_bound_and_closed_form_rms():
    q = Quantizer.from_bits(10, smoothing=1e-4)
    assert q.step == pytest.approx(2 * np.pi / 1024, rel=1e-15)
    x = np.linspace(-50 * q.step, 50 * q.step, 200_001)
    value, _ = q(x)
    u = x / q.step
    plateau = np.abs(u - np.round(u)) < 0.45
    np.testing.assert_allclose(value[plateau], q.step * np.round(u[plateau]), atol=1e-3 * q.step)
    assert np.abs(value - x).max() <= 0.5 * q.step * (1 + 1e-12)
    # A uniform quantiser's error is uniform on [-step/2, step/2]: RMS step / sqrt(12).
    assert np.sqrt(np.mean((value - x) ** 2)) == pytest.approx(q.step / np.sqrt(12), rel=2e-3)


@pytest.mark.parametrize("smoothing", [0.02, 0.1, 0.5])
def test_quantizer_is_monotone_exact_at_centres_and_slope_matches_finite_differences(smoothing):
    q = Quantizer(0.01, smoothing)
    k = np.arange(-5, 6)
    np.testing.assert_allclose(q(k * 0.01)[0], k * 0.01, atol=1e-15)
    np.testing.assert_allclose(q((k + 0.5) * 0.01)[0], (k + 0.5) * 0.01, atol=1e-15)
    x = np.linspace(-0.05, 0.05, 20001)
    v, slope = q(x)
    assert np.all(np.diff(v) >= 0)
    h = 1e-9
    fd = (q(x + h)[0] - q(x - h)[0]) / (2 * h)
    np.testing.assert_allclose(slope, fd, rtol=1e-5, atol=1e-6)
    r = 1 - smoothing
    assert slope.max() == pytest.approx((1 + r) / (1 - r), rel=1e-3)
    assert slope.min() == pytest.approx((1 - r) / (1 + r), rel=1e-3)


@pytest.mark.parametrize("make, message", [
    (lambda: Quantizer(0.0), "encoder step = 0.0 rad must be finite and > 0"),
    (lambda: Quantizer(0.01, 1.0), "quantizer smoothing = 1.0 must be in (0, 1)"),
    (lambda: Quantizer.from_bits(0), "encoder bits = 0 must be >= 1"),
])
def test_quantizer_bad_input(make, message):
    with pytest.raises(PdscError, match=re.escape(message)):
        make()


# ------------------------------------------------------------------ saturation and disturbances
def test_clip_saturation():
    lim = TorqueLimit((10.0, 5.0, 1.0))
    tau = np.array([12.0, -3.0, -7.0])
    out, slope = lim.apply(tau)
    np.testing.assert_array_equal(out, [10.0, -3.0, -1.0])
    np.testing.assert_array_equal(slope, [0.0, 1.0, 0.0])


def test_tanh_saturation_and_its_slope():
    lim = TorqueLimit(4.0, form="tanh")
    tau = np.array([-20.0, 0.5, 3.0])
    out, slope = lim.apply(tau)
    np.testing.assert_allclose(out, 4.0 * np.tanh(tau / 4.0), rtol=1e-15)
    h = 1e-7
    np.testing.assert_allclose(slope, (lim.apply(tau + h)[0] - lim.apply(tau - h)[0]) / (2 * h), rtol=1e-6, atol=1e-8)
    assert np.all(np.abs(lim.apply(np.linspace(-1e3, 1e3, 101))[0]) <= 4.0)


@pytest.mark.parametrize("make, message", [
    (lambda: TorqueLimit(0.0), "torque limit = 0.0 N m must be > 0"),
    (lambda: TorqueLimit(1.0, "soft"), "unknown saturation 'soft'"),
    (lambda: StepDisturbance(1.0, rise_time=0.0), "step rise_time = 0.0 s must be > 0"),
    (lambda: SineDisturbance(1.0, frequency=-1.0), "sine frequency = -1.0 Hz must be >= 0"),
])
def test_actuator_and_disturbance_bad_input(make, message):
    with pytest.raises(PdscError, match=re.escape(message)):
        make()


def test_step_disturbance_shape():
    step = StepDisturbance((2.0, -1.0, 0.5), t_on=0.2, rise_time=0.01)
    d = np.array([step.torque_at(t, 3) for t in np.linspace(0.0, 0.4, 4001)])
    t = np.linspace(0.0, 0.4, 4001)
    np.testing.assert_array_equal(d[t <= 0.2], 0.0)
    np.testing.assert_allclose(d[t >= 0.21], np.tile([2.0, -1.0, 0.5], ((t >= 0.21).sum(), 1)), rtol=1e-15)
    assert np.all(np.diff(d[:, 0]) >= 0) and np.all(np.diff(d[:, 1]) <= 0)
    # Half-way through the rise the quintic is at 1/2.
    np.testing.assert_allclose(step.torque_at(0.205, 3), [1.0, -0.5, 0.25], rtol=1e-12)


def test_sine_and_noise_disturbance_shapes():
    sine = SineDisturbance((1.0, 2.0, 0.0), frequency=3.0, phase=0.4)
    for t in (0.0, 0.11, 0.5):
        np.testing.assert_allclose(sine.torque_at(t, 3), np.array([1.0, 2.0, 0.0]) * np.sin(6 * np.pi * t + 0.4),
                                   rtol=1e-14)
    noise = BandLimitedNoise(sigma=0.7, bandwidth=10.0, n_components=64, seed=2)
    dist = NoiseDisturbance(noise)
    t = period_grid(noise)
    d = np.array([dist.torque_at(ti, 3) for ti in t])
    np.testing.assert_allclose(np.sqrt((d ** 2).mean(axis=0)), 0.7, rtol=1e-10)
    meas = noise.signal(3, STREAMS["measurement"]).sample(t)
    assert abs(np.corrcoef(d[:, 0], meas[:, 0])[0, 1]) < 0.2


# ------------------------------------------------------------------ the wrapped controller
def test_exact_measurement_wrapper_is_transparent(zigzag):
    traj, ref = zigzag
    inner = make_controller("PDSC", gain_preset("linear"), traj, ref)
    wrapped = PerturbedController(inner)
    rng = np.random.default_rng(0)
    for t in (0.1, 0.7, 1.3):
        th, thd = traj.at(t)[0] + 1e-3 * rng.standard_normal(3), traj.at(t)[1] + 1e-2 * rng.standard_normal(3)
        z = np.zeros(0)
        np.testing.assert_array_equal(wrapped.torque(t, th, thd, z), inner.torque(t, th, thd, z))
        for a, b in zip(wrapped.partials(t, th, thd, z), inner.partials(t, th, thd, z)):
            np.testing.assert_array_equal(a, b)
    assert Perturbation().is_nominal
    robot = traj.robot
    plant, ctrl, friction = Perturbation().apply(robot, inner, StribeckFriction())
    assert plant is robot and ctrl is inner


def test_inner_law_sees_noisy_quantised_angles_and_direct_velocity(zigzag):
    traj, ref = zigzag
    inner = make_controller("TDC-PD", gain_preset("linear"), traj, ref)
    noise = BandLimitedNoise(sigma=2e-3, bandwidth=30.0, n_components=64, seed=4)
    quant = Quantizer(1e-3, 0.05)
    dist = SineDisturbance(3.0, 5.0)
    wrapped = PerturbedController(inner, Measurement(noise, quant), TorqueLimit(50.0), (dist,))
    sig = noise.signal(3, STREAMS["measurement"])
    for t in (0.05, 0.4, 2.2):
        th, thd, _ = traj.at(t)
        th = th + 1e-3
        n = sig.sample([t])[0]
        dn = sig.value_and_rate(t)[1]
        q_meas = quant(th + n)[0]
        expected = np.clip(inner.torque(t, q_meas, thd + dn, np.zeros(0)), -50, 50)
        expected = expected + 3.0 * np.sin(10 * np.pi * t)
        np.testing.assert_allclose(wrapped.torque(t, th, thd, np.zeros(0)), expected, rtol=1e-12, atol=1e-9)


def test_filtered_velocity_follows_the_first_order_filter_response(zigzag):
    traj, ref = zigzag
    inner = make_controller("TDC-PD", gain_preset("linear"), traj, ref)
    cutoff, f, A = 20.0, 7.0, 0.01
    wrapped = PerturbedController(inner, Measurement(velocity="filtered", velocity_cutoff=cutoff),
                                  initial_angles=np.zeros(3))
    assert wrapped.n_internal == 3
    theta = lambda t: A * np.sin(2 * np.pi * f * t) * np.ones(3)  # noqa: E731
    sol = solve_ivp(lambda t, z: wrapped.internal_rate(t, theta(t), np.zeros(3), z)[0], (0, 1.0), np.zeros(3),
                    rtol=1e-10, atol=1e-14, dense_output=True)
    wc, w = 2 * np.pi * cutoff, 2 * np.pi * f
    # H(s) = wc s / (s + wc): |H| = wc w / sqrt(w^2 + wc^2), phase pi/2 - atan(w / wc).
    gain, phase = wc * w / np.hypot(w, wc), np.pi / 2 - np.arctan(w / wc)
    for t in np.linspace(0.5, 1.0, 11):  # 60 filter time constants after the start
        v = wrapped.measure(t, theta(t), np.zeros(3), sol.sol(t))[1]
        np.testing.assert_allclose(v, A * gain * np.sin(w * t + phase), rtol=1e-6, atol=1e-9)


def _fd_check(f, x, analytic, h=1e-7, rtol=1e-5, atol=1e-4):
    fd = np.column_stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(len(x))])
    np.testing.assert_allclose(analytic, fd, rtol=rtol, atol=atol)


@pytest.mark.parametrize("name, psc_coupling", [("PSC", "integral"), ("PDSC", "proportional"), ("TDC-PD", "proportional")])
def test_wrapper_partials_match_finite_differences(zigzag, name, psc_coupling):
    traj, ref = zigzag
    inner = make_controller(name, gain_preset("linear"), traj, ref, MasterRateFloor(0.05, "smooth"), psc_coupling)
    meas = Measurement(BandLimitedNoise(1e-3, 30.0, 64, seed=1), Quantizer(2e-3, 0.3), "filtered", 100.0)
    limit = TorqueLimit(1000.0, "tanh")
    wrapped = PerturbedController(inner, meas, limit, (SineDisturbance(2.0),))
    rng = np.random.default_rng(1)
    t = 0.6
    th0, thd0, _ = traj.at(t)
    th0, thd0 = th0 + 1e-4 * rng.standard_normal(3), thd0 + 1e-3 * rng.standard_normal(3)
    # Filter states near where they would have settled (v_meas close to theta_dot), so the
    # torque stays inside the saturation's steep part and every term is exercised.
    q_meas = wrapped.measure(t, th0, thd0, np.zeros(wrapped.n_internal))[0]
    z0 = 1e-6 * rng.standard_normal(wrapped.n_internal)
    z0[inner.n_internal:] += q_meas - wrapped.q_meas0 - thd0 / wrapped.wc
    _, v_meas, dq, *_ = wrapped.measure(t, th0, thd0, z0)
    slope = limit.apply(inner.torque(t, q_meas, v_meas, z0[:inner.n_internal]))[1]
    assert slope.min() > 0.3 and np.ptp(dq) > 0.1
    A, D, Z = wrapped.partials(t, th0, thd0, z0)
    _fd_check(lambda th: wrapped.torque(t, th, thd0, z0), th0, A)
    _fd_check(lambda thd: wrapped.torque(t, th0, thd, z0), thd0, D)
    _fd_check(lambda z: wrapped.torque(t, th0, thd0, z), z0, Z)
    _, zq, zv, zz = wrapped.internal_rate(t, th0, thd0, z0)
    _fd_check(lambda th: wrapped.internal_rate(t, th, thd0, z0)[0], th0, zq)
    _fd_check(lambda thd: wrapped.internal_rate(t, th0, thd, z0)[0], thd0, zv)
    _fd_check(lambda z: wrapped.internal_rate(t, th0, thd0, z)[0], z0, zz)


def test_disturbance_is_added_after_the_torque_limit(zigzag):
    traj, ref = zigzag
    inner = make_controller("TDC-PD", gain_preset("linear"), traj, ref)
    wrapped = PerturbedController(inner, torque_limit=TorqueLimit(1.0), disturbances=(StepDisturbance(4.0, 0.0),))
    th, thd, _ = traj.at(0.5)
    tau = wrapped.torque(0.5, th + 0.1, thd, np.zeros(0))
    np.testing.assert_allclose(tau, np.sign(inner.torque(0.5, th + 0.1, thd, np.zeros(0))) + 4.0)
    assert wrapped.partials(0.5, th + 0.1, thd, np.zeros(0))[0].max() == 0.0


def test_perturbed_run_is_reproducible_and_seeded(zigzag):
    traj, ref = zigzag
    robot = traj.robot

    def run(seed):
        pert = Perturbation(Measurement(BandLimitedNoise(1e-4, 50.0, 256, seed)),
                            disturbances=(NoiseDisturbance(BandLimitedNoise(0.5, 20.0, 256, seed)),))
        plant, ctrl, fr = pert.apply(robot, make_controller("PDSC", gain_preset("linear"), traj, ref),
                                     StribeckFriction())
        return simulate(plant, ctrl, traj, fr, SolverOptions(rtol=1e-5, atol=1e-7), t_end=0.1)

    a, b, c = run(0), run(0), run(1)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.tau, b.tau)
    assert np.abs(a.theta - c.theta).max() > 1e-7


# ------------------------------------------------------------------ model error
def ee_jacobian_closed_form(q):
    """2 x 3 Jacobian of the tip position (x, y) of the Table 1 arm in its plane."""
    phi = np.cumsum(q)
    J = np.zeros((2, 3))
    for k in range(3):
        J[:, :k + 1] += LENGTHS[k] * np.array([-np.sin(phi[k]), np.cos(phi[k])])[:, None]
    return J


@pytest.mark.parametrize("radius", [0.0, 0.04])
def test_payload_changes_M_and_G_by_the_closed_form(robot, radius):
    m = 0.8
    plant = ModelError(payload_mass=m, payload_radius=radius).plant(robot)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 3)
        J = ee_jacobian_closed_form(q)
        dM = m * J.T @ J + 0.4 * m * radius ** 2 * np.ones((3, 3))
        np.testing.assert_allclose(mass_matrix(plant, q) - mass_matrix(robot, q), dM, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(gravity(plant, q) - gravity(robot, q), m * GRAVITY * J[1], rtol=1e-10,
                                   atol=1e-12)
        np.testing.assert_allclose(ee_positions(plant, [q]), ee_positions(robot, [q]), atol=1e-15)


def payload_urdf_robot(mass, radius):
    """The bundled arm with the payload as a fixed link at the ee frame, in the URDF itself."""
    xml = bundled_urdf().read_text()
    i = 0.4 * mass * radius ** 2
    extra = f"""
  <joint name="payload_joint" type="fixed"><parent link="ee"/><child link="payload"/>
    <origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="payload"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass!r}"/>
    <inertia ixx="{i!r}" ixy="0" ixz="0" iyy="{i!r}" iyz="0" izz="{i!r}"/></inertial></link>
</robot>"""
    return Robot.from_xml(xml.replace("</robot>", extra), ee_frame="ee")


def test_payload_matches_the_same_payload_written_into_the_urdf(robot, zigzag):
    plant = ModelError(payload_mass=1.2, payload_radius=0.05).plant(robot)
    urdf_plant = payload_urdf_robot(1.2, 0.05)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 3)
        np.testing.assert_allclose(mass_matrix(plant, q), mass_matrix(urdf_plant, q), rtol=1e-12, atol=1e-14)
    # The closed loop runs on the plant it is given, not on the trajectory's robot.
    traj, ref = zigzag
    runs = {}
    for label, p in (("nominal", robot), ("model_error", plant), ("urdf", urdf_plant)):
        ctrl = make_controller("PDSC", gain_preset("linear"), traj, ref)
        runs[label] = simulate(p, ctrl, traj, StribeckFriction(), t_end=0.3)
    np.testing.assert_allclose(runs["model_error"].theta, runs["urdf"].theta, rtol=0, atol=1e-9)
    assert np.abs(runs["model_error"].theta - runs["nominal"].theta).max() > 1e-5


def test_mass_and_inertia_scaling_follow_the_linearity_of_M(robot):
    rng = np.random.default_rng(4)
    q = rng.uniform(-np.pi, np.pi, 3)
    M0 = mass_matrix(robot, q)
    # Rotational part of M on the planar arm: R_ij = sum_{k >= max(i, j)} I_k.
    R = np.array([[INERTIAS[max(i, j):].sum() for j in range(3)] for i in range(3)])
    s_m, s_i = 1.7, 0.6
    scaled = ModelError(mass_scale=s_m, inertia_scale=s_i).plant(robot)
    np.testing.assert_allclose(mass_matrix(scaled, q), s_m * (M0 - R) + s_i * R, rtol=1e-12)
    np.testing.assert_allclose(gravity(scaled, q), s_m * gravity(robot, q), rtol=1e-12)
    factors = (1.3, 0.8, 2.0)
    per_link = ModelError(mass_scale=factors, inertia_scale=factors).plant(robot)
    one_at_a_time = sum(mass_matrix(ModelError(mass_scale=tuple(np.where(np.arange(3) == k, f, 1.0)),
                                               inertia_scale=tuple(np.where(np.arange(3) == k, f, 1.0))).plant(robot),
                                    q) - M0 for k, f in enumerate(factors))
    np.testing.assert_allclose(mass_matrix(per_link, q) - M0, one_at_a_time, rtol=1e-11, atol=1e-13)


def test_friction_scaling_is_eq_42_with_scaled_coefficients():
    nominal = StribeckFriction()
    plant = ModelError(friction_scale=0.5, viscous_scale=3.0).plant_friction(nominal)
    v = np.linspace(-3, 3, 61)
    dry = (3.0 + (5.0 - 3.0) * np.exp(-(np.abs(v) / 100.0) ** 2)) * np.tanh(v / 1e-3)
    np.testing.assert_allclose(plant.torque(v), 0.5 * dry + 3.0 * 1.5 * v, rtol=1e-13, atol=1e-13)
    assert ModelError(friction_scale=2.0).plant_friction(NoFriction()) == NoFriction()
    per_joint = ModelError(friction_scale=2.0).plant_friction(StribeckFriction(f_c=(1.0, 2.0, 3.0)))
    assert per_joint.f_c == (2.0, 4.0, 6.0) and per_joint.f_s == 10.0


@pytest.mark.parametrize("kwargs, message", [
    (dict(payload_mass=-0.1), "payload_mass = -0.1 must be finite and >= 0"),
    (dict(mass_scale=0.0), "mass_scale = 0.0 must be > 0"),
    (dict(friction_scale=float("nan")), "friction_scale = nan must be finite and >= 0"),
])
def test_model_error_bad_input(kwargs, message):
    with pytest.raises(PdscError, match=re.escape(message)):
        ModelError(**kwargs)


def test_model_error_per_link_length_is_checked(robot):
    with pytest.raises(PdscError, match="inertia_scale has 2 entries; the robot has 3 joints"):
        ModelError(inertia_scale=(1.0, 2.0)).plant(robot)


def test_measurement_bad_velocity_estimate():
    with pytest.raises(PdscError, match="unknown velocity estimate 'kalman'; choose one of direct, filtered"):
        Measurement(velocity="kalman")


def test_wrapper_passes_on_the_inner_laws_switching(robot):
    # The diamond's merged master segments switch PDSC's lookup piece at a junction
    # (t = 1.5 s); a wrapper that is transparent must switch it too.
    traj = JointTrajectory(robot, paper_contour("diamond"))
    ref = PositionDomainReference(traj)
    bare = make_controller("PDSC", gain_preset("linear"), traj, ref)
    wrapped = PerturbedController(make_controller("PDSC", gain_preset("linear"), traj, ref),
                                  torque_limit=TorqueLimit(1e9))
    # The Python engine, whose controller objects carry the mode (the native engine keeps
    # it in C++; tests/test_native.py compares its runs with these).
    python = SolverOptions(engine="python")
    runs = [simulate(robot, c, traj, StribeckFriction(), python, t_end=1.8) for c in (bare, wrapped)]
    assert bare.pieces != [0] * len(ref.segments)
    assert wrapped.inner.pieces == bare.pieces
    np.testing.assert_allclose(runs[1].theta, runs[0].theta, rtol=0, atol=1e-12)
