"""Kinematics (pdsc.model.kinematics, through pdsc.motion.trajectory): FK of the IK along the paper's contours,
closed form against DLS, task Jacobians and drifts against finite differences, continuity,
unreachable contours, and DLS on a 6-DOF arm."""

import functools
import re

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import brentq

from pdsc.motion.contours import Contour, TrochoidSegment, paper_contour, quintic
from pdsc.errors import ContourError, RobotModelError
from pdsc import _native
from pdsc.model.kinematics import Placement, Planar3R, Task, ee_placement, ee_positions, ik_dls, ik_planar_3r
from pdsc.model.robot import load_robot
from pdsc.motion.trajectory import IKOptions, JointTrajectory

NAMES = ["zigzag", "diamond", "circle", "epitrochoid"]
L1, L2, L3 = 0.50, 0.50, 0.30  # Table 1


@functools.lru_cache(maxsize=None)
def arm(name=None):
    return load_robot(name)


@functools.lru_cache(maxsize=None)
def trajectory(name, method="auto", elbow=1):
    return JointTrajectory(arm(), paper_contour(name), options=IKOptions(method=method, elbow=elbow))


def planar_fk(theta):
    """Hand-written FK of the Table 1 arm: (x, y, phi) in its plane, for angles (N, 3)."""
    q1, q12, q123 = np.cumsum(np.atleast_2d(theta), axis=1).T
    x = L1 * np.cos(q1) + L2 * np.cos(q12) + L3 * np.cos(q123)
    y = L1 * np.sin(q1) + L2 * np.sin(q12) + L3 * np.sin(q123)
    return np.stack([x, y, q123], 1)


def planar_jacobian(theta):
    """Hand-written 3 x 3 Jacobian of :func:`planar_fk` at one configuration."""
    q1, q12, q123 = np.cumsum(theta)
    s = np.array([L1 * np.sin(q1), L2 * np.sin(q12), L3 * np.sin(q123)])
    c = np.array([L1 * np.cos(q1), L2 * np.cos(q12), L3 * np.cos(q123)])
    return np.array([-np.cumsum(s[::-1])[::-1], np.cumsum(c[::-1])[::-1], np.ones(3)])


def wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def test_table1_lengths_are_read_off_the_model():
    g = Planar3R.of(arm(), Task())
    np.testing.assert_allclose([g.l1, g.l2, g.l3], [L1, L2, L3], atol=1e-12)


# ---------------------------------------------------------------- FK of IK along the paper's contours
CASES = [(n, "auto", 1) for n in NAMES] + [(n, "auto", -1) for n in NAMES] + [(n, "dls", 1) for n in NAMES]


@pytest.mark.parametrize("name, method, elbow", CASES)
def test_fk_of_ik_reproduces_the_contour(name, method, elbow):
    jt = trajectory(name, method, elbow)
    c = jt.contour
    rng = np.random.default_rng(4)
    # Random times are between IK nodes, so this goes through the joint path's interpolation.
    t = np.concatenate([rng.uniform(0, c.duration, 600), c.boundaries])
    want = c.pose(t).p
    theta = jt.sample(t)[0]
    got = planar_fk(theta)
    assert np.abs(got[:, :2] - want[:, :2]).max() < 1e-9
    assert np.abs(wrap(got[:, 2] - want[:, 2])).max() < 1e-9
    # The same through Pinocchio: the paper's (x, y) is the world's (x, z), phi turns about -y.
    for th, (x, y, phi) in zip(theta[::20], want[::20]):
        M = ee_placement(arm(), th)
        np.testing.assert_allclose(M.translation, [x, 0.0, y], rtol=0, atol=1e-9)
        np.testing.assert_allclose(M.rotation[:, 0], [np.cos(phi), 0.0, np.sin(phi)], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("elbow", [1, -1])
def test_elbow_branch_is_kept_and_reported(name, elbow):
    jt = trajectory(name, "auto", elbow)
    assert jt.ik_method == "closed_form" and jt.elbow == elbow
    q2 = jt.sample(np.linspace(0, jt.duration, 4001))[0][:, 1]
    assert np.all(elbow * np.sin(q2) > 0)


@pytest.mark.parametrize("name", NAMES)
def test_closed_form_and_dls_agree(name):
    cf, dls = trajectory(name), trajectory(name, "dls")
    assert dls.ik_method == "dls" and dls.elbow is None
    t = np.linspace(0, cf.duration, 2001)
    # Same angles, not just the same poses: DLS stays on the turn of its initial guess (0).
    np.testing.assert_allclose(dls.sample(t)[0], cf.sample(t)[0], rtol=0, atol=1e-9)
    assert np.abs(dls.sample(0.0)[0]).max() < np.pi


@pytest.mark.parametrize("name", NAMES)
def test_joint_paths_are_continuous(name):
    jt = trajectory(name)
    dt = 1e-3
    t = np.arange(0.0, jt.duration + dt / 2, dt)
    theta, theta_dot, _ = jt.sample(t)
    step = np.abs(np.diff(theta, axis=0))
    # A 2 pi wrap or branch flip is a jump of order 1 rad; a continuous path moves at most
    # (peak speed) * dt per sample.
    assert step.max() < 1.01 * np.abs(theta_dot).max() * dt + 1e-12
    assert step.max() < 0.01


def test_closed_form_ik_inverts_the_hand_fk():
    rng = np.random.default_rng(5)
    theta = rng.uniform(-np.pi, np.pi, (500, 3))
    theta[:, 1] = rng.uniform(0.05, np.pi - 0.05, 500)
    got = ik_planar_3r(Planar3R.of(arm(), Task()), planar_fk(theta), elbow=1)
    # Unwrapped along the sequence: compare modulo 2 pi.
    np.testing.assert_allclose(wrap(got - theta), 0.0, atol=1e-9)


# ---------------------------------------------------------------- Jacobians and drifts
def _fd_task(robot, task, theta, h=1e-6):
    """Central differences of the task coordinates, from FK only."""
    P = task.placement

    def coords(th):
        M = ee_placement(robot, th)
        return M.translation, M.rotation

    cols = []
    for j in range(robot.nv):
        e = np.zeros(robot.nv)
        e[j] = h
        (pp, Rp), (pm, Rm) = coords(theta + e), coords(theta - e)
        lin = P.R.T @ (pp - pm) / (2 * h)
        ang = P.R.T @ pin.log3(Rp @ Rm.T) / (2 * h)
        cols.append(np.concatenate([lin, ang]))
    J = np.array(cols).T
    return J[{"planar": [0, 1, 5], "position": [0, 1, 2], "pose": list(range(6))}[task.kind]]


@pytest.mark.parametrize("robot_name, kind", [(None, "planar"), ("ur5", "position"), ("ur5", "pose"),
                                              ("panda", "pose")])
def test_task_jacobian_matches_finite_differences(robot_name, kind):
    robot = arm(robot_name)
    placement = Placement() if robot_name is None else Placement(origin=(0.1, -0.2, 0.3),
                                                                 rotation=pin.rpy.rpyToMatrix(0.3, -0.4, 0.9))
    task = Task(kind, placement)
    rng = np.random.default_rng(6)
    for _ in range(5):
        theta = robot.random_angles(rng)
        J = task.jacobian(robot, theta)
        assert J.shape == (task.dim, robot.nv)
        np.testing.assert_allclose(J, _fd_task(robot, task, theta), rtol=0, atol=1e-8)
        if robot_name is None:
            np.testing.assert_allclose(J, planar_jacobian(theta), rtol=0, atol=1e-12)


@pytest.mark.parametrize("robot_name, kind", [(None, "planar"), ("ur5", "position"), ("ur5", "pose"),
                                              ("panda", "pose")])
def test_task_drift_matches_finite_differences(robot_name, kind):
    robot = arm(robot_name)
    task = Task(kind, Placement(rotation=pin.rpy.rpyToMatrix(0.2, 0.1, -0.5)) if robot_name else Placement())
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(5):
        theta = robot.random_angles(rng)
        v = rng.normal(0, 1.5, robot.nv)
        fd = (task.jacobian(robot, theta + h * v) - task.jacobian(robot, theta - h * v)) @ v / (2 * h)
        drift = task.drift(robot, theta, v)
        np.testing.assert_allclose(drift, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize("robot_name, kind", [(None, "planar"), ("ur5", "position"), ("panda", "pose")])
def test_task_jacobian_rate_matches_finite_differences(robot_name, kind):
    robot = arm(robot_name)
    task = Task(kind, Placement(rotation=pin.rpy.rpyToMatrix(-0.3, 0.7, 0.2)) if robot_name else Placement())
    rng = np.random.default_rng(17)
    h = 1e-6
    for _ in range(5):
        theta = robot.random_angles(rng)
        v = rng.normal(0, 1.5, robot.nv)
        fd = (task.jacobian(robot, theta + h * v) - task.jacobian(robot, theta - h * v)) / (2 * h)
        rate = task.jacobian_rate(robot, theta, v)
        np.testing.assert_allclose(rate, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))
        np.testing.assert_allclose(rate @ v, task.drift(robot, theta, v), rtol=0, atol=1e-12)


# ---------------------------------------------------------------- unreachable contours
PATTERN = re.compile(r"t = ([-\d.]+) s.*\(x, y, phi\) = \(([-\d.]+), ([-\d.]+), ([-\d.]+)\)")


def _reported(exc):
    m = PATTERN.search(str(exc.value))
    assert m, f"no time and pose in {exc.value}"
    return float(m.group(1)), np.array([float(g) for g in m.group(2, 3, 4)])


def _node_times(contour, k, n):
    """Exact times of the IK nodes u = i / (n - 1) of segment k (inverse of the quintic by root finding)."""
    u = np.linspace(0, 1, n)
    T, t0 = contour.segments[k].duration, contour.boundaries[k]
    tau = [0.0] + [brentq(lambda x, ui=ui: quintic(x)[0] - ui, 0, 1, xtol=1e-15) for ui in u[1:-1]] + [1.0]
    return t0 + T * np.array(tau)


@pytest.mark.parametrize("method", ["auto", "dls"])
def test_polyline_out_of_reach_is_rejected_at_its_first_unreachable_pose(method):
    phi = 1.0
    c = Contour.polyline([(0.5, 0.1, phi), (2.0, 0.1, phi)], 1.0, name="far")
    with pytest.raises(ContourError, match="unreachable") as exc:
        JointTrajectory(arm(), c, options=IKOptions(method=method))
    t_rep, pose_rep = _reported(exc)
    # The wrist (tip minus the last link) leaves the disc of radius l1 + l2 at x*.
    wy = 0.1 - L3 * np.sin(phi)
    x_star = L3 * np.cos(phi) + np.sqrt((L1 + L2) ** 2 - wy**2)
    t_star = brentq(lambda t: quintic(t)[0] - (x_star - 0.5) / 1.5, 0, 1, xtol=1e-15)
    nodes = _node_times(c, 0, IKOptions().nodes_per_segment)
    first = nodes[nodes > t_star][0]
    assert t_rep == pytest.approx(first, abs=1e-3)
    np.testing.assert_allclose(pose_rep, c.pose(first).p[0], atol=1e-4)
    assert np.hypot(pose_rep[0] - L3 * np.cos(phi), pose_rep[1] - L3 * np.sin(phi)) > L1 + L2


@pytest.mark.parametrize("method", ["auto", "dls"])
def test_circle_through_the_base_is_rejected_at_the_singularity(method):
    # Centre (0.3, 0), radius 0.3: the tip passes the base, and with phi = 1.047 the wrist passes
    # within 4e-5 m of it, where the arm folds (q2 = pi) and the planar task is singular.
    c = Contour("through_base", (TrochoidSegment(0.2, 0.1, 0.0, 0.3, 0.0, 1.047, 2.0),), "nonlinear")
    with pytest.raises(ContourError, match="singular") as exc:
        JointTrajectory(arm(), c, options=IKOptions(method=method))
    assert "'through_base'" in str(exc.value)
    t_rep, pose_rep = _reported(exc)
    n = IKOptions().nodes_per_segment
    times = _node_times(c, 0, n)
    poses = c.pose(times).p
    theta = ik_planar_3r(Planar3R.of(arm(), Task()), poses)
    sv = np.array([np.linalg.svd(planar_jacobian(th), compute_uv=False)[-1] for th in theta])
    first = np.flatnonzero(sv < IKOptions().min_singular_value)[0]
    assert t_rep == pytest.approx(times[first], abs=1e-3)
    np.testing.assert_allclose(pose_rep, poses[first], atol=1e-4)


def test_exactly_singular_pose_is_a_contour_error_for_dls():
    # The wrist exactly on the base at the start and the end.
    phi = 1.047
    cx, cy = L3 * np.cos(phi) - 0.3, L3 * np.sin(phi)
    c = Contour("fold", (TrochoidSegment(0.2, 0.1, 0.0, cx, cy, phi, 2.0),), "nonlinear")
    for method in ("auto", "dls"):
        with pytest.raises(ContourError, match="unreachable"):
            JointTrajectory(arm(), c, options=IKOptions(method=method))


# ---------------------------------------------------------------- DLS on a 6-DOF arm
def test_dls_on_ur5_follows_a_small_contour_in_its_workspace():
    robot = arm("ur5")
    theta0 = np.array([0.3, -1.0, 1.2, -0.5, 0.4, 0.2])
    start = ee_placement(robot, theta0).translation
    # A circle of radius 0.05 in a horizontal plane, starting at the end effector's position.
    placement = Placement(origin=tuple(start - [0.05, 0.0, 0.0]), rotation=np.eye(3))
    c = Contour("small_circle", (TrochoidSegment(0.04, 0.01, 0.0, 0.0, 0.0, 0.0, 2.0),), "nonlinear")
    task = Task("position", placement)
    jt = JointTrajectory(robot, c, task, IKOptions(theta0=tuple(theta0)))
    assert jt.ik_method == "dls" and jt.elbow is None
    t = np.random.default_rng(8).uniform(0, c.duration, 300)
    theta = jt.sample(t)[0]
    want = placement.to_world(c.pose(t).p[:, :2])
    got = np.array([ee_placement(robot, th).translation for th in theta])
    assert np.abs(got - want).max() < 1e-9
    np.testing.assert_allclose(jt.sample(0.0)[0][0], theta0, atol=1e-6)


def test_dls_pose_task_reaches_a_full_pose():
    robot = arm("ur5")
    rng = np.random.default_rng(9)
    target = robot.random_angles(rng, spread=2.0)
    M = ee_placement(robot, target)
    # Plane through the target position, tool orientation = the target's (phi = 0).
    task = Task("pose", Placement(origin=tuple(M.translation), rotation=np.eye(3), tool=M.rotation))
    theta = ik_dls(robot, task, np.zeros((1, 3)), target + rng.normal(0, 0.1, 6))[0]
    got = ee_placement(robot, theta)
    np.testing.assert_allclose(got.translation, M.translation, atol=1e-9)
    assert np.linalg.norm(pin.log3(got.rotation @ M.rotation.T)) < 1e-9


# ---------------------------------------------------------------- bad input
def test_bad_kinematics_input_is_named():
    with pytest.raises(ContourError, match="unknown task 'orientation'"):
        Task("orientation")
    with pytest.raises(ContourError, match="3x3 rotation matrix"):
        Placement(rotation=((1, 0, 0), (0, 1, 0), (0, 0, -1)))
    with pytest.raises(ContourError, match="elbow must be \\+1 or -1; got 0"):
        JointTrajectory(arm(), paper_contour("circle"), options=IKOptions(elbow=0))
    with pytest.raises(ContourError, match="unknown IK method 'newton'"):
        JointTrajectory(arm(), paper_contour("circle"), options=IKOptions(method="newton"))
    with pytest.raises(RobotModelError, match="ur5_robot.urdf: closed-form IK needs a 3-joint arm"):
        JointTrajectory(arm("ur5"), paper_contour("circle"), Task("position"), IKOptions(method="closed_form"))


# ------------------------------------------------------------------ end-effector positions along a run
@pytest.mark.parametrize("name", ["planar_3r", "ur5", "panda", "double_pendulum_continuous"])
def test_end_effector_positions_match_pinocchios_python_loop(name):
    # The compiled batch (src/pdsc/model/kinematics.cpp) against Pinocchio's own Python
    # bindings, sample by sample, over angles beyond +-pi (continuous joints: nq = 2 each).
    robot = arm(name).copy()
    thetas = np.random.default_rng(3).uniform(-4.0, 4.0, (200, robot.nv))
    want = np.empty((len(thetas), 3))
    for i, th in enumerate(thetas):
        pin.framesForwardKinematics(robot.model, robot.data, pin.integrate(robot.model, pin.neutral(robot.model), th))
        want[i] = robot.data.oMf[robot.ee_frame_id].translation
    np.testing.assert_allclose(ee_positions(robot, thetas), want, rtol=0, atol=1e-14)
    assert ee_positions(robot, thetas[:0]).shape == (0, 3)
    # A model changed in place is not answered from the compiled copy of the old one.
    robot.model.jointPlacements[1].translation += np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(ee_positions(robot, thetas[:5]), want[:5] + [0.1, 0.2, 0.3], atol=1e-12)


def test_kept_model_text_is_the_serialization_of_the_model_as_it_is_now():
    # Each change in place, of what the plant and the kinematics depend on, gives the
    # model's new serialization, not the kept one.
    from pdsc.model.robot import model_text
    model = arm().copy().model
    changes = [lambda m: m.inertias[1].__setattr__("mass", m.inertias[1].mass + 0.5),
               lambda m: m.armature.__setitem__(0, 0.25),
               lambda m: m.gravity.linear.__setitem__(2, 0.0),
               lambda m: m.frames[m.nframes - 1].placement.translation.__iadd__([0.0, 0.0, 1e-9]),
               lambda m: m.jointPlacements[2].translation.__iadd__([1e-12, 0.0, 0.0])]
    texts = [model_text(model)]
    for change in changes:
        assert model_text(model) == texts[-1]
        change(model)
        texts.append(model_text(model))
        assert texts[-1] == model.saveToString()
    assert len(set(texts)) == len(texts)


def test_end_effector_positions_refuse_a_wrong_frame_or_width():
    robot = arm()
    with pytest.raises(ValueError, match="frame index out of range"):
        _native.FramePositions(robot.model.saveToString(), robot.model.nframes)
    fk = _native.FramePositions(robot.model.saveToString(), robot.ee_frame_id)
    with pytest.raises(ValueError, match="wrong number of columns"):
        fk(np.zeros((4, robot.nv + 1)))


# ------------------------------------------------------------------ compiled task kinematics and IK
def _placed_tasks(robot, rng):
    """Every task kind the arm allows, in a tilted plane with a tool turned off the identity."""
    R = pin.rpy.rpyToMatrix(*rng.uniform(-1, 1, 3))
    tool = pin.rpy.rpyToMatrix(*rng.uniform(-1, 1, 3))
    plane = Placement(origin=tuple(rng.uniform(-0.2, 0.2, 3)), rotation=R, tool=tool)
    kinds = ["planar", "position", "pose", "planar_position"]
    return [Task(k, plane) for k in kinds if Task(k).dim <= robot.nv]


@pytest.mark.parametrize("name", ["ur5", "panda", "planar_10r"])
def test_compiled_task_residual_and_jacobian_match_the_python_ones(name):
    from pdsc.model.kinematics import _task_solver

    robot = arm(name)
    rng = np.random.default_rng(5)
    for task in _placed_tasks(robot, rng):
        solver = _task_solver(robot, task, "native")
        for _ in range(20):
            th, pose = rng.uniform(-3.5, 3.5, robot.nv), rng.uniform(-1, 1, 3) * [0.5, 0.5, 3.0]
            np.testing.assert_allclose(solver.residual(th, pose), task.residual(robot, th, pose), rtol=0, atol=1e-13)
            np.testing.assert_allclose(solver.jacobian(th), task.jacobian(robot, th), rtol=0, atol=1e-13)


@pytest.mark.parametrize("name,kind", [("ur5", "pose"), ("panda", "pose"), ("panda", "position"),
                                       ("planar_10r", "planar")])
def test_compiled_dls_matches_the_python_steps_and_solves_the_task(name, kind):
    from pdsc.motion.placement.workspace import master_plane

    robot = arm(name)
    rng = np.random.default_rng(2)
    start = robot.random_angles(rng, spread=1.0)
    M = ee_placement(robot, start)
    # The master's plane (a planar arm's own) through the start, the start's orientation at phi = 0.
    R = master_plane(robot)[1]
    plane = Placement(origin=tuple(M.translation), rotation=R, tool=R.T @ M.rotation)
    task = Task(kind, plane)
    # A small circle of poses about the start, from a guess off it: the same Newton steps give the same nodes.
    a = np.linspace(0, 2 * np.pi, 25)
    poses = np.stack([0.03 * np.cos(a) - 0.03, 0.03 * np.sin(a), 0.1 * np.sin(a)], 1)
    guess = start + rng.normal(0, 0.05, robot.nv)
    got = ik_dls(robot, task, poses, guess, engine="native")
    want = ik_dls(robot, task, poses, guess, engine="python")
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # Independently: Pinocchio's Python forward kinematics lands on each pose.
    for th, p in zip(got, poses):
        assert np.linalg.norm(task.residual(robot, th, p)) < 1e-11
    # An unreachable pose fails the same way in both, naming the pose and time.
    far = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    msg = "pose unreachable for .*: t = 1.0000 s, \\(x, y, phi\\) = \\(5.0000, 0.0000, 0.0000\\)"
    for engine in ("native", "python"):
        with pytest.raises(ContourError, match=msg):
            ik_dls(robot, task, far, start, times=np.array([0.0, 1.0]), engine=engine)
    with pytest.raises(ContourError, match="unknown IK engine 'fortran'; choose python or native"):
        ik_dls(robot, task, far, start, engine="fortran")


@pytest.mark.parametrize("name,kind", [("panda", "pose"), ("planar_10r", "planar")])
def test_compiled_min_norm_flow_matches_the_python_one_and_its_rate_is_the_pseudo_inverse(name, kind):
    from pdsc.model.kinematics import min_norm_flow
    from pdsc.motion.placement.search import place_contour
    from pdsc.motion.trajectory import flow_rates

    robot = arm(name)
    placed = place_contour(robot, paper_contour("zigzag"), kind)
    task, seg = placed.task, placed.contour.segments[0]
    u = np.linspace(0.0, 1.0, 41)
    rates = flow_rates(task, seg, u)
    poses = seg.path(u).p
    got = min_norm_flow(robot, task, *rates, poses, placed.theta0, engine="native")
    want = min_norm_flow(robot, task, *rates, poses, placed.theta0, engine="python")
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got[0], placed.theta0)
    # The flow: its steps follow J^+ v (numpy's pseudo-inverse) to the RK4 order, and each node is on its pose.
    for i in range(1, len(u)):
        assert np.linalg.norm(task.residual(robot, got[i], poses[i])) < 1e-11
    mid = np.linalg.pinv(task.jacobian(robot, got[20])) @ rates[0][20]
    np.testing.assert_allclose((got[21] - got[19]) / (u[21] - u[19]), mid, rtol=0, atol=2e-3 * np.abs(mid).max())
    for engine in ("native", "python"):
        with pytest.raises(ContourError, match="pose unreachable for .*: t = 0.0250 s"):
            min_norm_flow(robot, task, *rates, poses + [[50.0, 0.0, 0.0]], placed.theta0, u, engine=engine)


def test_compiled_task_kinematics_follow_a_model_edited_in_place():
    from pdsc.model.kinematics import _task_solver

    robot = arm("ur5").copy()
    task = Task("position", Placement(rotation=np.eye(3)))
    th, pose = np.full(robot.nv, 0.4), np.array([0.1, 0.2, 0.0])
    before = _task_solver(robot, task, "native").residual(th, pose)
    robot.model.jointPlacements[2].translation += np.array([0.0, 0.05, 0.1])
    after = _task_solver(robot, task, "native").residual(th, pose)
    np.testing.assert_allclose(after, task.residual(robot, th, pose), rtol=0, atol=1e-14)
    assert np.abs(after - before).max() > 0.01
