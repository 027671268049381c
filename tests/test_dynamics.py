"""Pinocchio's dynamics of the bundled arm against a closed-form planar 3R model, and Eq. (7).

The closed form is derived here by hand (Lagrange's equations with the centre-of-mass
Jacobians of the Table 1 arm), without Pinocchio: absolute link angles
phi_k = q_1 + ... + q_k, unit vectors u(phi) = (cos phi, sin phi) and
u'(phi) = (-sin phi, cos phi) in the paper's (x, y) plane (the world's x-z plane),

    p_ci = sum_{k < i} l_k u(phi_k) + r_i u(phi_i)          (centre of mass of link i)
    J_ci[:, j] = sum_{j <= k <= i} a_ik u'(phi_k),  a_ik = l_k (k < i), r_i (k = i)
    J_wi = [1, .., 1, 0, .., 0]                             (i + 1 ones)

    M = sum_i m_i J_ci^T J_ci + I_i J_wi^T J_wi
    C(q, qd) qd = sum_i m_i J_ci^T (dJ_ci/dt qd),  dJ_ci/dt qd = -sum_k a_ik u(phi_k) phid_k^2
    G = sum_i m_i g J_ci^T (0, 1)

(the rotational part adds nothing to C qd: J_wi is constant). The Christoffel C uses
dM/dq_l = sum_i m_i (dJ_ci/dq_l^T J_ci + J_ci^T dJ_ci/dq_l), with
dJ_ci/dq_l[:, j] = -sum_{max(j, l) <= k <= i} a_ik u(phi_k).
"""

import numpy as np
import pinocchio as pin
import pytest

from pdsc.model import dynamics
from pdsc.model.robot import load_robot

# Table 1 of the paper.
LENGTHS = np.array([0.5, 0.5, 0.3])
COM = np.array([0.25, 0.25, 0.15])
MASSES = np.array([1.0, 1.0, 0.5])
INERTIAS = np.array([0.1, 0.1, 0.05])
GRAVITY = 9.81

RTOL = 1e-10


def _u(phi):
    return np.array([np.cos(phi), np.sin(phi)])


def _du(phi):
    return np.array([-np.sin(phi), np.cos(phi)])


def _arm(i, k):
    """Lever a_ik of the absolute angle phi_k in the position of the COM of link i."""
    return COM[i] if k == i else LENGTHS[k]


def com_jacobians(q):
    """The 2 x 3 Jacobians of the three centres of mass in the plane of motion."""
    phi = np.cumsum(q)
    jacobians = []
    for i in range(3):
        J = np.zeros((2, 3))
        for k in range(i + 1):
            J[:, : k + 1] += _arm(i, k) * _du(phi[k])[:, None]
        jacobians.append(J)
    return jacobians


def com_jacobian_derivatives(q):
    """dJ_ci/dq_l for every link i and joint l: a list (over i) of (3, 2, 3) arrays."""
    phi = np.cumsum(q)
    out = []
    for i in range(3):
        dJ = np.zeros((3, 2, 3))
        for l_ in range(3):
            for k in range(l_, i + 1):
                dJ[l_, :, : k + 1] -= _arm(i, k) * _u(phi[k])[:, None]
        out.append(dJ)
    return out


def _angular_jacobian(i):
    return np.array([1.0 if j <= i else 0.0 for j in range(3)])


def closed_form_mass(q):
    M = np.zeros((3, 3))
    for i, J in enumerate(com_jacobians(q)):
        Jw = _angular_jacobian(i)
        M += MASSES[i] * J.T @ J + INERTIAS[i] * np.outer(Jw, Jw)
    return M


def closed_form_mass_partials(q):
    """dM/dq_l, as a (3, 3, 3) array indexed [l, row, column]."""
    dM = np.zeros((3, 3, 3))
    for i, (J, dJ) in enumerate(zip(com_jacobians(q), com_jacobian_derivatives(q))):
        for l_ in range(3):
            dM[l_] += MASSES[i] * (dJ[l_].T @ J + J.T @ dJ[l_])
    return dM


def closed_form_mass_derivative(q, qd):
    """dM/dt = sum_l dM/dq_l qd_l."""
    return np.tensordot(qd, closed_form_mass_partials(q), axes=1)


def closed_form_coriolis_times_velocity(q, qd):
    phi = np.cumsum(q)
    phid = np.cumsum(qd)
    h = np.zeros(3)
    for i, J in enumerate(com_jacobians(q)):
        centripetal = -sum(_arm(i, k) * _u(phi[k]) * phid[k] ** 2 for k in range(i + 1))
        h += MASSES[i] * J.T @ centripetal
    return h


def closed_form_christoffel(q, qd):
    """C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qd_i."""
    dM = closed_form_mass_partials(q)  # dM[i, k, j] = dM_kj / dq_i
    gamma = 0.5 * (dM.transpose(1, 2, 0) + dM.transpose(1, 0, 2) - dM)  # [k, j, i]
    return gamma @ qd


def closed_form_gravity(q):
    return sum(MASSES[i] * GRAVITY * J.T @ np.array([0.0, 1.0]) for i, J in enumerate(com_jacobians(q)))


def closed_form_tip(q):
    phi = np.cumsum(q)
    return np.array([np.sum(LENGTHS * np.cos(phi)), np.sum(LENGTHS * np.sin(phi))])


def assert_relative(actual, expected, rtol=RTOL, what="", scale=None):
    """max|actual - expected| <= rtol scale, scale defaulting to max|expected|."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    err = np.max(np.abs(actual - expected))
    scale = np.max(np.abs(expected)) if scale is None else scale
    assert err <= rtol * scale, f"{what}: error {err:.3e} > {rtol:g} x {scale:.3e}"


@pytest.fixture(scope="module")
def arm():
    return load_robot()


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(1234)
    n = 200
    return rng.uniform(-np.pi, np.pi, (n, 3)), rng.uniform(-3.0, 3.0, (n, 3)), rng.uniform(-10.0, 10.0, (n, 3))


# ---------------------------------------------------------------- the closed form itself
def test_closed_form_christoffel_matches_its_own_coriolis_vector(states):
    """The two closed forms (Christoffel C, and C qd from the COM accelerations) agree."""
    for q, qd, _ in zip(*states):
        assert_relative(closed_form_christoffel(q, qd) @ qd, closed_form_coriolis_times_velocity(q, qd),
                        what="closed-form C qd")


def test_closed_form_mass_derivative_matches_finite_differences(states):
    for q, qd, _ in list(zip(*states))[:20]:
        h = 1e-6
        fd = (closed_form_mass(q + h * qd) - closed_form_mass(q - h * qd)) / (2 * h)
        assert_relative(closed_form_mass_derivative(q, qd), fd, rtol=1e-8, what="closed-form dM/dt")


# ---------------------------------------------------------------- Pinocchio vs closed form
def test_mass_matrix_matches_closed_form(arm, states):
    for q, _, _ in zip(*states):
        assert_relative(dynamics.mass_matrix(arm, q), closed_form_mass(q), what=f"M at q={q}")


def test_coriolis_times_velocity_matches_closed_form(arm, states):
    for q, qd, _ in zip(*states):
        assert_relative(dynamics.coriolis_matrix(arm, q, qd) @ qd, closed_form_coriolis_times_velocity(q, qd),
                        what=f"C qd at q={q}, qd={qd}")


def test_coriolis_matrix_is_the_christoffel_form(arm, states):
    for q, qd, _ in zip(*states):
        assert_relative(dynamics.coriolis_matrix(arm, q, qd), closed_form_christoffel(q, qd),
                        what=f"C at q={q}, qd={qd}")


def test_gravity_matches_closed_form(arm, states):
    for q, _, _ in zip(*states):
        assert_relative(dynamics.gravity(arm, q), closed_form_gravity(q), what=f"G at q={q}")


def test_inverse_dynamics_matches_closed_form(arm, states):
    for q, qd, qdd in zip(*states):
        expected = closed_form_mass(q) @ qdd + closed_form_coriolis_times_velocity(q, qd) + closed_form_gravity(q)
        assert_relative(dynamics.inverse_dynamics(arm, q, qd, qdd), expected, what=f"RNEA at q={q}")


def test_gravity_at_the_horizontal_stretch_is_the_static_moment(arm):
    # q = 0: the arm lies along +x, so each joint carries the moment of the links beyond it.
    expected = [GRAVITY * (MASSES[0] * 0.25 + MASSES[1] * 0.75 + MASSES[2] * 1.15),
                GRAVITY * (MASSES[1] * 0.25 + MASSES[2] * 0.65),
                GRAVITY * MASSES[2] * 0.15]
    assert_relative(dynamics.gravity(arm, np.zeros(3)), expected, what="G(0)")


def test_end_effector_position_matches_closed_form(arm, states):
    for q, _, _ in zip(*states):
        pin.framesForwardKinematics(arm.model, arm.data, arm.configuration(q))
        x, y, z = arm.data.oMf[arm.ee_frame_id].translation
        assert abs(y) <= 1e-12
        assert_relative([x, z], closed_form_tip(q), what=f"tip at q={q}")


def test_dynamics_terms_partition(arm, states):
    q, qd, _ = (s[0] for s in states)
    for master in range(3):
        robot = load_robot(master=master)
        terms = dynamics.dynamics_terms(robot, q, qd)
        s = [j for j in range(3) if j != master]
        M, C, G = closed_form_mass(q), closed_form_christoffel(q, qd), closed_form_gravity(q)
        # Blocks are compared at the size of the whole matrix (c_mm of this arm is 0).
        for block, expected, full in [(terms.M.mm, M[master, master], M), (terms.M.ms, M[master, s], M),
                                      (terms.M.sm, M[s, master], M), (terms.M.ss, M[np.ix_(s, s)], M),
                                      (terms.C.mm, C[master, master], C), (terms.C.ms, C[master, s], C),
                                      (terms.C.sm, C[s, master], C), (terms.C.ss, C[np.ix_(s, s)], C),
                                      (terms.G.m, G[master], G), (terms.G.s, G[s], G)]:
            assert_relative(block, expected, what=f"master {master}", scale=np.max(np.abs(full)))


# ---------------------------------------------------------------- relative derivatives, Eqs. (1)-(4)
def _master_speeds(rng, n):
    # Away from qd_m = 0, where Eq. (7) is singular; both directions.
    return rng.choice([-1.0, 1.0], n) * rng.uniform(0.2, 3.0, n)


def test_relative_derivatives_round_trip():
    rng = np.random.default_rng(7)
    for qd_m, qdd_m in zip(_master_speeds(rng, 50), rng.uniform(-5, 5, 50)):
        qd_s, qdd_s = rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2)
        dq_s, ddq_s = dynamics.to_relative(qd_m, qdd_m, qd_s, qdd_s)
        # Eq. (1) and the chain rule: q_s' is the slope of q_s against q_m.
        np.testing.assert_allclose(dq_s * qd_m, qd_s, rtol=1e-14)
        back = dynamics.to_time(qd_m, qdd_m, dq_s, ddq_s)
        np.testing.assert_allclose(back[0], qd_s, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(back[1], qdd_s, rtol=1e-12, atol=1e-12)
        again = dynamics.to_relative(qd_m, qdd_m, *dynamics.to_time(qd_m, qdd_m, dq_s, ddq_s))
        np.testing.assert_allclose(again[0], dq_s, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(again[1], ddq_s, rtol=1e-12, atol=1e-12)


def test_relative_derivatives_along_a_known_path():
    """q_s(q_m) = sin(q_m) driven by q_m(t) = t^2 + t: q_s' = cos q_m, q_s'' = -sin q_m."""
    for t in np.linspace(0.1, 2.0, 7):
        q_m, qd_m, qdd_m = t**2 + t, 2 * t + 1, 2.0
        qd_s = np.cos(q_m) * qd_m
        qdd_s = -np.sin(q_m) * qd_m**2 + np.cos(q_m) * qdd_m
        dq_s, ddq_s = dynamics.to_relative(qd_m, qdd_m, np.array([qd_s]), np.array([qdd_s]))
        np.testing.assert_allclose(dq_s, [np.cos(q_m)], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(ddq_s, [-np.sin(q_m)], rtol=1e-12, atol=1e-14)


def test_relative_derivatives_refuse_a_master_at_rest():
    with pytest.raises(ZeroDivisionError, match="qd_m = 0"):
        dynamics.to_relative(0.0, 1.0, np.ones(2), np.ones(2))


# ---------------------------------------------------------------- Eq. (7)
@pytest.mark.parametrize("name, master", [("planar_3r", 0), ("planar_3r", 1), ("planar_3r", 2), ("ur5", 0),
                                          ("ur5", 2), ("double_pendulum_continuous", 1)])
def test_position_domain_model_equals_slave_rows_of_rnea(name, master):
    robot = load_robot(name, master=master)
    rng = np.random.default_rng(42)
    n = 50
    for qd_m in _master_speeds(rng, n):
        theta = robot.random_angles(rng)
        theta_dot = rng.uniform(-3, 3, robot.nv)
        theta_dot[robot.master] = qd_m
        theta_ddot = rng.uniform(-10, 10, robot.nv)
        s = robot.slaves
        m = robot.master
        dq_s, ddq_s = dynamics.to_relative(qd_m, theta_ddot[m], theta_dot[s], theta_ddot[s])
        friction = rng.uniform(-2, 2, robot.n_slaves)
        pdm = dynamics.position_domain_model(robot, theta[m], qd_m, theta_ddot[m], theta[s], dq_s, ddq_s,
                                             friction_s=friction)
        tau = pin.rnea(robot.model, robot.data, robot.configuration(theta), theta_dot, theta_ddot)
        assert_relative(pdm.tau_s, tau[s] + friction, what=f"{name}, master {master}: tau_s of Eq. (7)")
        # The coefficients of Eq. (7), rebuilt from the full M and C at the same state.
        terms = dynamics.dynamics_terms(robot, theta, theta_dot)
        Mf, Cf, Gf = terms.M.full, terms.C.full, terms.G.full
        assert_relative(pdm.inertia, qd_m**2 * Mf[np.ix_(s, s)], what="qd_m^2 M_ss")
        assert_relative(pdm.damping, theta_ddot[m] * Mf[np.ix_(s, s)] + qd_m * Cf[np.ix_(s, s)],
                        what="qdd_m M_ss + qd_m C_ss")
        assert_relative(pdm.coupling, theta_ddot[m] * Mf[s, m] + qd_m * Cf[s, m] + Gf[s] + friction,
                        what="qdd_m M_sm + qd_m C_sm + G_s + F_s")


@pytest.mark.parametrize("arm", [None, "ur5", "panda", "planar_10r"])
def test_stacked_terms_are_pinocchios_per_state_calls(arm):
    """The compiled stacks (src/pdsc/model/dynamics.cpp) equal Pinocchio's Python calls bit for bit."""
    from pdsc.model.dynamics import stacked_accelerations, stacked_terms
    assert dynamics._JointSpaceDynamics is not None, "pdsc._native without JointSpaceDynamics: run scripts/install"
    robot = load_robot(arm, None, 0)
    rng = np.random.default_rng(3)
    theta = rng.uniform(-3.0, 3.0, (200, robot.nv))
    theta_dot = rng.normal(size=(200, robot.nv))
    tau = 20.0 * rng.normal(size=(200, robot.nv))
    M, C, G = stacked_terms(robot, theta, theta_dot, gravity_too=True)
    q = [robot.configuration(th) for th in theta]
    assert np.array_equal(M, [pin.crba(robot.model, robot.data, x).copy() for x in q])
    assert np.array_equal(C, [pin.computeCoriolisMatrix(robot.model, robot.data, x, v).copy()
                              for x, v in zip(q, theta_dot)])
    assert np.array_equal(G, [pin.computeGeneralizedGravity(robot.model, robot.data, x).copy() for x in q])
    assert np.array_equal(stacked_accelerations(robot, theta, theta_dot, tau),
                          [pin.aba(robot.model, robot.data, x, v, u).copy() for x, v, u in zip(q, theta_dot, tau)])
    assert not np.array_equal(M[0], M[1])  # the states differ: the comparison can fail
