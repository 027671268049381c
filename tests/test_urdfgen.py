"""The n-link planar arm generator: the bundled arm reproduced, closed forms for n links, errors."""

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from pdsc.cli import main
from pdsc.model.dynamics import coriolis_matrix, gravity, mass_matrix
from pdsc.errors import RobotModelError
from pdsc.model.robot import load_robot, planar_arm_robot
from pdsc.model.urdf_gen import PAPER_LINKS, PlanarArmParameters, planar_arm_urdf, write_planar_arm_urdf

G0 = 9.81


def ee_placement(robot, theta):
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    return robot.data.oMf[robot.ee_frame_id].homogeneous


def random_parameters(n, rng):
    lengths = rng.uniform(0.1, 0.8, n)
    return PlanarArmParameters(masses=tuple(rng.uniform(0.2, 2.0, n)), lengths=tuple(lengths),
                               com_distances=tuple(lengths * rng.uniform(0, 1, n)),
                               inertias=tuple(rng.uniform(1e-3, 0.2, n)))


def closed_form(params, theta):
    """M, G and the tip (x, z) of a planar n-link arm from the COM Jacobians, in the (x, z) plane.

    COM i sits at sum_{k<i} l_k u(phi_k) + c_i u(phi_i), u(phi) = (cos phi, sin phi), phi_k the
    cumulative angle; M = sum_i m_i Jv_i^T Jv_i + I_i Jw_i^T Jw_i and G = sum_i m_i g dz_i/dtheta.
    """
    n = params.n
    phi = np.cumsum(theta)
    du = np.array([-np.sin(phi), np.cos(phi)])  # d u(phi_k) / d phi_k, columns k
    M, G = np.zeros((n, n)), np.zeros(n)
    for i in range(n):
        Jv = np.zeros((2, n))
        for j in range(i + 1):
            Jv[:, j] = sum(params.lengths[k] * du[:, k] for k in range(j, i)) + params.com_distances[i] * du[:, i]
        Jw = (np.arange(n) <= i).astype(float)
        M += params.masses[i] * Jv.T @ Jv + params.inertias[i] * np.outer(Jw, Jw)
        G += params.masses[i] * G0 * Jv[1]
    lengths = np.array(params.lengths)
    return M, G, np.array([lengths @ np.cos(phi), lengths @ np.sin(phi)])


@pytest.mark.parametrize("rule", ["scaled", "repeat"])
def test_generated_3_link_arm_reproduces_the_bundled_arm(rule):
    generated, bundled = planar_arm_robot(PlanarArmParameters.paper(3, rule)), load_robot()
    rng = np.random.default_rng(7)
    for _ in range(20):
        theta, theta_dot = bundled.random_angles(rng), rng.normal(0, 3, 3)
        for term in (mass_matrix, gravity):
            np.testing.assert_allclose(term(generated, theta), term(bundled, theta), rtol=0, atol=1e-12)
        np.testing.assert_allclose(coriolis_matrix(generated, theta, theta_dot),
                                   coriolis_matrix(bundled, theta, theta_dot), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ee_placement(generated, theta), ee_placement(bundled, theta), rtol=0, atol=1e-12)
    assert generated.angle_limits[0].tolist() == bundled.angle_limits[0].tolist()


@pytest.mark.parametrize("n", [2, 5, 8, 10])
@pytest.mark.parametrize("kind", ["scaled", "repeat", "random"])
def test_n_link_arm_matches_the_closed_form(n, kind):
    rng = np.random.default_rng(n)
    params = random_parameters(n, rng) if kind == "random" else PlanarArmParameters.paper(n, kind)
    robot = planar_arm_robot(params)
    assert robot.nv == robot.nq == n and robot.joint_names == [f"joint{i + 1}" for i in range(n)]
    assert list(robot.model.parents)[1:] == list(range(n))  # joint j hangs from joint j - 1: a serial chain
    for _ in range(10):
        theta = robot.random_angles(rng)
        M, G, tip = closed_form(params, theta)
        np.testing.assert_allclose(mass_matrix(robot, theta), M, rtol=0, atol=1e-12 * np.abs(M).max())
        np.testing.assert_allclose(gravity(robot, theta), G, rtol=0, atol=1e-12 * np.abs(G).max())
        placement = ee_placement(robot, theta)
        np.testing.assert_allclose(placement[:3, 3], [tip[0], 0.0, tip[1]], rtol=0, atol=1e-12)
        # The tip frame turns with the arm about -y: its x axis points along the last link.
        phi = theta.sum()
        np.testing.assert_allclose(placement[:3, 0], [np.cos(phi), 0.0, np.sin(phi)], rtol=0, atol=1e-12)


@pytest.mark.parametrize("n", [2, 4, 10])
def test_extension_rules(n):
    scaled, repeat = PlanarArmParameters.paper(n, "scaled"), PlanarArmParameters.paper(n, "repeat")
    inner, last = PAPER_LINKS[0], PAPER_LINKS[2]
    assert repeat.masses == (inner[0],) * (n - 1) + (last[0],)
    assert repeat.lengths == (inner[1],) * (n - 1) + (last[1],)
    assert sum(scaled.lengths) == pytest.approx(sum(p[1] for p in PAPER_LINKS), rel=1e-14)
    assert sum(scaled.masses) == pytest.approx(sum(p[0] for p in PAPER_LINKS), rel=1e-14)
    for p in (scaled, repeat):
        ratio = np.array(p.inertias) / (np.array(p.masses) * np.array(p.lengths) ** 2)
        com = np.array(p.com_distances) / np.array(p.lengths)
        np.testing.assert_allclose(ratio, [inner[3] / (inner[0] * inner[1] ** 2)] * (n - 1)
                                   + [last[3] / (last[0] * last[1] ** 2)], rtol=1e-14)
        np.testing.assert_allclose(com, 0.5, rtol=1e-14)


def _paper(**changes):
    base = dict(masses=(1.0, 1.0, 0.5), lengths=(0.5, 0.5, 0.3), com_distances=(0.25, 0.25, 0.15),
                inertias=(0.1, 0.1, 0.05))
    return PlanarArmParameters(**{**base, **changes})


@pytest.mark.parametrize("build, message", [
    (lambda: _paper(masses=(1.0, -1.0, 0.5)), "link 2: mass must be finite and > 0, got -1.0"),
    (lambda: _paper(lengths=(0.0, 0.5, 0.3)), "link 1: length must be finite and > 0, got 0.0"),
    (lambda: _paper(inertias=(0.1, 0.1, float("nan"))), "link 3: inertia must be finite and > 0, got nan"),
    (lambda: _paper(com_distances=(0.25, 0.25, 0.4)),
     r"link 3: the centre of mass at 0.4 m from the joint is outside the link \(length 0.3 m\)"),
    (lambda: _paper(com_distances=(-0.1, 0.25, 0.15)), "link 1: the centre of mass at -0.1 m"),
    (lambda: _paper(axial_inertias=(0.001, 0.25, 0.0005)),
     r"link 2: inertia \(Ixx, Iyy, Izz\) = \(0.25, 0.1, 0.1\) violates the triangle inequality"),
    (lambda: _paper(lengths=(0.5, 0.5)), "lengths has 2 values for 3 links"),
    (lambda: _paper(upper_limits=(1.0, -4.0, 1.0)), "joint 2: lower limit -3.14159265 is not below upper limit -4.0"),
    (lambda: _paper(visual_radius=0.0), "visual_radius must be finite and > 0, got 0.0"),
    (lambda: PlanarArmParameters((1.0,), (0.5,), (0.25,), (0.1,)), "needs 2..10 links, got 1"),
    (lambda: PlanarArmParameters.paper(11), "needs 2..10 links, got 11"),
    (lambda: PlanarArmParameters.paper(4, rule="stretch"), "unknown rule 'stretch'"),
])
def test_bad_parameters_give_clear_errors(build, message):
    with pytest.raises(RobotModelError, match=message):
        build()


@pytest.mark.parametrize("n", [2, 6])
def test_output_parses_back_with_yourdfpy(n, tmp_path):
    params = random_parameters(n, np.random.default_rng(n))
    path = write_planar_arm_urdf(params, tmp_path / "arm.urdf", name="arm")
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    assert urdf.validate(), urdf.errors
    assert urdf.robot.name == "arm" and urdf.actuated_joint_names == [f"joint{i + 1}" for i in range(n)]
    assert [urdf.link_map[f"link{i + 1}"].inertial.mass for i in range(n)] == list(params.masses)
    # yourdfpy's own forward kinematics, against the closed-form tip.
    theta = np.random.default_rng(0).uniform(-np.pi, np.pi, n)
    urdf.update_cfg(theta)
    tip = closed_form(params, theta)[2]
    np.testing.assert_allclose(urdf.get_transform("ee", "base_link")[:3, 3], [tip[0], 0.0, tip[1]], atol=1e-12)
    assert path.read_text() == planar_arm_urdf(params, name="arm")


def test_cli_writes_and_rejects(tmp_path, capsys):
    out = tmp_path / "p5.urdf"
    assert main(["urdf", "planar", "5", "--rule", "repeat", "--out", str(out)]) == 0
    assert capsys.readouterr().out == f"{out}\n"
    robot = load_robot(str(out), ee_frame="ee")
    np.testing.assert_allclose(ee_placement(robot, np.zeros(5))[:3, 3], [4 * 0.5 + 0.3, 0.0, 0.0], atol=1e-12)
    assert main(["urdf", "planar", "3"]) == 0
    assert capsys.readouterr().out.startswith("<?xml")
    assert main(["urdf", "planar", "11"]) == 2
    assert "pdsc urdf planar: error: argument N: must be an integer >= 2 and <= 10, got 11" in capsys.readouterr().err
