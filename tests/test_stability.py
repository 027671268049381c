"""The stability checker of pdsc.control.stability against closed forms, brute force and integration."""

import json

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from pdsc.control import stability as st
from pdsc.control.laws import synchronization_matrix
from pdsc.errors import GainError, PdscError
from pdsc.model.robot import load_robot


@pytest.fixture(scope="module")
def arm():
    return load_robot()


def gains(kp, kd, b, k):
    return st.TheoremGains.from_values(kp, kd, b, k, len(np.atleast_1d(kp)))


def sym2_min(X):
    """lambda_min of the symmetric part of a 2 x 2 matrix, in closed form."""
    a, d, c = X[0, 0], X[1, 1], 0.5 * (X[0, 1] + X[1, 0])
    return 0.5 * (a + d) - np.hypot(0.5 * (a - d), c)


# ------------------------------------------------------------------ T
def test_synchronization_matrix_is_the_cyclic_difference():
    np.testing.assert_array_equal(synchronization_matrix(1), [[0.0]])
    np.testing.assert_array_equal(synchronization_matrix(2), [[1, -1], [-1, 1]])
    rng = np.random.default_rng(0)
    for n in (3, 5):
        z = rng.normal(size=n)
        T = synchronization_matrix(n)
        np.testing.assert_allclose(T @ z, z - np.roll(z, -1))
        np.testing.assert_allclose(z @ T @ z, 0.5 * np.sum((z - np.roll(z, -1)) ** 2))


# ------------------------------------------------------------------ the conditions, closed forms
def diagonal_case_margins(kp, kd, k, m, qd, qdd, reading):
    """Margins for B = 0, C_ss = 0, M_ss = diag(m), K = k I: every matrix is diagonal."""
    kp, kd, m = map(np.asarray, (kp, kd, m))
    A = k + qdd * m if reading == "derived" else k - qdd * m
    bound = np.max(np.abs(A)) if reading == "derived" else np.max(A)
    de = kd - qd**2 * m if reading == "derived" else kd + (qdd - qd**2) * m
    sharp_A = k + qdd * m
    sharp_blocks = [np.array([[kp[i], -sharp_A[i] / 2], [-sharp_A[i] / 2, kd[i] - qd**2 * m[i]]])
                    for i in range(len(m))]
    return {
        "C1": min(kp.min(), kd.min()),
        "C2": A.min(),
        "C3": min(kp.min() - qd**2 * m.max(), qd**2 * m.max()),
        "C4": kp.min() - bound / 2,
        "C5": de.min() - bound / 2,
        "sharp": min(sym2_min(b) for b in sharp_blocks),
    }


BASE = dict(kp=(100.0, 120.0), kd=(80.0, 90.0), k=10.0, m=(1.0, 2.0), qd=1.0, qdd=0.0)

# Each case: changes to BASE and the conditions expected to fail, worked out by hand
# from the diagonal closed forms above.
CASES = {
    "all hold": ({}, set(), set()),
    "C1: a negative Kds": (dict(kd=(-1.0, 90.0)), {"C1", "C5", "sharp"}, {"C1", "C5", "sharp"}),
    # A = k + qdd m = (-10, -30) (derived); the printed A = k - qdd m = (30, 50) is fine.
    "C2: decelerating master": (dict(qdd=-20.0), {"C2"}, set()),
    # The mirror image: the printed A = (-10, -30) fails, the derived (30, 50) does not.
    "C2: accelerating master": (dict(qdd=20.0), set(), {"C2"}),
    "C3: master at rest": (dict(qd=0.0), {"C3"}, {"C3"}),
    # qd_m^2 max(m) = 128 > min(kp) = 100; a large Kds keeps C5.
    "C3: fast master": (dict(qd=8.0, kd=(1000.0, 1000.0)), {"C3"}, {"C3"}),
    # 1/2 ||A|| = 125 > 100; the sharp margin still holds.
    "C4: K too large": (dict(k=250.0, kd=(1000.0, 1000.0)), {"C4"}, {"C4"}),
    # kd - qd^2 m = (31, -8).
    "C5: master too fast for Kds": (dict(qd=7.0), {"C5", "sharp"}, {"C5", "sharp"}),
}


@pytest.mark.parametrize("reading", st.READINGS)
@pytest.mark.parametrize("case", list(CASES))
def test_each_condition_holds_or_fails_as_worked_out(case, reading):
    changes, fail_derived, fail_printed = CASES[case]
    p = {**BASE, **changes}
    g = gains(p["kp"], p["kd"], 0.0, p["k"])
    M = np.diag(p["m"])
    rep = st.theorem_margins(np.linspace(0, 1, 3), p["qd"], p["qdd"], M, np.zeros((2, 2)), g, reading)
    expected = diagonal_case_margins(p["kp"], p["kd"], p["k"], p["m"], p["qd"], p["qdd"], reading)
    for key, value in expected.items():
        np.testing.assert_allclose(rep[key].margin, value, rtol=1e-12, atol=1e-12, err_msg=key)
    failing = {c.key for c in rep.conditions if not c.holds}
    assert failing == (fail_derived if reading == "derived" else fail_printed)
    # the sign pattern of the closed forms is the one worked out by hand
    assert {k for k, v in expected.items() if v <= 0} == failing
    assert rep.holds_all == (not failing & set(st.CONDITIONS))


def test_scalar_slave_against_closed_forms():
    # One slave: T = [[0]], every matrix is a number; C_ss != 0 here.
    rng = np.random.default_rng(1)
    N = 50
    qd, qdd = rng.uniform(-3, 3, N), rng.uniform(-20, 20, N)
    m, c = rng.uniform(0.2, 2, N), rng.uniform(-5, 5, N)
    kp, kd, b, k = 40.0, 30.0, 3.0, 7.0
    g = gains([kp], [kd], [b], k)
    for reading in st.READINGS:
        rep = st.theorem_margins(np.arange(N), qd, qdd, m[:, None, None], c[:, None, None], g, reading)
        A = k + qd * c + (qdd if reading == "derived" else -qdd) * m
        bound = np.abs(A) if reading == "derived" else A
        de = kd - qd**2 * m if reading == "derived" else kd + (qdd - qd**2) * m
        np.testing.assert_allclose(rep["C1"].margin, min(kp, kd))
        np.testing.assert_allclose(rep["C2"].margin, A, rtol=1e-12)
        np.testing.assert_allclose(rep["C3"].margin, np.minimum(kp - qd**2 * m, qd**2 * m), rtol=1e-12)
        np.testing.assert_allclose(rep["C4"].margin, kp - bound / 2, rtol=1e-12)
        np.testing.assert_allclose(rep["C5"].margin, de - bound / 2, rtol=1e-12)


def test_positive_definiteness_is_checked_on_the_symmetric_part():
    # Kps (I + B T) = [[1.01, -0.01], [-100, 200]]: positive diagonal and positive
    # eigenvalues, but its quadratic form is indefinite.
    Kps, B = np.array([1.0, 100.0]), np.array([0.01, 1.0])
    g = gains(Kps, [1e4, 1e4], B, 1.0)
    Kp_bar = np.diag(Kps) @ (np.eye(2) + np.diag(B) @ synchronization_matrix(2))
    np.testing.assert_allclose(g.Kps_bar, Kp_bar)
    assert np.all(np.diag(Kp_bar) > 0) and np.all(np.linalg.eigvals(Kp_bar).real > 0)
    x = np.linalg.eigh(0.5 * (Kp_bar + Kp_bar.T))[1][:, 0]
    assert x @ Kp_bar @ x < 0
    rep = st.theorem_margins([0.0], 1.0, 0.0, np.eye(2), np.zeros((2, 2)), g)
    assert not rep["C1"].holds
    np.testing.assert_allclose(rep.lam_min_Kp, sym2_min(Kp_bar), rtol=1e-12)
    np.testing.assert_allclose(rep["C1"].margin, sym2_min(Kp_bar), rtol=1e-12)
    assert "symmetric parts" in rep.summary_text()
    assert st.SYMMETRIC_PART_NOTE in rep.to_dict(arrays=False)["notes"]


def test_sharp_margin_is_implied_by_derived_C4_and_C5():
    rng = np.random.default_rng(2)
    N = 400
    M = np.array([np.eye(3) + 0.3 * (lambda R: R @ R.T)(rng.normal(size=(3, 3))) for _ in range(N)])
    C = rng.normal(scale=2.0, size=(N, 3, 3))
    g = gains([30.0, 40.0, 35.0], [25.0, 30.0, 28.0], [0.3, 0.5, 0.2], 2.0)
    rep = st.theorem_margins(np.arange(N), rng.uniform(-3, 3, N), rng.uniform(-10, 10, N), M, C, g)
    both = (rep["C4"].margin > 0) & (rep["C5"].margin > 0)
    assert both.any() and (~both).any()
    assert np.all(rep["sharp"].margin[both] > 0)
    # the sharp margin is the larger of the two claims: rho_e x^2 + rho_e' y^2 <= z^T Q z
    assert np.all(rep["sharp"].margin >= np.minimum(rep["C4"].margin, rep["C5"].margin) - 1e-9)


def test_first_failure_at_the_analytic_crossing():
    # qd_m = t, qdd_m = 1, M = m I, C = 0, B = 0: C5 = kd - m t^2 - (k + m)/2.
    kp, kd, k, m = 500.0, 100.0, 10.0, 2.0
    t = np.linspace(0.0, 10.0, 10001)
    rep = st.theorem_margins(t, t, 1.0, m * np.eye(2), np.zeros((2, 2)), gains([kp, kp], [kd, kd], 0.0, k))
    t_star = np.sqrt((kd - (k + m) / 2) / m)
    assert rep.first_failure["C5"] == t[np.searchsorted(t, t_star)]
    assert rep.first_failure["C3"] == 0.0  # qd_m = 0 at t = 0
    assert rep.first_failure["C4"] is None
    assert rep["C5"].n_failing == np.count_nonzero(t >= t_star)
    np.testing.assert_allclose(rep.worst["C5"], (kd - (k + m) / 2 - m * 100.0, 10.0))


# ------------------------------------------------------------------ the robot
def planar_3r_mass_matrix(q):
    """M of the bundled 3R arm (Table 1) from the links' COM Jacobians, without Pinocchio."""
    masses, lengths, coms, inertias = (1.0, 1.0, 0.5), (0.5, 0.5, 0.3), (0.25, 0.25, 0.15), (0.1, 0.1, 0.05)
    M = np.zeros((3, 3))
    angles = np.cumsum(q)
    for i in range(3):
        Jv = np.zeros((2, 3))
        for j in range(i + 1):
            # COM of link i as a function of joint j: the lever from joint j to it
            lever = np.zeros(2)
            for k in range(j, i):
                lever += lengths[k] * np.array([np.cos(angles[k]), np.sin(angles[k])])
            lever += coms[i] * np.array([np.cos(angles[i]), np.sin(angles[i])])
            Jv[:, j] = [-lever[1], lever[0]]
        Jw = np.array([1.0 if j <= i else 0.0 for j in range(3)])
        M += masses[i] * Jv.T @ Jv + inertias[i] * np.outer(Jw, Jw)
    return M


def christoffel_coriolis(mass, q, qd, h=1e-6):
    """C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k, by central differences."""
    n = len(q)
    dM = np.array([(mass(q + h * e) - mass(q - h * e)) / (2 * h) for e in np.eye(n)])  # dM[k] = dM/dq_k
    return 0.5 * (np.einsum("kij,k->ij", dM, qd) + np.einsum("jik,k->ij", dM, qd) - np.einsum("ijk,k->ij", dM, qd))


def test_robot_samples_use_the_slave_blocks_at_the_given_state(arm):
    rng = np.random.default_rng(3)
    N = 6
    theta = rng.uniform(-2, 2, (N, 3))
    theta_dot = rng.uniform(-2, 2, (N, 3))
    qdd_m = rng.uniform(-5, 5, N)
    t = np.arange(N) * 0.1
    samples = st.TheoremSamples.from_robot(arm, t, theta, theta_dot, qdd_m)
    M_ref = np.array([planar_3r_mass_matrix(q)[1:, 1:] for q in theta])
    C_ref = np.array([christoffel_coriolis(planar_3r_mass_matrix, q, v)[1:, 1:] for q, v in zip(theta, theta_dot)])
    np.testing.assert_allclose(samples.M_ss, M_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(samples.C_ss, C_ref, rtol=1e-6, atol=1e-8)
    np.testing.assert_array_equal(samples.qd_m, theta_dot[:, 0])
    kp, kd, b = [8300.0, 6720.0], [7900.0, 7475.0], [6.7, 8.5]
    rep = st.check_stability(arm, t, theta, theta_dot, qdd_m, kp, kd, b, 100.0)
    ref = st.theorem_margins(t, theta_dot[:, 0], qdd_m, M_ref, C_ref, gains(kp, kd, b, 100.0))
    for c in rep.conditions:
        np.testing.assert_allclose(c.margin, ref[c.key].margin, rtol=1e-8, err_msg=c.key)


# ------------------------------------------------------------------ V and dV/dq_m
def test_lyapunov_is_eq28_and_nonnegative_when_C3_holds():
    rng = np.random.default_rng(4)
    N, n = 200, 2
    M = np.array([[1.0, 0.3], [0.3, 0.5]])
    g = gains([50.0, 60.0], [40.0, 45.0], [0.5, 0.7], [[3.0, 1.0], [1.0, 2.0]])
    qd = rng.uniform(-2, 2, N)
    e, de = rng.normal(size=(N, n)), rng.normal(size=(N, n))
    V = st.lyapunov(e, de, qd, np.broadcast_to(M, (N, n, n)), g)
    for k in range(N):
        Nk = qd[k] ** 2 * M
        P = np.block([[g.Kps_bar, Nk], [Nk, Nk]])
        z = np.concatenate([e[k], de[k]])
        np.testing.assert_allclose(V[k], 0.5 * z @ P @ z + 0.5 * e[k] @ (g.K + g.Kds_bar) @ e[k], rtol=1e-12)
    rep = st.theorem_margins(np.arange(N), qd, 0.0, M, np.zeros((n, n)), g)
    assert rep["C1"].holds and np.all(rep["C3"].margin[np.abs(qd) > 0] > 0)
    assert np.all(V >= 0)
    # With Kp + K + Kd below qd_m^2 M (C3 violated, small K and Kd), V < 0 on z = [e; -e].
    weak = gains([0.1, 0.1], [0.01, 0.01], 0.0, 0.01)
    e1 = np.array([[1.0, 0.5]])
    assert st.lyapunov(e1, -e1, [3.0], M[None], weak)[0] < 0


def _synthetic_error_dynamics():
    """M(s), C(s) with C + C^T = dM/dt (P3), a varying master speed and a smooth rho."""
    M0, M1 = np.array([[2.0, 0.3], [0.3, 1.0]]), np.array([[0.5, 0.2], [0.2, 0.3]])

    def qd_m(s):
        return 1.0 + 0.5 * s + 0.3 * np.sin(2 * s)

    def qdd_m(s):  # qdd_m = qd_m d(qd_m)/dq_m
        return qd_m(s) * (0.5 + 0.6 * np.cos(2 * s))

    def M(s):
        return M0 + np.sin(s) * M1

    def C(s):
        Mdot = qd_m(s) * np.cos(s) * M1
        w = 0.7 * np.cos(3 * s) * qd_m(s)
        return 0.5 * Mdot + np.array([[0.0, w], [-w, 0.0]])

    def rho(s):
        return 5.0 * np.array([np.sin(2 * s), np.cos(s)])

    return qd_m, qdd_m, M, C, rho


def test_dV_dqm_matches_finite_differences_along_eq26():
    qd_m, qdd_m, M, C, rho = _synthetic_error_dynamics()
    g = gains([20.0, 30.0], [15.0, 25.0], [0.5, 0.8], [[3.0, 0.5], [0.5, 2.0]])

    def rhs(s, z):
        e, de = z[:2], z[2:]
        D = g.Kds_bar + qdd_m(s) * M(s) + qd_m(s) * C(s)
        dde = np.linalg.solve(qd_m(s) ** 2 * M(s), rho(s) - D @ de - g.Kps_bar @ e)
        return np.concatenate([de, dde])

    sol = solve_ivp(rhs, (0.0, 2.0), [0.1, -0.2, 0.3, 0.1], method="DOP853", rtol=1e-12, atol=1e-14,
                    dense_output=True)
    s = np.linspace(0.1, 1.9, 37)
    h = 1e-4

    def V_at(x):
        z = sol.sol(x).T
        return st.lyapunov(z[:, :2], z[:, 2:], qd_m(x), np.array([M(v) for v in x]), g)

    numeric = (V_at(s + h) - V_at(s - h)) / (2 * h)
    z = sol.sol(s).T
    Ms, Cs = np.array([M(v) for v in s]), np.array([C(v) for v in s])
    rhos = np.array([rho(v) for v in s])
    closed = st.lyapunov_derivative(z[:, :2], z[:, 2:], rhos, qd_m(s), qdd_m(s), Ms, Cs, g)
    scale = np.abs(numeric).max()
    np.testing.assert_allclose(closed, numeric, atol=1e-6 * scale)
    # The printed theorem drops d(qd_m^2)/dq_m = 2 qdd_m; here that changes V' by far more
    # than the tolerance, so the comparison above tells the two apart.
    dropped = np.einsum("ki,kij,kj->k", z[:, :2], 2 * qdd_m(s)[:, None, None] * Ms, z[:, 2:]) + np.einsum(
        "ki,kij,kj->k", z[:, 2:], qdd_m(s)[:, None, None] * Ms, z[:, 2:])
    assert np.abs(dropped).max() > 1e3 * 1e-6 * scale
    # The bound (34) holds with the derived margins, whatever their sign.
    rep = st.theorem_margins(s, qd_m(s), qdd_m(s), Ms, Cs, g)
    bound = st.lyapunov_derivative_bound(np.linalg.norm(z[:, :2], axis=1), np.linalg.norm(z[:, 2:], axis=1),
                                         np.linalg.norm(rhos, axis=1), rep.rho_e, rep.rho_de)
    assert np.all(closed <= bound + 1e-12 * scale)


# ------------------------------------------------------------------ Eq. (39)
@pytest.mark.parametrize("p, q, r", [(2.0, 5.0, 1.5), (40.0, 3.0, 10.0), (1.0, 1.0, 1.0)])
def test_ultimate_bounds_against_brute_force(p, q, r):
    # The set where the bound (34) is not negative: p x^2 + q y^2 <= r (x + y), x, y >= 0.
    X = 1.1 * r * (1 / p + 1 / q)
    x, y = np.meshgrid(np.linspace(0, X, 2001), np.linspace(0, X, 2001), indexing="ij")
    inside = p * x**2 + q * y**2 <= r * (x + y)
    x_max, y_max = x[inside].max(), y[inside].max()
    sharp_e, sharp_de = st.ultimate_bounds(p, q, r, form="sharp")
    step = X / 2000
    assert x_max <= sharp_e <= x_max + step and y_max <= sharp_de <= y_max + step
    eq_e, eq_de = st.ultimate_bounds(p, q, r)
    assert eq_e >= 2 * sharp_e * (1 - 1e-12) and eq_de >= 2 * sharp_de * (1 - 1e-12)
    np.testing.assert_allclose(eq_e, 2 * np.sqrt(1 / p**2 + 1 / (p * q)) * r)


def test_ultimate_bounds_equal_margins_and_failing_margins():
    be, bde = st.ultimate_bounds(4.0, 4.0, 2.0)
    np.testing.assert_allclose([be, bde], 2 * np.sqrt(2) / 4.0 * 2.0)
    be, bde = st.ultimate_bounds(np.array([1.0, -1.0, 1.0]), np.array([1.0, 1.0, 0.0]), 1.0)
    assert np.isfinite(be[0]) and np.all(np.isinf(be[1:])) and np.all(np.isinf(bde[1:]))


# ------------------------------------------------------------------ rho and the run analysis
def slave_accelerations(robot, theta, theta_dot, qdd_m, tau_s):
    """Slave accelerations under torques tau_s with the master's acceleration prescribed (RNEA)."""
    q = robot.configuration(theta)
    M = pin.crba(robot.model, robot.data, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.rnea(robot.model, robot.data, q, theta_dot, np.zeros(robot.nv))
    s, m = robot.slaves, robot.master
    return np.linalg.solve(M[np.ix_(s, s)], tau_s - h[s] - M[s, m] * qdd_m)


def test_rho_by_definition_equals_the_error_dynamics_under_the_exact_law(arm):
    rng = np.random.default_rng(5)
    N = 12
    kp, kd, b = [200.0, 150.0], [60.0, 40.0], [0.5, 0.4]
    g = gains(kp, kd, b, 5.0)
    theta = rng.uniform(-2, 2, (N, 3))
    theta_dot = rng.uniform(-2, 2, (N, 3))
    theta_dot[:, 0] = rng.uniform(0.3, 2.0, N) * rng.choice([-1, 1], N)
    qdd_m = rng.uniform(-5, 5, N)
    q_sd = theta[:, 1:] + rng.normal(scale=0.05, size=(N, 2))
    dq_sd = rng.normal(size=(N, 2))
    ddq_sd = rng.normal(size=(N, 2))
    theta_ddot = np.empty((N, 3))
    theta_ddot[:, 0] = qdd_m
    for k in range(N):
        e = q_sd[k] - theta[k, 1:]
        de = dq_sd[k] - theta_dot[k, 1:] / theta_dot[k, 0]
        tau_s = g.Kps_bar @ e + g.Kds_bar @ de
        theta_ddot[k, 1:] = slave_accelerations(arm, theta[k], theta_dot[k], qdd_m[k], tau_s)
    t = np.arange(N, dtype=float)
    args = (arm, t, theta, theta_dot, theta_ddot, q_sd, dq_sd, ddq_sd, kp, kd, b, 5.0)
    by_model = st.analyse_run(*args, friction_s=0.0, rho_from="model")
    by_errors = st.analyse_run(*args, rho_from="errors")
    np.testing.assert_allclose(by_model.rho, by_errors.rho, rtol=1e-9, atol=1e-9 * np.abs(by_model.rho).max())


@pytest.fixture(scope="module")
def simulated_run(arm):
    """A closed loop on the 3R arm: master on a prescribed motion, slaves on the PDSC law (12)."""
    kp, kd, b, K = [80.0, 60.0], [20.0, 15.0], [0.5, 0.5], 5.0
    g = gains(kp, kd, b, K)

    def master(t):
        return 0.2 + 0.6 * t + 0.1 * np.sin(2 * t), 0.6 + 0.2 * np.cos(2 * t), -0.4 * np.sin(2 * t)

    def desired(s):  # q_sd(q_m) and its relative derivatives
        return (np.array([0.8 + 0.3 * np.sin(s), -0.5 + 0.2 * np.cos(2 * s)]),
                np.array([0.3 * np.cos(s), -0.4 * np.sin(2 * s)]),
                np.array([-0.3 * np.sin(s), -0.8 * np.cos(2 * s)]))

    def state(t, z):
        qm, qdm, qddm = master(t)
        return np.array([qm, *z[:2]]), np.array([qdm, *z[2:]]), qddm

    def rhs(t, z):
        theta, theta_dot, qddm = state(t, z)
        qsd, dqsd, _ = desired(theta[0])
        tau_s = g.Kps_bar @ (qsd - z[:2]) + g.Kds_bar @ (dqsd - z[2:] / theta_dot[0])
        return np.concatenate([z[2:], slave_accelerations(arm, theta, theta_dot, qddm, tau_s)])

    qsd0, dqsd0, _ = desired(master(0.0)[0])
    z0 = np.concatenate([qsd0 + [0.05, -0.03], dqsd0 * master(0.0)[1]])
    t = np.linspace(0.0, 1.5, 3001)
    sol = solve_ivp(rhs, (0.0, 1.5), z0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t)
    assert sol.success
    theta, theta_dot, theta_ddot = (np.empty((len(t), 3)) for _ in range(3))
    ref = [np.empty((len(t), 2)) for _ in range(3)]
    for k, (tk, zk) in enumerate(zip(t, sol.y.T)):
        theta[k], theta_dot[k], _ = state(tk, zk)
        theta_ddot[k] = [master(tk)[2], *rhs(tk, zk)[2:]]
        for r, v in zip(ref, desired(theta[k, 0])):
            r[k] = v
    run = st.analyse_run(arm, t, theta, theta_dot, theta_ddot, *ref, kp, kd, b, K, friction_s=0.0)
    return run, (arm, t, theta, theta_dot, theta_ddot, *ref, kp, kd, b, K)


def test_run_analysis_derivative_matches_V_along_a_simulated_loop(simulated_run):
    run, args = simulated_run
    # Skip the first 10 ms (the initial error decays on a millisecond scale, which 2 kHz
    # differences do not resolve) and the ends (one-sided differences).
    inner = slice(20, -5)
    scale = np.abs(run.dV_dqm[inner]).max()
    h = run.t[1] - run.t[0]
    V = run.V
    fourth_order = np.full_like(V, np.nan)
    fourth_order[2:-2] = (-V[4:] + 8 * V[3:-1] - 8 * V[1:-3] + V[:-4]) / (12 * h) / run.qd_m[2:-2]
    np.testing.assert_allclose(run.dV_dqm[inner], fourth_order[inner], atol=1e-5 * scale)
    np.testing.assert_allclose(run.dV_dqm[inner], run.dV_dqm_numeric[inner], atol=2e-4 * scale)
    assert np.all(run.dV_dqm <= run.dV_dqm_bound + 1e-9 * scale)
    errors = st.analyse_run(*args, rho_from="errors")
    np.testing.assert_allclose(errors.rho, run.rho, atol=1e-7 * np.abs(run.rho).max())
    assert run.report.bound_holds
    assert np.all(run.V > 0)


def test_run_analysis_bounds_and_exits(simulated_run):
    run, _ = simulated_run
    rho_e, rho_de = np.nanmin(run.report.rho_e), np.nanmin(run.report.rho_de)
    r = np.nanmax(run.rho_norm)
    np.testing.assert_allclose(run.bound_e_uniform, 2 * np.sqrt(1 / rho_e**2 + 1 / (rho_e * rho_de)) * r)
    np.testing.assert_allclose(run.bound_de_uniform, 2 * np.sqrt(1 / rho_de**2 + 1 / (rho_e * rho_de)) * r)
    assert run.within_bounds == {"e_s": bool(run.e_norm.max() <= run.bound_e_uniform),
                                 "de_s": bool(run.de_norm.max() <= run.bound_de_uniform)}
    frame = run.to_frame()
    np.testing.assert_array_equal(frame["V"].to_numpy(), run.V)
    d = json.loads(run.to_json())
    assert d["samples_evaluated"] == len(run.t)
    np.testing.assert_allclose(d["bound_e_uniform"], run.bound_e_uniform)
    np.testing.assert_allclose(d["samples"]["rho_norm"], run.rho_norm)
    assert "Eq. (39) uniform bound" in run.summary_text()


def test_run_analysis_excludes_a_master_at_rest(simulated_run):
    _, args = simulated_run
    arm, t, theta, theta_dot, theta_ddot = args[:5]
    theta_dot = theta_dot.copy()
    theta_dot[100:110, 0] = 0.0
    run = st.analyse_run(arm, t, theta, theta_dot, theta_ddot, *args[5:], friction_s=0.0, qd_m_min=1e-3)
    assert np.all(np.isnan(run.V[100:110])) and np.isfinite(run.V[:100]).all()
    assert np.isnan(run.report["C4"].margin[100:110]).all() and run.report["C4"].holds
    assert run.to_dict(arrays=False)["samples_evaluated"] == len(t) - 10


# ------------------------------------------------------------------ suggest_K
def test_suggest_K_scalar_optimum():
    # One slave, one sample: C2 = k + A0, C4 = kp - (k + A0)/2, C5 = kd - a^2 m - (k + A0)/2,
    # so the best k makes k + A0 = 2/3 min(kp, kd - a^2 m).
    kp, kd, m, c, a, ad = 90.0, 70.0, 1.5, 2.0, 2.0, -30.0
    A0 = a * c + ad * m
    samples = st.TheoremSamples(np.zeros(1), np.array([a]), np.array([ad]), np.array([[[m]]]), np.array([[[c]]]))
    sug = samples.suggest_K(gains([kp], [kd], [1.0], 1.0))
    c_star = min(kp, kd - a**2 * m)
    np.testing.assert_allclose(sug.k, 2 * c_star / 3 - A0, rtol=1e-6)
    np.testing.assert_allclose(sug.margin, 2 * c_star / 3, rtol=1e-6)
    assert sug.feasible and sug.reason == "" and sug.report.holds_all
    np.testing.assert_allclose(sug.K, [[sug.k]])


def test_suggest_K_reports_when_none_exists():
    # A0 = qdd_m m = -100 and +100: C2 needs k > 100, C4 needs k + 100 < 2 kp = 100.
    samples = st.TheoremSamples(np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.array([-100.0, 100.0]),
                                np.ones((2, 1, 1)), np.zeros((2, 1, 1)))
    sug = samples.suggest_K(gains([50.0], [1000.0], [1.0], 1.0))
    assert not sug.feasible and sug.margin <= 0
    assert "no K = k I" in sug.reason
    # C3 fails where the master is at rest, whatever K
    rest = st.TheoremSamples(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.zeros(2), np.ones((2, 1, 1)),
                             np.zeros((2, 1, 1)))
    sug = rest.suggest_K(gains([50.0], [50.0], [1.0], 1.0))
    assert not sug.feasible and "C3" in sug.reason and "t = 0 s" in sug.reason


def test_suggest_K_on_a_paper_contour_beats_the_grid(arm):
    from pdsc.motion.contours import paper_contour
    from pdsc.motion.trajectory import JointTrajectory

    tr = JointTrajectory(arm, paper_contour("zigzag"))
    t = np.linspace(0.0, tr.duration, 401)
    th, thd, thdd = tr.sample(t)
    kp, kd, b = [8300.0, 6720.0], [7900.0, 7475.0], [6.7, 8.5]
    sug = st.suggest_K(arm, t, th, thd, thdd[:, 0], kp, kd, b, n_grid=41)
    assert sug.margin >= sug.objective.max()
    for k in (sug.k * 0.9, sug.k * 1.1):
        rep = st.check_stability(arm, t, th, thd, thdd[:, 0], kp, kd, b, k)
        assert min(rep[c].worst for c in st.K_DEPENDENT) <= sug.margin
    # the master starts and stops at rest: C3 fails there, whatever K
    assert not sug.feasible and "C3" in sug.reason


def _reference_suggest_K(samples, g, reading, k_range=(1e-3, 1e7), n_grid=101):
    """The straightforward scan: every candidate k checked on every sample, grid then bounded search."""
    from scipy.optimize import minimize_scalar

    def objective(k):
        rep = samples.check(g.with_K(k * np.eye(g.n)), reading)
        return min(np.nanmin(rep[c].margin) for c in st.K_DEPENDENT)

    grid = np.geomspace(*k_range, n_grid)
    values = np.array([objective(k) for k in grid])
    i = int(np.argmax(values))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, n_grid - 1)]
    res = minimize_scalar(lambda k: -objective(k), bounds=(a, b), method="bounded", options={"xatol": 1e-10 * b})
    return (float(res.x), float(-res.fun)) if -res.fun > values[i] else (float(grid[i]), float(values[i]))


@pytest.mark.parametrize("urdf, contour", [(None, "zigzag"), (None, "circle"), (None, "epitrochoid"),
                                           ("ur5", "zigzag")])
@pytest.mark.parametrize("reading", st.READINGS)
def test_suggest_K_on_critical_samples_equals_the_full_scan(urdf, contour, reading):
    # The study's set-up (paper's gains on the paper's arm, the rule's on ur5, where no K works),
    # sampled at 200 Hz to keep the full scan short.
    from pdsc.experiments.case import prepare
    from pdsc.experiments.config import StudyConfig

    p = prepare(StudyConfig(urdf=urdf), contour)
    robot, s = p.robot, p.robot.slaves
    t = np.linspace(0.0, p.trajectory.duration, int(200 * p.trajectory.duration) + 1)
    th, thd, thdd = p.trajectory.sample(t)
    samples = st.TheoremSamples.from_robot(robot, t, th, thd, thdd[:, robot.master])
    g = st.TheoremGains.from_values(np.take(p.gains.Kp, s), np.take(p.gains.Kd, s), np.take(p.gains.B, s), 1.0,
                                    robot.n_slaves)
    k_ref, margin_ref = _reference_suggest_K(samples, g, reading)
    sug = samples.suggest_K(g, reading)
    # SciPy's bounded search stops within sqrt(eps) |k| + xatol / 3 of its optimum (its
    # documented tolerance), so k agrees to that; the margin must be at least the reference's:
    # the maximum sits at a kink of the objective (slope about 1), where a k off by that
    # much costs the reference about 1e-5 N m/rad.
    assert abs(sug.k - k_ref) <= np.sqrt(np.finfo(float).eps) * abs(k_ref) + 1e-10 * abs(k_ref)
    assert sug.margin >= margin_ref - 1e-9 * abs(margin_ref)
    np.testing.assert_allclose(sug.margin, margin_ref, rtol=1e-8)
    assert f"{sug.k:.4g}" == f"{k_ref:.4g}"
    # The report handed out is that of a check on every sample at the suggested K.
    full = samples.check(g.with_K(sug.k * np.eye(robot.n_slaves)), reading)
    for c in full.conditions:
        np.testing.assert_allclose(sug.report[c.key].worst, c.worst, rtol=1e-9, atol=1e-9)
        assert sug.report[c.key].holds == c.holds
    assert sug.feasible == full.holds_all


@pytest.mark.parametrize("reading", st.READINGS)
def test_k_objective_is_the_per_k_check_to_the_last_bit(arm, reading):
    """The batched objective of the K search: the numbers of theorem_margins called once per k
    (C2, C4, C5, smallest over the samples), bit for bit, with a sample of NaN data left out
    as theorem_margins leaves it out, and in chunks smaller than the grid."""
    from pdsc.motion.contours import paper_contour
    from pdsc.control.stability.conditions import k_dependent_objective
    from pdsc.motion.trajectory import JointTrajectory

    tr = JointTrajectory(arm, paper_contour("circle"))
    t = np.linspace(0.0, tr.duration, 301)
    th, thd, thdd = tr.sample(t)
    samples = st.TheoremSamples.from_robot(arm, t, th, thd, thdd[:, 0])
    qd_m = samples.qd_m.copy()
    qd_m[7] = np.nan
    g = st.TheoremGains.from_values([8300.0, 6720.0], [7900.0, 7475.0], [6.7, 8.5], 1.0, 2)
    ks = np.geomspace(1e-3, 1e7, 23)
    expected = [min(np.nanmin(st.theorem_margins(t, qd_m, samples.qdd_m, samples.M_ss, samples.C_ss,
                                                 g.with_K(k * np.eye(2)), reading)[c].margin)
                    for c in st.K_DEPENDENT) for k in ks]
    got = k_dependent_objective(t, qd_m, samples.qdd_m, samples.M_ss, samples.C_ss, g, ks, reading, chunk=1000)
    np.testing.assert_array_equal(got, expected)
    assert np.ptp(got) > 0
    nothing = k_dependent_objective(t[:2], [np.nan, np.nan], samples.qdd_m[:2], samples.M_ss[:2],
                                    samples.C_ss[:2], g, ks, reading)
    assert np.isnan(nothing).all()


# ------------------------------------------------------------------ exits of the report
def test_report_exits_carry_the_margins():
    t = np.linspace(0.0, 10.0, 101)
    g = gains([500.0, 500.0], [100.0, 100.0], 0.0, 10.0)
    rep = st.theorem_margins(t, t, 1.0, 2.0 * np.eye(2), np.zeros((2, 2)), g)
    frame = rep.to_frame()
    for c in rep.conditions:
        np.testing.assert_array_equal(frame[f"margin_{c.key}"].to_numpy(), c.margin)
    d = json.loads(rep.to_json())
    for entry in d["conditions"]:
        assert entry["holds"] == rep.holds[entry["key"]]
        assert entry["first_failure"] == rep.first_failure[entry["key"]]
    np.testing.assert_allclose(d["samples"]["margin_C5"], rep["C5"].margin)
    fig = rep.plot()
    assert len(fig.axes) == len(rep.conditions)
    text = rep.summary_text()
    assert "C5     NO" in text and "the master is at rest" in text


# ------------------------------------------------------------------ bad input
def test_bad_gains_are_named():
    with pytest.raises(GainError, match="Kps: expected 2 slave gains.*drop the master's entry"):
        st.TheoremGains.from_values([1.0, 2.0, 3.0], [1.0, 1.0], 0.0, 1.0, 2)
    with pytest.raises(GainError, match="Kds: expected a 2 x 2 matrix.*shape \\(3, 3\\)"):
        st.TheoremGains.from_values(1.0, np.eye(3), 0.0, 1.0, 2)
    with pytest.raises(GainError, match="K must be positive definite, its smallest eigenvalue is -1"):
        st.TheoremGains.from_values(1.0, 1.0, 0.0, [1.0, -1.0], 2)
    with pytest.raises(GainError, match="K must be symmetric"):
        st.TheoremGains.from_values(1.0, 1.0, 0.0, [[1.0, 0.5], [0.0, 1.0]], 2)
    with pytest.raises(GainError, match="B: gains must be finite"):
        st.TheoremGains.from_values(1.0, 1.0, [np.nan, 1.0], 1.0, 2)


def test_bad_samples_are_named(arm):
    t = np.linspace(0, 1, 5)
    th = np.zeros((5, 3))
    with pytest.raises(PdscError, match=r"theta: expected shape \(5, 3\).*got \(5, 2\)"):
        st.check_stability(arm, t, th[:, :2], th, np.zeros(5), 1.0, 1.0, 0.0, 1.0)
    thd = np.ones((5, 3))
    with pytest.raises(PdscError, match="qd_m disagrees with theta_dot\\[:, master\\] at t = 0.5 s"):
        st.check_stability(arm, t, th, thd, np.zeros(5), 1.0, 1.0, 0.0, 1.0, qd_m=[1, 1, 2, 1, 1])
    with pytest.raises(PdscError, match="unknown reading 'paper'"):
        st.check_stability(arm, t, th, thd, np.zeros(5), 1.0, 1.0, 0.0, 1.0, reading="paper")
    with pytest.raises(GainError, match="gains are for 3 slaves"):
        st.theorem_margins(t, 1.0, 0.0, np.eye(2), np.zeros((2, 2)), gains([1.0] * 3, [1.0] * 3, 0.0, 1.0))
    with pytest.raises(PdscError, match="needs the slaves' friction torques friction_s"):
        st.analyse_run(arm, t, th, thd, th, np.zeros((5, 2)), np.zeros((5, 2)), np.zeros((5, 2)), 1.0, 1.0, 0.0, 1.0)
    with pytest.raises(PdscError, match=r"dq_sd: expected shape \(5, 2\)"):
        st.analyse_run(arm, t, th, thd, th, np.zeros((5, 2)), np.zeros((5, 3)), np.zeros((5, 2)), 1.0, 1.0, 0.0, 1.0,
                       friction_s=0.0)


# ------------------------------------------------------------------ pdsc stability
def test_cli_uses_the_paper_slave_gains(arm, tmp_path, capsys):
    from pdsc.cli import main
    from pdsc.motion.contours import paper_contour
    from pdsc.motion.trajectory import JointTrajectory

    assert main(["stability", "--contour", "circle", "--K", "50", "--rate", "20", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "circle" in out and "symmetric parts" in out
    d = json.loads((tmp_path / "stability_circle.json").read_text())
    assert (tmp_path / "stability_circle.png").stat().st_size > 0
    tr = JointTrajectory(arm, paper_contour("circle"))
    t = np.arange(161) * 0.05
    th, thd, thdd = tr.sample(t)
    # Sec. 5.1.4, nonlinear contours, entries 2-3 of Kp, Kd and B
    ref = st.check_stability(arm, t, th, thd, thdd[:, 0], [7500, 7530], [7350, 8580], [13.4, 12.9], 50.0)
    np.testing.assert_allclose(d["samples"]["t"], t)
    for c in ref.conditions:
        np.testing.assert_allclose(d["samples"][f"margin_{c.key}"], c.margin, rtol=1e-10, err_msg=c.key)
    # the master starts and ends at rest, where C3 fails: --strict says so
    assert main(["stability", "--contour", "circle", "--K", "50", "--rate", "20", "--strict"]) == 1


def test_cli_rejects_a_bad_K(capsys):
    from pdsc.cli import main

    assert main(["stability", "--contour", "zigzag", "--K", "0"]) == 2
    assert "--K must be a number > 0 (K = VALUE I) or 'auto', got '0'" in capsys.readouterr().err
