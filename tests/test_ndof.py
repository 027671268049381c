"""Any serial arm: contour scaling and placement, the gain rule, the study on n-DOF arms, bad input."""

import csv
import functools
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pdsc.cli import main
from pdsc.motion.contours import Contour, paper_contour
from pdsc.control.laws import GAIN_PRESETS, gain_preset, make_controller
from pdsc.model.dynamics import gravity, mass_matrix
from pdsc.errors import ContourError, GainError, PlacementError, RobotModelError
from pdsc.model.friction import StribeckFriction
from pdsc.model.kinematics import Placement, Task
from pdsc.motion.placement.scaling import ScaledSegment, contour_centre, scale_contour
from pdsc.motion.placement.search import PlacementSearch, place_contour
from pdsc.motion.placement.workspace import effective_limits
from pdsc.model.robot import Robot, example_robot_data_urdf, load_robot, planar_arm_robot
from pdsc.experiments.case import prepare
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.outputs import write_outputs
from pdsc.experiments.study import run_study
from pdsc.motion.trajectory import IKOptions, JointTrajectory
from pdsc.control.gain_rule import GainRule, KS_RATIO, SYNC_GAIN, derive_gains, is_paper_arm, override_gains
from pdsc.model.urdf_gen import PlanarArmParameters, write_planar_arm_urdf
from test_urdfgen import closed_form   # the planar arm written from COM Jacobians

CONTROLLERS = ("TDC-PD", "PSC", "PDC-PD", "PDSC")
# 201 IK nodes a segment keep the 6- and 7-joint trajectories at about a second to build.
IK = IKOptions(nodes_per_segment=201)
T_END = 1.5  # past the zigzag's first corner, where the master reverses
ZIGZAG = [(0.50, 0.10), (0.60, 0.40), (0.70, 0.10), (0.80, 0.40), (0.90, 0.10)]


@functools.lru_cache(maxsize=None)
def prepared_case(urdf, contour="zigzag"):
    config = StudyConfig(urdf=urdf, contours=(contour,), ik=IK, t_end=T_END)
    return config, prepare(config, contour)


def cyclic(n):
    """The cyclic T of Eq. (9), written out element by element."""
    T = np.zeros((n, n))
    if n == 1:
        return T
    for i in range(n):
        T[i, i] = 1.0
        T[i, (i + 1) % n] = -1.0
    return T


def ee_world(robot, theta):
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    return robot.data.oMf[robot.ee_frame_id].translation.copy()


def point_to_polyline(points, vertices):
    """Distance from points (N, 2) to a polyline, by projection onto each segment."""
    best = np.full(len(points), np.inf)
    for a, b in zip(vertices[:-1], vertices[1:]):
        a, b = np.asarray(a), np.asarray(b)
        u = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        best = np.minimum(best, np.linalg.norm(a + u[:, None] * (b - a) - points, axis=1))
    return best


# ------------------------------------------------------------------ scaling a contour
@pytest.mark.parametrize("name", ["zigzag", "diamond", "circle", "epitrochoid"])
@pytest.mark.parametrize("power", [0.0, 1.0])
def test_scaled_contour_is_the_original_shrunk_about_its_centre(name, power):
    original, s = paper_contour(name), 0.37
    scaled = scale_contour(original, s, duration_power=power)
    c = contour_centre(original)
    assert scaled.name == original.name and scaled.kind == original.kind
    assert type(scaled.segments[0]) is type(original.segments[0])
    np.testing.assert_allclose(contour_centre(scaled), c, atol=1e-12)
    np.testing.assert_allclose(scaled.boundaries, original.boundaries * s**power, rtol=1e-14)
    # At the same fraction of each segment, positions shrink about c, velocities by s / s^power, phi stays.
    t0 = np.linspace(0, original.duration, 301)
    a, b = original.pose(t0), scaled.pose(t0 * s**power)
    np.testing.assert_allclose(b.p[:, :2], c + s * (a.p[:, :2] - c), atol=1e-12)
    np.testing.assert_allclose(b.p[:, 2], a.p[:, 2], atol=0)
    np.testing.assert_allclose(b.dp[:, :2], a.dp[:, :2] * s / s**power, atol=1e-11)
    np.testing.assert_allclose(b.ddp[:, :2], a.ddp[:, :2] * s / s ** (2 * power), atol=1e-9)
    # The scaled geometry is where the contour error is measured.
    np.testing.assert_allclose(scaled.distance(c + s * (a.p[:, :2] - c)), 0, atol=1e-9)


def test_scaling_a_user_contour_keeps_its_derivatives():
    def lemniscate(u):
        w = 2 * np.pi * u
        return np.stack([0.6 + 0.2 * np.sin(w), 0.3 + 0.1 * np.sin(2 * w), np.full_like(u, 0.4)], 1)

    original = Contour.parametric(lemniscate, 3.0, "lemniscate")
    scaled = scale_contour(original, 2.5, centre=(0.0, 0.0))
    assert isinstance(scaled.segments[0], ScaledSegment)
    # Independently: the transformed function differentiated by the contour's own finite differences.
    direct = Contour.parametric(lambda u: lemniscate(u) * [2.5, 2.5, 1.0], 3.0)
    t = np.linspace(0, 3, 97)
    for attr in ("p", "dp", "ddp"):
        np.testing.assert_allclose(getattr(scaled.pose(t), attr), getattr(direct.pose(t), attr), atol=1e-6)


def test_scale_of_one_is_the_same_contour_and_bad_scales_are_refused():
    z = paper_contour("zigzag")
    assert scale_contour(z, 1.0) == z
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ContourError, match=r"contour 'zigzag': scale must be finite and > 0"):
            scale_contour(z, bad)


# ------------------------------------------------------------------ placement
@pytest.mark.parametrize("name", ["zigzag", "diamond", "circle", "epitrochoid"])
def test_automatic_placement_on_the_papers_arm_is_the_papers(name):
    robot, contour = load_robot(), paper_contour(name)
    placed = place_contour(robot, contour)
    assert placed.scale == 1.0 and placed.contour == contour and placed.task == Task()
    reference = JointTrajectory(robot, contour)
    for (u, th, d1, d2), (u0, th0, d10, d20) in zip(placed.trajectory.nodes, reference.nodes):
        np.testing.assert_array_equal(th, th0)
        np.testing.assert_array_equal(d2, d20)


def check_placed_trajectory(robot, placed, search=PlacementSearch()):
    """What a placement promises, checked on the trajectory sampled at 1 kHz, independently of the search."""
    traj, contour, task = placed.trajectory, placed.contour, placed.task
    t = np.arange(0, contour.duration, 1e-3)
    theta, theta_dot, _ = traj.sample(t)
    desired = contour.pose(t).p
    for k, th in enumerate(theta[::25]):
        pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(th))
        oMf = robot.data.oMf[robot.ee_frame_id]
        plane = task.placement
        # The end effector is on the contour, in the plane; the orientation as the task holds it.
        np.testing.assert_allclose(plane.to_plane(oMf.translation)[0], desired[25 * k, :2], atol=1e-6)
        if task.kind in ("position", "pose"):
            assert abs(plane.out_of_plane(oMf.translation)[0]) < 1e-6
        if task.kind == "pose":
            np.testing.assert_allclose(oMf.rotation, plane.orientation(desired[25 * k, 2]), atol=1e-6)
        if task.kind == "planar":
            assert np.isclose(np.cos(task.planar_angle(oMf.rotation) - desired[25 * k, 2]), 1, atol=1e-10)
        sv = np.linalg.svd(task.jacobian(robot, th), compute_uv=False)[-1]
        assert sv > search.min_singular_value
    lo, hi = effective_limits(robot)
    assert np.all(theta >= lo + search.limit_margin - 1e-6) and np.all(theta <= hi - search.limit_margin + 1e-6)
    # No slave races the master: |dq_s/dq_m| = |qd_s / qd_m| bounded (away from the resting ends).
    moving = np.abs(theta_dot[:, robot.master]) > 1e-3
    rel = np.abs(theta_dot[moving][:, robot.slaves] / theta_dot[moving][:, [robot.master]])
    assert rel.max() <= search.max_relative_rate * (1 + 1e-3)
    # The master moves one way inside every contour segment (away from its resting ends).
    for a, b in zip(contour.boundaries[:-1], contour.boundaries[1:]):
        inner = (t > a + 0.02 * (b - a)) & (t < b - 0.02 * (b - a))
        signs = np.sign(theta_dot[inner, robot.master])
        assert np.all(signs == signs[0]), (a, b)


@pytest.mark.parametrize("urdf, contour, kind", [
    ("ur5", "zigzag", "pose"), ("ur5", "circle", "pose"), ("panda", "zigzag", "pose"),
    ("planar_2r", "zigzag", "planar_position"), ("planar_5r", "circle", "planar"), ("kinova", "diamond", "pose"),
    ("so100", "zigzag", "pose"), ("planar_3r", "epitrochoid", "planar"),
])
def test_automatic_placement_keeps_its_promises(urdf, contour, kind):
    config, case = prepared_case(urdf, contour)
    assert case.placement.mode == "auto" and case.placement.task.kind == kind
    check_placed_trajectory(case.robot, case.placement)


def test_the_placement_scale_is_the_largest_on_the_search_grid():
    robot, contour = load_robot("twodofs"), paper_contour("zigzag")
    search = PlacementSearch()
    placed = place_contour(robot, contour, search=search, ik=IK)
    assert placed.scale < 1
    check_placed_trajectory(robot, placed, search)
    grid = search.scales()
    above = min(s for s in grid if s > placed.scale * (1 + 1e-9))
    # Every candidate was tried at every grid scale above the winner's, and failed.
    with pytest.raises(ContourError, match=r"no placement of contour 'zigzag' on twodofs"):
        place_contour(robot, contour, search=replace(search, scale=above), ik=IK)


def test_a_given_placement_is_used_as_it_is():
    robot = load_robot("planar_2r")
    plane = Placement(origin=(0.1, 0.0, 0.05))
    config = StudyConfig(urdf="planar_2r", placement="given", task=Task("planar_position", plane), ik=IK)
    case = prepare(config, "zigzag")
    assert case.placement.mode == "given" and case.placement.task == Task("planar_position", plane)
    assert case.contour == paper_contour("zigzag")
    check_placed_trajectory(robot, case.placement, replace(PlacementSearch(), min_singular_value=0.0))


def test_a_slave_racing_the_master_is_refused():
    robot, contour = load_robot(), paper_contour("epitrochoid")
    traj = JointTrajectory(robot, contour)
    theta_dot = traj.sample(np.linspace(0.01, 3.99, 4000))[1]
    worst = np.abs(theta_dot[:, 1:] / theta_dot[:, [0]]).max()
    assert 10 < worst < 25  # the default limit lets the paper's own contour pass
    with pytest.raises(ContourError, match=r"contour 'epitrochoid' at the given placement on planar_3r: \|dq_s/dq_m\| "
                                           r"of 'joint\d' reaches ([\d.]+) in segment 1 \(limit 10\)") as exc:
        StudyConfig(placement="given", placement_search=PlacementSearch(max_relative_rate=10)).place(robot, contour)
    reported = float(str(exc.value).split("reaches ")[1].split()[0])
    assert reported == pytest.approx(worst, rel=0.01)


def test_contours_that_cannot_be_placed_get_a_clear_error():
    twodofs = load_robot("twodofs")
    # The 0.21 m arm takes the zigzag at 0.41 of its size, not half.
    with pytest.raises(PlacementError, match=r"no placement of contour 'zigzag' on twodofs \(planar_position task, "
                                             r"master 'J1'\): (\d+) candidates failed, scales 0\.512\.\.1\n") as exc:
        place_contour(twodofs, paper_contour("zigzag"), search=PlacementSearch(min_scale=0.5), ik=IK)
    err, text = exc.value, str(exc.value)
    lines = text.splitlines()
    assert len(lines) <= 15 and max(map(len, lines)) < 250
    # Every candidate is counted once, under the check that stopped it; the report leads with the most frequent.
    counts = [f["count"] for f in err.failures]
    assert sum(counts) == err.candidates == int(lines[0].split("): ")[1].split()[0])
    assert counts == sorted(counts, reverse=True)
    reasons = {f["reason"] for f in err.failures}
    assert "beyond the reach" in reasons and len(reasons) > 1
    assert f"  {err.failures[0]['reason']} ({counts[0]}): {err.failures[0]['example']}" in lines
    assert lines[-1].startswith("try ") and "another master joint (master=...)" in lines[-1]
    # The closest candidates got furthest along the path; each names its scale, height, centre and IK start.
    assert err.closest and all(0 < c["progress"] <= 1 for c in err.closest)
    assert all(re.match(r"scale [\d.]+, plane height [+-][\d.]+ m, centre .*, IK start guess \d+$", c["option"])
               for c in err.closest)
    with pytest.raises(ContourError, match=r"beyond the reach \(\d+\): a point [\d.]+ m from the base, "
                                           r"reach 0\.211 m"):
        place_contour(twodofs, paper_contour("zigzag"), search=PlacementSearch(scale=3.0), ik=IK)
    with pytest.raises(ContourError, match=r"the 'pose' task prescribes 6 coordinates; planar_2r has 2 joints"):
        place_contour(load_robot("planar_2r"), paper_contour("zigzag"), kind="pose")
    with pytest.raises(ContourError, match=r"planar_3r moves only in its plane, where the 'position' task"):
        place_contour(load_robot(), paper_contour("zigzag"), kind="position")
    # A given placement outside the workspace names the pose that fails.
    config = StudyConfig(urdf="planar_2r", placement="given", task=Task("planar_position", Placement((2.0, 0, 0))),
                         ik=IK)
    with pytest.raises(ContourError, match=r"pose unreachable for planar_2r: t = 0\.0000 s"):
        prepare(config, "zigzag")


def test_full_turn_limits_count_as_unlimited():
    lo, hi = effective_limits(load_robot("panda"))
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))  # panda's ranges are all below 2 pi
    lo, hi = effective_limits(load_robot("twodofs"))  # +-3.14
    assert np.all(np.isinf(lo)) and np.all(np.isinf(hi))
    lo, hi = effective_limits(load_robot("twodofs"), full_turn_unlimited=False)
    np.testing.assert_allclose(hi, [3.14, 3.14])


# ------------------------------------------------------------------ the gain rule
@pytest.mark.parametrize("n, contour", [(3, "zigzag"), (5, "circle")])
def test_the_rule_is_its_formula_on_closed_form_dynamics(n, contour):
    params = PlanarArmParameters.paper(n)
    robot = planar_arm_robot(params)
    traj = JointTrajectory(robot, paper_contour(contour), options=IK)
    rule, friction = GainRule(), StribeckFriction()
    d = derive_gains(robot, traj, paper_contour(contour).kind, rule, friction)
    t = np.linspace(0, traj.duration, rule.n_samples)
    theta, theta_dot, _ = traj.sample(t)
    MG = [closed_form(params, th)[:2] for th in theta]
    m = np.max([np.diag(M) for M, _ in MG], axis=0)
    # With f_t = 100 rad/s friction grows with |v| at these speeds, so its largest value over the
    # desired speeds and the creeping ones up to 1 rad/s is at the larger of the two.
    v_top = np.maximum(np.abs(theta_dot).max(axis=0), 1.0)
    dist = np.max([np.abs(G) for _, G in MG], axis=0) + friction.torque(v_top)
    m_eff = np.maximum(m, dist / (rule.max_static_error * rule.omega_n**2))
    kind = paper_contour(contour).kind
    np.testing.assert_allclose(d.gains.Kp, m_eff * 160.0**2, rtol=1e-10)
    np.testing.assert_allclose(d.gains.Kd, 2 * 80.0 * 160.0 * m_eff, rtol=1e-10)
    np.testing.assert_allclose(d.gains.Ks, KS_RATIO[kind] * m_eff * 160.0**2, rtol=1e-10)
    np.testing.assert_allclose(d.gains.B, np.mean(GAIN_PRESETS[kind].B))
    np.testing.assert_allclose(d.inertia, m, rtol=1e-10)
    assert SYNC_GAIN[kind] == pytest.approx(np.mean(GAIN_PRESETS[kind].B))
    # Without the floor, the rule is inertia only.
    bare = derive_gains(robot, traj, kind, replace(rule, max_static_error=None), friction)
    np.testing.assert_allclose(bare.gains.Kp, m * 160.0**2, rtol=1e-10)


@pytest.mark.parametrize("name", ["zigzag", "diamond", "circle", "epitrochoid"])
def test_the_rule_defaults_fit_the_papers_gains_on_the_papers_arm(name):
    config, case = prepared_case(None, name)
    robot, traj, kind = case.robot, case.trajectory, case.contour.kind
    theta = traj.sample(np.linspace(0, traj.duration, 400))[0]
    m = np.max([np.diag(mass_matrix(robot, th)) for th in theta], axis=0)
    paper = GAIN_PRESETS[kind]

    def gm(x):
        return np.exp(np.log(x).mean())

    # The documented fit: omega_n^2 = gm(Kp / m), 2 zeta omega_n = gm(Kd / m).
    omega = np.sqrt(gm(np.asarray(paper.Kp) / m))
    zeta = gm(np.asarray(paper.Kd) / m) / (2 * omega)
    assert abs(omega / GainRule.omega_n - 1) < 0.06 and abs(zeta / GainRule.zeta - 1) < 0.12
    # And the rule's gains are the paper's order on every joint: 0.9 to 5.6 times, as documented.
    rule = derive_gains(robot, traj, kind).gains
    for name_ in ("Kp", "Kd", "Ks"):
        ratio = np.asarray(getattr(rule, name_)) / np.asarray(getattr(paper, name_))
        assert np.all((ratio > 0.85) & (ratio < 5.7)), (name_, ratio)


def test_gain_overrides_and_their_errors():
    robot = load_robot("ur5")
    g = gain_preset("linear")
    g6 = override_gains(replace(g, Kp=(1,) * 6, Kd=(1,) * 6, Ks=(0,) * 6, B=(0,) * 6), robot,
                        Kp=5000, Kd=[1, 2, 3, 4, 5, 6], B={"wrist_2_joint": 9.0, 0: 2.0})
    assert g6.Kp == (5000.0,) * 6 and g6.Kd == (1, 2, 3, 4, 5, 6) and g6.B == (2, 0, 0, 0, 9, 0)
    with pytest.raises(GainError, match=r"gain Kd: 2 values given for 3 joints \(give 1 or 3\)"):
        override_gains(g, Kd=[1, 2])
    with pytest.raises(GainError, match=r"gain B: unknown joint 'elbow'"):
        override_gains(g, robot, B={"elbow": 1})
    with pytest.raises(GainError, match=r"unknown gain 'Kx'"):
        override_gains(g, Kx=1)
    with pytest.raises(GainError, match=r"gain Kp\[1\] = -1.0 must be > 0"):
        override_gains(g, Kp=-1)
    with pytest.raises(GainError, match=r"gain rule: omega_n must be finite and > 0, got 0"):
        GainRule(omega_n=0)


def test_the_papers_arm_is_recognised_by_its_dynamics():
    assert is_paper_arm(load_robot())
    assert is_paper_arm(planar_arm_robot(PlanarArmParameters.paper(3)))
    assert not is_paper_arm(load_robot("planar_4r")) and not is_paper_arm(load_robot("ur5"))
    heavier = replace(PlanarArmParameters.paper(3), masses=(1.0, 1.0, 0.51))
    assert not is_paper_arm(planar_arm_robot(heavier))
    assert not is_paper_arm(load_robot(master=1))


def test_study_gains_paper_on_the_papers_arm_rule_elsewhere_and_user_gains():
    assert prepared_case(None)[1].gain_info["source"] == "paper"
    config, case = prepared_case("ur5")
    assert case.gain_info["source"] == "rule" and len(case.gains.Kp) == 6
    np.testing.assert_allclose(case.gains.Kp, derive_gains(case.robot, case.trajectory, "linear").gains.Kp)
    with pytest.raises(GainError, match=r"the paper's gains are for its 3 joints; ur5 has 6"):
        replace(config, gain_source="paper").case_gains(case.robot, case.contour, case.trajectory)
    with pytest.raises(GainError, match=r"gains are given for 3 joints, the robot has 6"):
        replace(config, gains={"linear": gain_preset("linear")}).case_gains(case.robot, case.contour,
                                                                           case.trajectory)
    mine = override_gains(case.gains, Kp=1234.0)
    gains, info = replace(config, gains={"linear": mine}).case_gains(case.robot, case.contour, case.trajectory)
    assert gains == mine and info["source"] == "given"


# ------------------------------------------------------------------ the study on n-DOF arms
ARMS = [("ur5", 6), ("panda", 7), ("kinova", 6), ("planar_2r", 2), ("planar_3r", 3), ("planar_5r", 5),
        ("planar_8r", 8)]


@pytest.mark.parametrize("urdf, nv", ARMS)
def test_four_controllers_run_and_write_their_results(urdf, nv, tmp_path):
    config, case = prepared_case(urdf)
    robot = case.robot
    assert robot.nv == nv
    results = run_study(replace(config, controllers=CONTROLLERS))
    assert [c.controller for c in results] == list(CONTROLLERS)
    for c in results:
        assert c.error is None and c.simulation.status == "ok", c.error
        assert c.simulation.t[-1] == pytest.approx(T_END)
    out = Path(write_outputs(config, results, tmp_path / urdf, figures=urdf == "planar_8r"))
    rows = list(csv.reader(open(out / "summary.csv")))
    table = {tuple(r[:4]): [float(x) for x in r[4:]] for r in rows[1:]}
    slaves = [str(j + 1) for j in robot.slaves]
    for k in CONTROLLERS:
        assert ("zigzag", k, "contour_error", "") in table
        assert {r[3] for r in rows[1:] if r[1] == k and r[2] == "tracking_error"} == {str(j) for j in range(1, nv + 1)}
        sync = {r[3] for r in rows[1:] if r[1] == k and r[2] == "sync_error"}
        assert sync == (set(slaves) if k in ("PDC-PD", "PDSC") else {str(j) for j in range(1, nv + 1)})
    meta = json.loads((out / "metadata.json").read_text())
    run = {r["controller"]: r for r in meta["runs"]}
    assert run["PDSC"]["placement"]["task"] == case.placement.task.kind
    assert run["PDSC"]["gain_derivation"]["source"] == ("paper" if urdf == "planar_3r" else "rule")
    # The contour error statistic recomputed from the saved run: forward kinematics of the logged
    # angles, into the placement's plane, distance to the (scaled) zigzag's corners.
    npz = np.load(out / "runs" / "zigzag_TDC-PD.npz")
    p = run["TDC-PD"]["placement"]
    plane = Placement(tuple(p["origin"]), tuple(map(tuple, p["rotation"])))
    ee = np.array([ee_world(robot, th) for th in npz["theta"]])
    c = contour_centre(paper_contour("zigzag"))
    corners = c + p["scale"] * (np.array(ZIGZAG) - c)
    d = point_to_polyline(plane.to_plane(ee), corners)
    mean, sd, mx = table[("zigzag", "TDC-PD", "contour_error", "")]
    assert mean == pytest.approx(d.mean(), rel=1e-6) and mx == pytest.approx(d.max(), rel=1e-6)
    if urdf == "planar_8r":
        assert (out / "figures" / "zigzag_tracking.png").is_file()


@pytest.mark.parametrize("urdf, nv", ARMS)
def test_pdsc_couples_n_slaves_with_the_cyclic_T(urdf, nv):
    _, case = prepared_case(urdf)
    ctrl = make_controller("PDSC", case.gains, case.trajectory, case.reference)
    n = nv - 1
    T = ctrl.T
    np.testing.assert_array_equal(T, cyclic(n))
    # Positive semidefinite: z^T T z = 1/2 sum (z_i - z_(i+1))^2 >= 0, cyclic.
    rng = np.random.default_rng(n)
    for z in rng.normal(size=(20, n)):
        expected = 0.5 * sum((z[i] - z[(i + 1) % n]) ** 2 for i in range(n)) if n > 1 else 0.0
        assert z @ T @ z == pytest.approx(expected, abs=1e-12)
    assert np.linalg.eigvalsh(0.5 * (T + T.T)).min() > -1e-12
    # Null space: exactly the equal errors (for one slave, T = 0: there is nothing to synchronise).
    _, sv, Vt = np.linalg.svd(T)
    null = Vt[sv < 1e-12]
    if n > 1:
        assert null.shape == (1, n)
        np.testing.assert_allclose(np.abs(null[0]), np.full(n, 1 / np.sqrt(n)), atol=1e-12)
    else:
        assert null.shape == (1, 1)
    Kp_s, B_s = np.asarray(case.gains.Kp)[case.robot.slaves], np.asarray(case.gains.B)[case.robot.slaves]
    np.testing.assert_allclose(ctrl.Kps_bar, np.diag(Kp_s) @ (np.eye(n) + np.diag(B_s) @ cyclic(n)), rtol=1e-15)
    psc = make_controller("PSC", case.gains, case.trajectory, case.reference)
    np.testing.assert_array_equal(psc.T, cyclic(nv))


def test_generated_3_link_arm_reproduces_the_bundled_arms_study(tmp_path):
    path = write_planar_arm_urdf(PlanarArmParameters.paper(3), tmp_path / "arm3.urdf")
    base = StudyConfig(contours=("zigzag", "circle"), ik=IK, t_end=T_END)
    generated = replace(base, urdf=str(path))
    a = write_outputs(base, run_study(base), tmp_path / "bundled", figures=False)
    b_results = run_study(generated)
    b = write_outputs(generated, b_results, tmp_path / "generated", figures=False)
    assert all(c.gain_info["source"] == "paper" and c.placement.scale == 1.0 and c.placement.task == Task()
               for c in b_results)
    rows_a = list(csv.reader(open(Path(a) / "summary.csv")))
    rows_b = list(csv.reader(open(Path(b) / "summary.csv")))
    assert [r[:4] for r in rows_a] == [r[:4] for r in rows_b] and len(rows_a) > 50
    np.testing.assert_allclose(np.array([r[4:] for r in rows_b[1:]], float),
                               np.array([r[4:] for r in rows_a[1:]], float), rtol=1e-6, atol=1e-12)


def test_planar_arm_names_load_generated_arms():
    robot = load_robot("planar_5r")
    generated = planar_arm_robot(PlanarArmParameters.paper(5))
    th = np.linspace(-1, 1, 5)
    np.testing.assert_allclose(mass_matrix(robot, th), mass_matrix(generated, th), atol=1e-14)
    np.testing.assert_allclose(gravity(robot, th), gravity(generated, th), atol=1e-14)
    assert robot.ee_frame == "ee" and robot.name == "planar_5r"
    with pytest.raises(RobotModelError, match=r"a planar arm needs 2\.\.10 links, got 11"):
        load_robot("planar_11r")


def test_continuous_joints_have_more_coordinates_than_angles():
    _, case = prepared_case("kinova")
    assert case.robot.nq == 9 and case.robot.nv == 6


# ------------------------------------------------------------------ bad arms
LINK = ('<link name="{0}"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')


def arm_with(kind, tmp_path):
    joints = [("j1", "revolute", "base", "l1"), ("j2", kind, "l1", "l2"), ("j3", "revolute", "l2", "l3")]
    body = ['<link name="base"/>'] + [LINK.format(j[3]) for j in joints]
    for name, jtype, parent, child in joints:
        limit = '<limit lower="-3" upper="3" effort="10" velocity="10"/>' if jtype != "floating" else ""
        body.append(f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
                    f'<origin xyz="0.3 0 0"/><axis xyz="0 -1 0"/>{limit}</joint>')
    path = tmp_path / f"{kind}.urdf"
    path.write_text('<?xml version="1.0"?>\n<robot name="bad">\n' + "\n".join(body) + "\n</robot>\n")
    return path


@pytest.mark.parametrize("kind, shortname", [("prismatic", "JointModelP"), ("floating", "JointModelFreeFlyer")])
def test_prismatic_and_floating_joints_are_refused_by_name(kind, shortname, tmp_path, capsys):
    path = arm_with(kind, tmp_path)
    with pytest.raises(RobotModelError, match=rf"{path}: joint 'j2' is {shortname}\w*; the method needs a serial "
                                              r"chain of 1-DOF revolute joints"):
        prepare(StudyConfig(urdf=str(path)), "zigzag")
    assert main(["study", "--urdf", str(path), "--out", str(tmp_path / "out"), "--jobs", "1"]) == 2
    assert f"joint 'j2' is {shortname}" in capsys.readouterr().err


def test_a_branching_tree_is_refused_unless_reduced(tmp_path, capsys):
    path = example_robot_data_urdf("panda_description/urdf/panda.urdf")
    with pytest.raises(RobotModelError, match=r"panda\.urdf: the kinematic tree branches at 'panda_joint7' "
                                              r"\(children panda_finger_joint1, panda_finger_joint2\)"):
        Robot.from_urdf(path)
    assert main(["study", "--urdf", str(path), "--out", str(tmp_path / "out"), "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "branches at" in err and "panda_finger_joint" in err and "lock the extra joints" in err
    assert load_robot("panda").nv == 7  # the registry's panda locks its fingers


def test_an_unknown_end_effector_frame_is_named():
    with pytest.raises(RobotModelError, match=r"end-effector frame 'flange' does not exist; body frames: .*tool0"):
        prepare(StudyConfig(urdf="ur5", ee_frame="flange"), "zigzag")


# ------------------------------------------------------------------ the command
def test_cli_study_on_a_generated_arm_with_gain_overrides(tmp_path, capsys):
    out = tmp_path / "cli"
    code = main(["study", "--urdf", "planar_2r", "--contour", "zigzag", "--controller", "TDC-PD", "PDSC",
                 "--t-end", "0.3", "--out", str(out), "--no-figures", "--jobs", "1", "--kp", "5000", "6000",
                 "--b", "3"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "zigzag       auto placement, planar_position task, scale 1.0000" in text and "gains: rule" in text
    meta = json.loads((out / "metadata.json").read_text())
    for run in meta["runs"]:
        assert run["gain_derivation"]["gains"]["Kp"] == [5000.0, 6000.0]
        assert run["gain_derivation"]["gains"]["B"] == [3.0, 3.0]
        assert run["gain_derivation"]["overrides"] == {"Kp": [5000.0, 6000.0], "B": [3.0]}
    assert meta["readings"]["placement"]["mode"] == "auto"


def test_cli_given_placement(tmp_path, capsys):
    out = tmp_path / "given"
    code = main(["study", "--urdf", "planar_2r", "--contour", "zigzag", "--controller", "PDSC", "--t-end", "0.2",
                 "--out", str(out), "--no-figures", "--jobs", "1", "--placement", "given", "--task", "planar_position",
                 "--origin", "0.1", "0", "0.05", "--plane-x", "1", "0", "0", "--plane-y", "0", "0", "2"])
    assert code == 0, capsys.readouterr()
    placement = json.loads((out / "metadata.json").read_text())["runs"][0]["placement"]
    assert placement["mode"] == "given" and placement["task"] == "planar_position" and placement["scale"] == 1.0
    assert placement["origin"] == [0.1, 0.0, 0.05]
    np.testing.assert_allclose(placement["rotation"], Placement().rotation, atol=0)


def test_cli_bad_task_and_gains_get_clear_errors(tmp_path, capsys):
    args = ["study", "--contour", "zigzag", "--t-end", "0.1", "--out", str(tmp_path), "--no-figures", "--jobs", "1"]
    assert main(args + ["--urdf", "planar_2r", "--task", "pose"]) == 2
    assert "the 'pose' task prescribes 6 coordinates; planar_2r has 2 joints" in capsys.readouterr().err
    assert main(args + ["--urdf", "planar_2r", "--gains", "paper"]) == 2
    assert "the paper's gains are for its 3 joints; planar_2r has 2" in capsys.readouterr().err
    assert main(args + ["--urdf", "planar_2r", "--kd", "1", "2", "3"]) == 2
    assert "gain Kd: 3 values given for 2 joints" in capsys.readouterr().err
    assert main(args + ["--plane-x", "1", "0", "0"]) == 2
    assert "give both --plane-x and --plane-y" in capsys.readouterr().err
