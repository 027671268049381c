"""Loading arms (pdsc.model.robot): the registry, mesh resolution, joint angles, and bad input."""

from pathlib import Path

import numpy as np
import pytest

from pdsc.model import dynamics
from pdsc.errors import RobotModelError
from pdsc.model.robot import REGISTRY, Robot, bundled_urdf, example_robot_data_urdf, load_robot

LIMIT = '<limit lower="-3" upper="3" effort="10" velocity="10"/>'
INERTIAL = ('<inertial><origin xyz="0.1 0 0"/><mass value="1"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>')


def urdf(*joints, name="test_arm"):
    """A URDF with the given joints, each (name, type, parent, child); every link has an inertial."""
    links = ["base"] + [j[3] for j in joints]
    body = [f'<link name="{link}">{INERTIAL if link != "base" else ""}</link>' for link in links]
    for jname, jtype, parent, child in joints:
        extra = '<axis xyz="0 -1 0"/>' + (LIMIT if jtype in ("revolute", "prismatic") else "")
        body.append(f'<joint name="{jname}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
                    f'<origin xyz="0.3 0 0"/>{extra}</joint>')
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(body) + "\n</robot>\n"


SERIAL_2R = urdf(("j1", "revolute", "base", "l1"), ("j2", "revolute", "l1", "l2"))


# ---------------------------------------------------------------- bad input
def test_missing_file_names_the_path(tmp_path):
    missing = tmp_path / "no_such_arm.urdf"
    with pytest.raises(RobotModelError, match="URDF file not found") as exc:
        Robot.from_urdf(missing)
    assert str(missing) in str(exc.value)
    with pytest.raises(RobotModelError) as exc:
        load_robot(str(missing))
    assert str(missing) in str(exc.value) and "registry name" in str(exc.value)


def test_malformed_xml_names_line_and_column(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text('<?xml version="1.0"?>\n<robot name="x">\n  <link name="a">\n</robot>\n')
    with pytest.raises(RobotModelError, match=r"malformed XML at line 4, column \d+") as exc:
        Robot.from_urdf(path)
    assert str(path) in str(exc.value)
    with pytest.raises(RobotModelError, match=r"<URDF string>: malformed XML at line 1"):
        Robot.from_xml("<robot><link></robot>")


def test_not_a_urdf_root():
    with pytest.raises(RobotModelError, match="root element is <sdf>"):
        Robot.from_xml('<sdf version="1.6"/>')


def test_urdf_that_pinocchio_cannot_build(capfd):
    # A revolute joint without <limit> passes pdsc's checks; urdfdom refuses it on stderr.
    cut = SERIAL_2R.rindex(LIMIT)
    text = SERIAL_2R[:cut] + SERIAL_2R[cut + len(LIMIT):]
    with pytest.raises(RobotModelError, match=r"Pinocchio could not parse the URDF: .*urdfdom: .*Joint \[j2\] "
                                              "is of type REVOLUTE but it does not specify limits"):
        Robot.from_xml(text)
    assert capfd.readouterr().err == ""


def test_branching_tree_names_the_branch():
    text = urdf(("j1", "revolute", "base", "l1"), ("j2", "revolute", "l1", "l2"), ("j3", "revolute", "l1", "l3"))
    with pytest.raises(RobotModelError, match="branches at 'j1'") as exc:
        Robot.from_xml(text)
    assert "children j2, j3" in str(exc.value) and "serial chain" in str(exc.value)


def test_prismatic_joint_is_named():
    text = urdf(("j1", "revolute", "base", "l1"), ("slider", "prismatic", "l1", "l2"))
    with pytest.raises(RobotModelError, match=r"joint 'slider' is JointModelP") as exc:
        Robot.from_xml(text)
    assert "1-DOF revolute" in str(exc.value)


def test_floating_joint_is_named():
    text = urdf(("float", "floating", "base", "l1"), ("j1", "revolute", "l1", "l2"))
    with pytest.raises(RobotModelError, match=r"joint 'float' is JointModelFreeFlyer"):
        Robot.from_xml(text)


def test_no_actuated_joint():
    with pytest.raises(RobotModelError, match="no actuated joint"):
        Robot.from_xml(urdf(("weld", "fixed", "base", "l1")))


def test_panda_with_its_fingers_branches():
    with pytest.raises(RobotModelError, match="branches at 'panda_joint7'") as exc:
        Robot.from_urdf(example_robot_data_urdf("panda_description/urdf/panda.urdf"))
    assert "panda_finger_joint1, panda_finger_joint2" in str(exc.value)


def test_unknown_joint_to_lock():
    with pytest.raises(RobotModelError, match="joints to lock not found: thumb"):
        Robot.from_urdf(example_robot_data_urdf("panda_description/urdf/panda.urdf"),
                        locked_joints=("panda_finger_joint1", "thumb"))


def test_unknown_end_effector_frame():
    # Pinocchio's getFrameId returns nframes for an unknown name instead of raising.
    with pytest.raises(RobotModelError, match="end-effector frame 'gripper' does not exist") as exc:
        Robot.from_xml(SERIAL_2R, ee_frame="gripper")
    assert "l2" in str(exc.value)  # the message lists the frames there are
    with pytest.raises(RobotModelError, match="end-effector frame 'tip' does not exist"):
        load_robot("ur5", ee_frame="tip")


@pytest.mark.parametrize("master", [3, -1, 17])
def test_master_index_out_of_range(master):
    with pytest.raises(RobotModelError, match=rf"master index {master} is out of range for 3 joints \(0..2\)"):
        load_robot(master=master)


def test_unknown_master_name():
    with pytest.raises(RobotModelError, match="master joint 'elbow' not found; joints: joint1, joint2, joint3"):
        load_robot(master="elbow")


def test_unknown_registry_name():
    with pytest.raises(RobotModelError, match="unknown robot 'kuka'; known: .*planar_3r"):
        Robot.from_name("kuka")


def test_unknown_bundled_and_example_robot_data_files():
    with pytest.raises(RobotModelError, match="no bundled URDF named 'scara'"):
        bundled_urdf("scara")
    with pytest.raises(RobotModelError, match="example-robot-data has no file 'nope/arm.urdf'"):
        example_robot_data_urdf("nope/arm.urdf")


# ---------------------------------------------------------------- the registry
@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_registry_loads(name):
    robot = load_robot(name)
    assert robot.name == name
    assert robot.model.existFrame(robot.ee_frame) and robot.ee_frame_id < robot.model.nframes
    assert robot.master == 0 and list(robot.slaves) == list(range(1, robot.nv))
    M = dynamics.mass_matrix(robot, robot.random_angles(np.random.default_rng(0)))
    assert np.linalg.eigvalsh(M)[0] > 0


@pytest.mark.parametrize("name, nv", [("planar_3r", 3), ("ur5", 6), ("panda", 7), ("double_pendulum", 2)])
def test_registry_sizes(name, nv):
    robot = load_robot(name)
    assert robot.nv == robot.nq == nv
    assert robot.n_slaves == nv - 1


def test_panda_is_reduced_to_its_arm_joints():
    robot = load_robot("panda")
    assert robot.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert robot.ee_frame == "panda_hand"


def test_bundled_arm_is_the_default():
    robot = load_robot()
    assert robot.name == "planar_3r" and robot.joint_names == ["joint1", "joint2", "joint3"]
    assert robot.ee_frame == "ee"
    assert Path(robot.source) == bundled_urdf()


def test_master_by_name_and_index():
    by_name = load_robot("ur5", master="elbow_joint")
    assert by_name.master == 2 and list(by_name.slaves) == [0, 1, 3, 4, 5]
    assert load_robot("ur5", master=2).master == 2


def test_default_end_effector_is_the_last_body():
    robot = Robot.from_xml(SERIAL_2R)
    assert robot.ee_frame == "l2"


def test_from_xml_equals_from_urdf():
    path = bundled_urdf()
    a = Robot.from_urdf(path, ee_frame="ee")
    b = Robot.from_xml(path.read_text(), ee_frame="ee")
    assert b.source == "<URDF string>"
    theta = np.array([0.3, -0.7, 1.1])
    np.testing.assert_array_equal(dynamics.mass_matrix(a, theta), dynamics.mass_matrix(b, theta))
    assert b.visual_model.ngeoms == a.visual_model.ngeoms > 0


# ---------------------------------------------------------------- visual geometry
@pytest.mark.parametrize("name", ["ur5", "panda", "double_pendulum"])
def test_package_meshes_of_example_robot_data_resolve(name):
    robot = load_robot(name)
    meshes = [g.meshPath for g in robot.visual_model.geometryObjects]
    assert meshes
    for mesh in meshes:
        assert Path(mesh).is_file(), mesh
        assert "package://" not in mesh


def test_bundled_arm_uses_primitive_shapes():
    robot = load_robot()
    assert robot.visual_model.ngeoms >= 4
    kinds = {type(g.geometry).__name__ for g in robot.visual_model.geometryObjects}
    assert kinds == {"Box", "Cylinder", "Sphere"}  # no mesh files needed


# ---------------------------------------------------------------- joint angles
def test_continuous_joints_configuration_round_trip():
    robot = load_robot("double_pendulum_continuous")
    assert (robot.nq, robot.nv) == (4, 2)
    lo, hi = robot.angle_limits
    assert np.all(np.isinf(lo)) and np.all(np.isinf(hi))
    rng = np.random.default_rng(1)
    for _ in range(20):
        theta = rng.uniform(-np.pi, np.pi, 2)
        q = robot.configuration(theta)
        assert q.shape == (4,)
        # Pinocchio stores a continuous joint as (cos, sin).
        np.testing.assert_allclose(q, [np.cos(theta[0]), np.sin(theta[0]), np.cos(theta[1]), np.sin(theta[1])],
                                   atol=1e-15)
        np.testing.assert_allclose(robot.angles(q), theta, atol=1e-14)
        np.testing.assert_allclose(robot.angles(robot.configuration(theta + 2 * np.pi)), theta, atol=1e-12)


def test_continuous_and_revolute_pendulums_have_the_same_dynamics():
    revolute, continuous = load_robot("double_pendulum"), load_robot("double_pendulum_continuous")
    rng = np.random.default_rng(2)
    for _ in range(10):
        theta, theta_dot = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(dynamics.mass_matrix(continuous, theta), dynamics.mass_matrix(revolute, theta),
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(dynamics.coriolis_matrix(continuous, theta, theta_dot),
                                   dynamics.coriolis_matrix(revolute, theta, theta_dot), rtol=1e-12, atol=1e-15)


def test_revolute_configuration_is_the_angles():
    robot = load_robot("ur5")
    theta = np.random.default_rng(3).uniform(-1, 1, 6)
    np.testing.assert_array_equal(robot.configuration(theta), theta)
    np.testing.assert_array_equal(robot.angles(theta), theta)


def test_angle_limits():
    lo, hi = load_robot().angle_limits
    np.testing.assert_allclose(lo, -3.14159265)
    np.testing.assert_allclose(hi, 3.14159265)
    panda = load_robot("panda")
    lo, hi = panda.angle_limits
    np.testing.assert_array_equal(lo, panda.model.lowerPositionLimit)
    np.testing.assert_array_equal(hi, panda.model.upperPositionLimit)
    # example-robot-data's double pendulum writes lower = upper = 0: no range, read as unlimited.
    lo, hi = load_robot("double_pendulum").angle_limits
    assert np.all(lo == -np.inf) and np.all(hi == np.inf)


def test_random_angles_stay_within_limits_capped_at_pi():
    panda = load_robot("panda")
    rng = np.random.default_rng(4)
    lo, hi = panda.angle_limits
    samples = np.array([panda.random_angles(rng) for _ in range(500)])
    assert np.all(samples >= lo) and np.all(samples <= hi)
    ur5 = load_robot("ur5")  # limits +-2 pi, capped at +-pi
    samples = np.array([ur5.random_angles(rng) for _ in range(500)])
    assert np.all(np.abs(samples) <= np.pi) and np.all(np.abs(samples).max(axis=0) > 3.0)


def test_copy_is_independent():
    robot = load_robot()
    twin = robot.copy()
    assert twin.data is not robot.data and twin.master == robot.master and twin.ee_frame == robot.ee_frame
    theta = np.array([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(dynamics.mass_matrix(twin, theta), dynamics.mass_matrix(robot, theta))


def test_a_model_error_plant_shares_the_visual_geometry_unloaded():
    """A payload plant (built per run in sweep workers) must not load the meshes that only the viewer draws."""
    from pdsc.sim.perturbations import ModelError

    robot = load_robot("ur5")
    loads = []
    loader = robot._visual
    assert callable(loader)  # still unloaded after load_robot

    def counting_loader():
        loads.append(1)
        return loader()

    robot.visual_model = counting_loader
    plant = ModelError(payload_mass=0.5).plant(robot)
    assert plant.source.endswith("with model error") and plant.model.inertias[6].mass > robot.model.inertias[6].mass
    assert not loads
    assert plant.visual_model.ngeoms > 0 and loads == [1]
    assert robot.copy().visual_model.ngeoms == plant.visual_model.ngeoms
