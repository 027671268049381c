"""Properties P1-P3 (pdsc.model.properties and ``pdsc check``).

The checks hold on real arms, and fail where they should: a non-Christoffel C that
gives the same C qd, the "C qd only" factorisation, an unsymmetric M, a massless link.
dM/dt itself is verified against the closed form of the 3R arm.
"""

import json
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from pdsc.model import dynamics
from pdsc.cli import main
from pdsc.model.properties import DEFAULT_TOL, check_properties, mass_matrix_derivative
from pdsc.model.robot import Robot, load_robot
from test_dynamics import closed_form_mass_derivative

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ["planar_3r", "ur5", "panda", "double_pendulum", "double_pendulum_continuous"]
QUANTITIES = ["symmetry", "rnea", "min_eigenvalue", "skew", "identity"]

# A 2R arm whose second link has no inertial: M is singular, so P1 fails.
MASSLESS_URDF = """<?xml version="1.0"?>
<robot name="massless_tip">
  <link name="base"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="10"/>
  </joint>
  <link name="l1">
    <inertial><origin xyz="0.2 0 0"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="10"/>
  </joint>
  <link name="l2"/>
</robot>
"""


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in ROBOTS}


def _orthogonal_to(v, w):
    """w minus its component along v."""
    return w - (w @ v) / (v @ v) * v


def _random_vectors(theta, theta_dot, count):
    # Deterministic per state, so that the broken C is a function of (theta, theta_dot).
    seed = zlib.crc32(np.concatenate([theta, theta_dot]).tobytes())
    return np.random.default_rng(seed).normal(size=(count, len(theta)))


def coriolis_plus_nonskew(robot, theta, theta_dot):
    """C + u w^T with w orthogonal to theta_dot: same C qd (same dynamics), S + S^T != 0."""
    u, w = _random_vectors(theta, theta_dot, 2)
    return dynamics.coriolis_matrix(robot, theta, theta_dot) + np.outer(u, _orthogonal_to(theta_dot, w))


def coriolis_plus_skew(robot, theta, theta_dot):
    """C + (a b^T - b a^T) with a, b orthogonal to theta_dot: skew and S qd = 0, so P2/P3 still hold."""
    a, b = (_orthogonal_to(theta_dot, x) for x in _random_vectors(theta, theta_dot, 2))
    return dynamics.coriolis_matrix(robot, theta, theta_dot) + np.outer(a, b) - np.outer(b, a)


def coriolis_vector_only(robot, theta, theta_dot):
    """The rank-one factorisation (C qd) qd^T / |qd|^2, which only reproduces C qd."""
    h = dynamics.coriolis_matrix(robot, theta, theta_dot) @ theta_dot
    return np.outer(h, theta_dot) / (theta_dot @ theta_dot)


def coriolis_broken_in_master_row(robot, theta, theta_dot):
    """C + e_m w^T with w orthogonal to theta_dot: wrong in the master row only."""
    (w,) = _random_vectors(theta, theta_dot, 1)
    S = np.zeros((robot.nv, robot.nv))
    S[robot.master] = _orthogonal_to(theta_dot, w)
    return dynamics.coriolis_matrix(robot, theta, theta_dot) + S


def crba_upper_triangle(robot, theta):
    """Only the upper triangle of M, as Pinocchio's C++ CRBA leaves it in Data.M."""
    return np.triu(dynamics.mass_matrix(robot, theta))


# ---------------------------------------------------------------- dM/dt
@pytest.mark.parametrize("method, rtol", [("rnea", 1e-12), ("central", 1e-8)])
def test_mass_matrix_derivative_matches_closed_form(robots, method, rtol):
    arm = robots["planar_3r"]
    rng = np.random.default_rng(3)
    for _ in range(50):
        theta, theta_dot = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3)
        expected = closed_form_mass_derivative(theta, theta_dot)
        got = mass_matrix_derivative(arm, theta, theta_dot, method=method)
        scale = np.max(np.abs(dynamics.mass_matrix(arm, theta))) * np.max(np.abs(theta_dot))
        assert np.max(np.abs(got - expected)) <= rtol * scale


@pytest.mark.parametrize("name", ["ur5", "panda", "double_pendulum_continuous"])
def test_mass_matrix_derivative_methods_agree(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(4)
    for _ in range(20):
        theta, theta_dot = robot.random_angles(rng), rng.uniform(-2, 2, robot.nv)
        exact = mass_matrix_derivative(robot, theta, theta_dot, method="rnea")
        central = mass_matrix_derivative(robot, theta, theta_dot, method="central")
        scale = np.max(np.abs(dynamics.mass_matrix(robot, theta))) * np.max(np.abs(theta_dot))
        assert np.max(np.abs(exact - central)) <= 1e-8 * scale
        # dM/dt is not a trivially small matrix here, so the agreement means something.
        assert np.max(np.abs(exact)) > 1e-3 * scale


def test_mass_matrix_derivative_is_zero_at_rest(robots):
    arm = robots["planar_3r"]
    for method in ("rnea", "central"):
        assert np.all(mass_matrix_derivative(arm, [0.1, 0.2, 0.3], np.zeros(3), method=method) == 0)


def test_mass_matrix_derivative_rejects_unknown_method(robots):
    with pytest.raises(ValueError, match="'forward'"):
        mass_matrix_derivative(robots["planar_3r"], np.zeros(3), np.ones(3), method="forward")


# ---------------------------------------------------------------- P1-P3 hold
@pytest.mark.parametrize("method", ["rnea", "central"])
@pytest.mark.parametrize("name", ROBOTS)
def test_properties_hold(robots, name, method):
    report = check_properties(robots[name], n_samples=100, seed=11, dmdt_method=method)
    assert report.tol == DEFAULT_TOL[method]
    assert report.passed, report.to_text()
    assert {(r.quantity, r.block) for r in report.results} == {(q, b) for q in QUANTITIES
                                                               for b in ("full", "slave")}
    for r in report.results:
        assert r.absolute.shape == r.relative.shape == (100,)


def test_properties_hold_with_another_master(robots):
    robot = load_robot("ur5", master=3)
    report = check_properties(robot, n_samples=50)
    assert report.passed, report.to_text()
    assert report.master == 3 and report.slaves == (0, 1, 2, 4, 5)


def test_samples_respect_joint_limits(robots):
    robot = robots["panda"]
    report = check_properties(robot, n_samples=300, seed=5)
    lo, hi = robot.angle_limits
    assert np.all(report.theta >= np.maximum(lo, -np.pi)) and np.all(report.theta <= np.minimum(hi, np.pi))
    assert np.all(np.abs(report.theta_dot) <= report.speed)
    # Samples spread over the range, not stuck at a corner (e.g. zero-width URDF limits).
    span = report.theta.max(axis=0) - report.theta.min(axis=0)
    assert np.all(span > 0.8 * (np.minimum(hi, np.pi) - np.maximum(lo, -np.pi)))


def test_double_pendulum_samples_are_spread(robots):
    # Its URDF writes lower = upper = 0, read as unlimited: angles cover +-pi.
    report = check_properties(robots["double_pendulum"], n_samples=200)
    assert np.all(report.theta.max(axis=0) > 2.5) and np.all(report.theta.min(axis=0) < -2.5)


def test_same_seed_same_report(robots):
    a = check_properties(robots["planar_3r"], n_samples=20, seed=9)
    b = check_properties(robots["planar_3r"], n_samples=20, seed=9)
    assert a.to_dict() == b.to_dict()


# ---------------------------------------------------------------- broken inputs fail
@pytest.mark.parametrize("name", ["planar_3r", "ur5", "double_pendulum_continuous"])
def test_non_christoffel_coriolis_fails_p2_and_p3(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(0)
    theta, theta_dot = robot.random_angles(rng), rng.uniform(-2, 2, robot.nv)
    # It is a valid factorisation of the same dynamics ...
    np.testing.assert_allclose(coriolis_plus_nonskew(robot, theta, theta_dot) @ theta_dot,
                               dynamics.coriolis_matrix(robot, theta, theta_dot) @ theta_dot, atol=1e-12)
    # ... but not the Christoffel one.
    report = check_properties(robot, n_samples=30, coriolis=coriolis_plus_nonskew)
    assert not report.passed
    for quantity in ("skew", "identity"):
        for block in ("full", "slave"):
            assert not report.result(quantity, block).passed
            assert report.result(quantity, block).worst_relative > 1e-2
    for quantity in ("symmetry", "rnea", "min_eigenvalue"):
        assert report.result(quantity, "full").passed
    assert "FAILED: P2 (skew, full); P2 (skew, slave); P3 (identity, full); P3 (identity, slave)" in report.to_text()
    assert report.coriolis.endswith("coriolis_plus_nonskew")


def test_coriolis_vector_only_factorisation_fails(robots):
    report = check_properties(robots["panda"], n_samples=30, coriolis=coriolis_vector_only)
    assert not report.result("skew", "full").passed
    assert not report.result("identity", "full").passed


def test_skew_perturbation_of_coriolis_still_satisfies_p2_p3(robots):
    """P2 and P3 fix C only up to a skew S with S qd = 0; the check measures exactly that."""
    report = check_properties(robots["ur5"], n_samples=30, coriolis=coriolis_plus_skew)
    assert report.passed, report.to_text()


def test_blocks_are_checked_separately(robots):
    robot = load_robot("ur5", master=2)
    report = check_properties(robot, n_samples=30, coriolis=coriolis_broken_in_master_row)
    assert not report.result("skew", "full").passed
    assert not report.result("identity", "full").passed
    assert report.result("skew", "slave").passed
    assert report.result("identity", "slave").passed


def test_unsymmetric_mass_matrix_fails_p1(robots):
    report = check_properties(robots["planar_3r"], n_samples=20, mass_matrix=crba_upper_triangle)
    assert not report.result("symmetry", "full").passed
    assert not report.result("rnea", "full").passed
    assert report.result("skew", "full").passed  # the RNEA dM/dt does not use the injected M


def test_massless_link_fails_positive_definiteness():
    robot = Robot.from_xml(MASSLESS_URDF)
    report = check_properties(robot, n_samples=20)
    assert not report.result("min_eigenvalue", "full").passed
    assert not report.result("min_eigenvalue", "slave").passed
    assert report.result("skew", "full").passed


def test_bad_arguments(robots):
    with pytest.raises(ValueError, match="n_samples"):
        check_properties(robots["planar_3r"], n_samples=0)
    with pytest.raises(ValueError, match="'exact'"):
        check_properties(robots["planar_3r"], dmdt_method="exact")
    with pytest.raises(KeyError, match="'nope'"):
        check_properties(robots["planar_3r"], n_samples=2).result("nope")


# ---------------------------------------------------------------- report
def test_report_text_and_dict(robots):
    report = check_properties(robots["planar_3r"], n_samples=25, seed=2)
    text = report.to_text()
    for label in ("max|M - M^T|", "min eig M", "max|(dM/dt-2C) + (dM/dt-2C)^T|", "max|dM/dt - C - C^T|"):
        assert text.count(label) == 2  # full and slave
    assert "tolerance 1e-10" in text and "all properties hold" in text
    d = json.loads(json.dumps(report.to_dict()))
    assert d["passed"] is True and d["n_samples"] == 25 and d["seed"] == 2 and d["tol"] == 1e-10
    assert np.array(d["samples"]["theta"]).shape == (25, 3)
    eig = next(r for r in d["results"] if r["quantity"] == "min_eigenvalue" and r["block"] == "slave")
    # The reported eigenvalue is that of M_ss at the worst sample.
    i = eig["worst_sample"]
    M = dynamics.mass_matrix(robots["planar_3r"], report.theta[i])
    assert eig["worst_absolute"] == pytest.approx(np.linalg.eigvalsh(M[1:, 1:])[0], rel=1e-12)
    assert eig["worst_absolute"] == pytest.approx(min(eig["absolute"]), rel=1e-12)


# ---------------------------------------------------------------- CLI
def _pdsc(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "pdsc", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_cli_check_bundled_arm(tmp_path):
    out = tmp_path / "report.json"
    proc = _pdsc("check", "pdsc/model/urdf/planar_3r.urdf", "--samples", "40", "--seed", "3", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "Properties P1-P3 of planar_3r" in proc.stdout
    assert "all properties hold within the tolerance" in proc.stdout
    assert proc.stdout.count(" pass") == 10
    d = json.loads(out.read_text())
    assert d["passed"] is True and d["n_samples"] == 40 and d["seed"] == 3 and len(d["results"]) == 10
    assert all(r["worst_relative"] <= d["tol"] for r in d["results"] if r["quantity"] != "min_eigenvalue")
    assert d["source"] == "pdsc/model/urdf/planar_3r.urdf"
    # The same report as the library gives for the same seed.
    library = check_properties(load_robot(str(ROOT / "pdsc" / "model" / "urdf" / "planar_3r.urdf")), n_samples=40, seed=3)
    expected = json.loads(json.dumps(library.to_dict()))
    assert {k: v for k, v in d.items() if k != "source"} == {k: v for k, v in expected.items() if k != "source"}


def test_cli_check_default_and_options():
    proc = _pdsc("check", "ur5", "--samples", "20", "--master", "shoulder_lift_joint", "--dmdt", "central",
                 "--ee-frame", "tool0")
    assert proc.returncode == 0, proc.stderr
    assert "master shoulder_lift_joint (index 1)" in proc.stdout
    assert "central differences of M, step 1e-05 rad" in proc.stdout and "tolerance 1e-08" in proc.stdout


def test_cli_check_fails_with_exit_1(tmp_path):
    urdf = tmp_path / "massless.urdf"
    urdf.write_text(MASSLESS_URDF)
    proc = _pdsc("check", str(urdf), "--samples", "10")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "FAILED: P1 (min_eigenvalue, full); P1 (min_eigenvalue, slave)" in proc.stdout


def test_cli_check_bad_input_exits_2(tmp_path):
    missing = tmp_path / "nope.urdf"
    proc = _pdsc("check", str(missing))
    assert proc.returncode == 2
    assert str(missing) in proc.stderr
    assert main(["check", "--master", "7", "--samples", "2"]) == 2
    assert main(["check", "--ee-frame", "hand", "--samples", "2"]) == 2
    assert main(["check", "--samples", "0"]) == 2


def test_cli_run_in_process(tmp_path, capsys):
    urdf = tmp_path / "massless.urdf"
    urdf.write_text(MASSLESS_URDF)
    assert main(["check", str(urdf), "--samples", "5"]) == 1
    assert main(["check", "--samples", "5", "--tol", "1e-9"]) == 0
    assert "tolerance 1e-09" in capsys.readouterr().out
    capsys.readouterr()
    assert main(["check", "--samples", "5", "--json", str(tmp_path / "new" / "dir.json")]) == 0
    assert (tmp_path / "new" / "dir.json").is_file()
    (tmp_path / "file").write_text("")
    assert main(["check", "--samples", "5", "--json", str(tmp_path / "file" / "r.json")]) == 2
    assert "argument --json: folder of the file" in capsys.readouterr().err
