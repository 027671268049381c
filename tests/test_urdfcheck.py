"""Physical validation of URDFs (pdsc.model.urdf_check): the corpus of broken files, the tolerance, the registry.

Each file of tests/data/broken_urdf/ is the bundled planar_3r arm with one rule
broken (its first line says which). ``pdsc check`` must refuse it before any
property is computed: exit status 2, no traceback, at most a few lines, naming
the file, the link or joint, the attribute and the value.
"""

import subprocess
import sys
from pathlib import Path

import pinocchio as pin
import pytest

from pdsc.cli import main
from pdsc.errors import RobotModelError
from pdsc.model.robot import REGISTRY, Robot, bundled_urdf, load_robot
from pdsc.model.urdf_check import URDFChecks, check_urdf, parse_quietly

CORPUS = Path(__file__).parent / "data" / "broken_urdf"

#: file -> what the message must name (beyond the file itself).
EXPECTED = {
    "nan_inertia": ["link 'link1'", "<inertia iyy>", "'nan'", "not finite"],
    "unparsable_number": ["link 'link1'", "<mass value>", "'1,0'", "not a number"],
    "wrong_count": ["joint 'joint2'", "<origin xyz>", "'0.50 0'", "expected 3 numbers"],
    "negative_mass": ["link 'link2'", "<mass value>", "'-1.0'", "must be > 0"],
    "infinite_mass": ["link 'link3'", "<mass value>", "'inf'", "not finite"],
    "zero_mass": ["link 'link3'", "<mass value>", "'0'", "must be > 0"],
    "triangle_inequality": ["link 'link2'", "<inertia>", "izz=0.5", "triangle inequality"],
    "not_positive_definite": ["link 'link1'", "<inertia>", "ixy=0.2", "not positive definite"],
    "zero_axis": ["joint 'joint2'", "<axis xyz>", "'0 0 0'", "zero length"],
    "limits_reversed": ["joint 'joint3'", "<limit lower>", "'1.0'", "'-1.0'"],
    "negative_effort": ["joint 'joint1'", "<limit effort>", "'-5'", ">= 0"],
    "negative_velocity": ["joint 'joint2'", "<limit velocity>", "'-1'", ">= 0"],
    "duplicate_link": ["two links are named 'link2'"],
    "duplicate_joint": ["two joints are named 'joint2'"],
    "unknown_link": ["joint 'joint3'", "<child link>", "'link9'", "not a link of the file"],
    "negative_size": ["link 'link2'", "<cylinder radius>", "'-0.018'", "must be > 0"],
    "missing_limit": ["Joint [joint2] is of type REVOLUTE but it does not specify limits"],
    "malformed_xml": ["malformed XML at line"],
}


def test_the_corpus_is_the_table():
    assert sorted(p.stem for p in CORPUS.glob("*.urdf")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_check_refuses_the_broken_file(name, capfd):
    path = CORPUS / f"{name}.urdf"
    code = main(["check", str(path), "--samples", "2"])
    out, err = capfd.readouterr()
    assert code == 2
    assert out == ""  # refused before any property is computed
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"pdsc check: error: {path}: ")
    for part in EXPECTED[name]:
        assert part in lines[0], (part, lines[0])


def test_check_refuses_in_a_fresh_process():
    """End to end: the exit status, and nothing of urdfdom's on the terminal."""
    path = CORPUS / "nan_inertia.urdf"
    proc = subprocess.run([sys.executable, "-m", "pdsc", "check", str(path)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.strip() == (f"pdsc check: error: {path}: link 'link1': <inertial><inertia iyy> = 'nan': "
                                   "not finite")


def test_urdfdom_drops_the_nan_inertial_and_we_turn_its_message_into_an_error(capfd):
    """Without our checks, urdfdom removes link1's inertial, says so on fd 2, and the model builds."""
    text = (CORPUS / "nan_inertia.urdf").read_text()
    with pytest.raises(RobotModelError, match=r"urdfdom reported: .*Could not parse inertial element for Link "
                                              r"\[link1\]"):
        parse_quietly(lambda: pin.buildModelFromXML(text), "f.urdf", "Pinocchio could not parse the URDF")
    assert capfd.readouterr().err == ""
    # What the capture protects against: the model Pinocchio builds has lost link1's rotational inertia.
    model = pin.buildModelFromXML(text)
    assert not model.inertias[1].inertia.any()
    capfd.readouterr()


def _with_link2_inertia(ixx, iyy, izz):
    text = bundled_urdf().read_text()
    old = '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.10" iyz="0" izz="0.10"/>'
    new = f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/>'
    idx = text.index(old, text.index(old) + 1)
    return text[:idx] + new + text[idx + len(old):]


def test_triangle_inequality_tolerance():
    """Broken by half the tolerance: accepted (rounding); by twice it: refused; tolerance 0 refuses both."""
    a, b = 0.04, 0.06
    for excess, ok in ((0.5e-6, True), (2e-6, False)):
        trace = 2 * (a + b) * (1 + excess)
        text = _with_link2_inertia(a, b, a + b + excess * trace)
        if ok:
            check_urdf(text)
        else:
            with pytest.raises(RobotModelError, match="triangle inequality"):
                check_urdf(text)
        with pytest.raises(RobotModelError, match=r"tolerance 0 x trace"):
            check_urdf(text, checks=URDFChecks(inertia_rtol=0.0))


def test_thin_rod_and_point_mass_pass_massless_only_if_allowed():
    check_urdf(_with_link2_inertia(0.0, 0.1, 0.1))   # a thin rod: I1 = 0, I2 = I3
    check_urdf(_with_link2_inertia(0.0, 0.0, 0.0))   # a point mass
    massless = bundled_urdf().read_text().replace('<link name="ee">', '<link name="ee"><inertial><mass value="0"/>'
                                                  '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
                                                  '</inertial>')
    check_urdf(massless)
    with pytest.raises(RobotModelError, match=r"link 'ee': <inertial><mass value> = '0': must be > 0"):
        check_urdf(massless, checks=URDFChecks(allow_massless=False))


@pytest.mark.parametrize("rtol", [-1e-6, 1.0, float("nan")])
def test_bad_tolerance(rtol):
    with pytest.raises(RobotModelError, match="inertia_rtol"):
        URDFChecks(inertia_rtol=rtol)


@pytest.mark.parametrize("name", sorted(REGISTRY) + [f"planar_{n}r" for n in range(2, 11)])
def test_every_registry_arm_passes(name, capfd):
    load_robot(name)
    assert capfd.readouterr().err == ""


def test_registry_urdfs_pass_with_zero_tolerance():
    """The tolerance is not what lets the real arms through."""
    for name, spec in REGISTRY.items():
        check_urdf(spec.path().read_text(), str(spec.path()), URDFChecks(inertia_rtol=0.0))


def test_from_urdf_takes_the_checks(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(bundled_urdf().read_text().replace('<link name="ee">', '<link name="ee"><inertial>'
                    '<mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>'))
    assert Robot.from_urdf(path).nv == 3
    with pytest.raises(RobotModelError, match="link 'ee'"):
        Robot.from_urdf(path, checks=URDFChecks(allow_massless=False))
