"""URDFs of n-link planar arms, so that the method can be studied as n grows.

The generated arms follow the conventions of the bundled ``pdsc/model/urdf/planar_3r.urdf``
(the paper's Table 1 arm): the arm moves in the world x-z plane, every joint axis
points along -y (a positive angle turns a link from +x towards +z), so Pinocchio's
gravity (0, 0, -9.81) acts in the plane of motion; angles are relative, q = 0
stretches the arm along +x, and a fixed frame ``ee`` sits at the tip of the last
link. Inertias are about each link's centre of mass: Iyy (normal to the plane) is
the planar inertia I, Izz = I, and Ixx (about the link's own axis) is small, as for
a thin rod; only Iyy enters the planar dynamics. Visuals are cylinders and
spheres, no meshes.

The XML is built as a ``yourdfpy`` model, checked with yourdfpy's validation,
then loaded back into Pinocchio and compared with the parameters before it is
handed out. This module makes URDF text only; :func:`pdsc.model.robot.planar_arm_robot`
turns it into a :class:`pdsc.model.robot.Robot` (so the generator does not import the
robot, and the robot imports the generator only when an arm is generated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yourdfpy
from lxml import etree

from pdsc.errors import RobotModelError
from pdsc.util.files import write_text

#: The range of link counts the generator accepts.
MIN_LINKS, MAX_LINKS = 2, 10

#: Table 1 of the paper, links 1, 2, 3: mass (kg), length (m), COM distance from the joint (m),
#: inertia about the COM normal to the plane (kg m^2).
PAPER_LINKS = ((1.0, 0.5, 0.25, 0.10), (1.0, 0.5, 0.25, 0.10), (0.5, 0.3, 0.15, 0.05))

#: Ixx / I when the axial inertias are not given; 0.01 is the bundled arm's choice.
AXIAL_INERTIA_RATIO = 0.01

_LINK_COLOURS = ((0.20, 0.45, 0.80, 1.0), (0.90, 0.55, 0.15, 1.0), (0.25, 0.70, 0.35, 1.0))
_PER_LINK = ("masses", "lengths", "com_distances", "inertias", "axial_inertias", "lower_limits", "upper_limits")


@dataclass(frozen=True)
class PlanarArmParameters:
    """Link and joint parameters of an n-link planar arm (n = 2..10).

    Per-link sequences are indexed from the base (link 1 is driven by joint 1).

    Parameters
    ----------
    masses : sequence of float
        Link masses (kg), > 0.
    lengths : sequence of float
        Joint-to-joint lengths (m), > 0; the last one is the distance to ``ee``.
    com_distances : sequence of float
        Distance of each link's centre of mass from its joint, along the link, in [0, length].
    inertias : sequence of float
        Inertia about the centre of mass normal to the plane (Iyy = Izz), > 0.
    axial_inertias : sequence of float, optional
        Ixx, about the link's own axis; default ``AXIAL_INERTIA_RATIO * inertias``.
        Must satisfy the triangle inequality 0 < Ixx <= Iyy + Izz.
    lower_limits, upper_limits : float or sequence of float
        Joint angle limits (rad), one value for every joint or one per joint.
    effort_limit, velocity_limit : float
        The URDF's <limit> effort (N m) and velocity (rad/s), every joint.
    visual_radius : float
        Radius of the link cylinders and of the ``ee`` sphere (m); the joint
        markers are 1.75 times wider.

    Raises
    ------
    RobotModelError
        If n is outside 2..10, the sequences differ in length, or a value is
        out of range; the message names the link and the value.
    """

    masses: tuple[float, ...]
    lengths: tuple[float, ...]
    com_distances: tuple[float, ...]
    inertias: tuple[float, ...]
    axial_inertias: tuple[float, ...] | None = None
    lower_limits: float | tuple[float, ...] = -3.14159265
    upper_limits: float | tuple[float, ...] = 3.14159265
    effort_limit: float = 1000.0
    velocity_limit: float = 50.0
    visual_radius: float = 0.02

    def __post_init__(self):
        n = len(self.masses)
        if not MIN_LINKS <= n <= MAX_LINKS:
            raise RobotModelError(f"a planar arm needs {MIN_LINKS}..{MAX_LINKS} links, got {n}")
        # Normalise to tuples of floats so that equal parameters compare (and hash) equal.
        if self.axial_inertias is None:
            object.__setattr__(self, "axial_inertias", tuple(AXIAL_INERTIA_RATIO * i for i in self.inertias))
        for name in ("lower_limits", "upper_limits"):
            if np.ndim(getattr(self, name)) == 0:
                object.__setattr__(self, name, (getattr(self, name),) * n)
        for name in _PER_LINK:
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != n:
                raise RobotModelError(f"{name} has {len(values)} values for {n} links (masses has {n})")
            object.__setattr__(self, name, values)
        self._check()

    def _check(self):
        for i in range(self.n):
            link = f"link {i + 1}"
            m, l, c, I, Ixx = (self.masses[i], self.lengths[i], self.com_distances[i], self.inertias[i],
                               self.axial_inertias[i])
            for name, value in (("mass", m), ("length", l), ("inertia", I), ("axial inertia Ixx", Ixx)):
                if not (math.isfinite(value) and value > 0):
                    raise RobotModelError(f"{link}: {name} must be finite and > 0, got {value!r}")
            if not 0 <= c <= l:
                raise RobotModelError(
                    f"{link}: the centre of mass at {c!r} m from the joint is outside the link (length {l!r} m)")
            # With Iyy = Izz = I the three triangle inequalities reduce to Ixx <= 2 I.
            if Ixx > 2 * I:
                raise RobotModelError(
                    f"{link}: inertia (Ixx, Iyy, Izz) = ({Ixx!r}, {I!r}, {I!r}) violates the triangle "
                    f"inequality Ixx <= Iyy + Izz")
            lo, hi = self.lower_limits[i], self.upper_limits[i]
            if not lo < hi:
                raise RobotModelError(f"joint {i + 1}: lower limit {lo!r} is not below upper limit {hi!r}")
        for name in ("effort_limit", "velocity_limit", "visual_radius"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise RobotModelError(f"{name} must be finite and > 0, got {value!r}")

    @property
    def n(self) -> int:
        """Number of links (= joints)."""
        return len(self.masses)

    @classmethod
    def paper(cls, n: int = 3, rule: str = "scaled", **overrides) -> "PlanarArmParameters":
        """The paper's Table 1 arm for n = 3, extended to n links by ``rule``.

        Both rules give Table 1 exactly for n = 3.

        Parameters
        ----------
        n : int
            Number of links, 2..10.
        rule : {"scaled", "repeat"}
            **[reading]** (``docs/readings.md#n-link-arms``) The paper has only
            n = 3. ``"repeat"``: links 1..n-1
            are the paper's link 1 (= link 2), link n its link 3; the reach grows
            by 0.5 m a link. ``"scaled"`` (default): the same sequence, with all
            lengths and COM distances scaled so that the reach stays the paper's
            1.3 m and all masses so that the total stays 2.5 kg, and each
            inertia scaled by (mass factor) * (length factor)^2 so that every
            link keeps the paper's I / (m l^2); the paper's contours then stay
            inside the workspace for every n.
        **overrides
            Other fields of :class:`PlanarArmParameters` (limits, visual radius).
        """
        if not isinstance(n, (int, np.integer)) or not MIN_LINKS <= n <= MAX_LINKS:
            raise RobotModelError(f"a planar arm needs {MIN_LINKS}..{MAX_LINKS} links, got {n!r}")
        links = [PAPER_LINKS[0]] * (n - 1) + [PAPER_LINKS[2]]
        m, l, c, I = (np.array(col) for col in zip(*links))
        if rule == "scaled":
            sm = sum(link[0] for link in PAPER_LINKS) / m.sum()
            sl = sum(link[1] for link in PAPER_LINKS) / l.sum()
            m, l, c, I = m * sm, l * sl, c * sl, I * sm * sl**2
        elif rule != "repeat":
            raise RobotModelError(f"unknown rule {rule!r} for extending the paper's arm; use 'scaled' or 'repeat'")
        return cls(tuple(m), tuple(l), tuple(c), tuple(I), **overrides)


# ------------------------------------------------------------------ building
def _origin(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = pin.rpy.rpyToMatrix(*rpy)
    pose[:3, 3] = xyz
    return pose


def _yourdfpy_model(params: PlanarArmParameters, name: str) -> yourdfpy.URDF:
    r = params.visual_radius
    along_x = (0.0, np.pi / 2, 0.0)  # a cylinder's axis is its z: turn it onto the link (+x)
    along_y = (np.pi / 2, 0.0, 0.0)  # ... or onto the joint axis
    dark = yourdfpy.Material("joint_dark", yourdfpy.Color(np.array([0.15, 0.15, 0.15, 1.0])))
    grey = yourdfpy.Material("base_grey", yourdfpy.Color(np.array([0.35, 0.35, 0.38, 1.0])))
    colours = [yourdfpy.Material(f"link_{k}", yourdfpy.Color(np.array(rgba))) for k, rgba in enumerate(_LINK_COLOURS)]

    def visual(geometry, origin, material):
        # Refer to the robot-level material by name, as the bundled URDF does.
        return yourdfpy.Visual(geometry=geometry, origin=origin, material=yourdfpy.Material(material.name))

    base = yourdfpy.Geometry(box=yourdfpy.Box(np.array([6 * r, 6 * r, 5 * r])))
    links = [yourdfpy.Link("base_link", visuals=[visual(base, _origin((0, 0, -2.5 * r)), grey)])]
    joints = []
    for i in range(params.n):
        l, c = params.lengths[i], params.com_distances[i]
        links.append(yourdfpy.Link(
            f"link{i + 1}",
            inertial=yourdfpy.Inertial(
                origin=_origin((c, 0.0, 0.0)), mass=params.masses[i],
                inertia=np.diag([params.axial_inertias[i], params.inertias[i], params.inertias[i]])),
            visuals=[
                visual(yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(r, l)), _origin((l / 2, 0, 0), along_x),
                       colours[i % len(colours)]),
                visual(yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(1.75 * r, 3 * r)), _origin(rpy=along_y), dark),
            ]))
        joints.append(yourdfpy.Joint(
            f"joint{i + 1}", "revolute", "base_link" if i == 0 else f"link{i}", f"link{i + 1}",
            origin=_origin((params.lengths[i - 1] if i else 0.0, 0.0, 0.0)), axis=np.array([0.0, -1.0, 0.0]),
            limit=yourdfpy.Limit(effort=params.effort_limit, velocity=params.velocity_limit,
                                 lower=params.lower_limits[i], upper=params.upper_limits[i])))
    links.append(yourdfpy.Link("ee", visuals=[visual(yourdfpy.Geometry(sphere=yourdfpy.Sphere(r)), _origin(), dark)]))
    joints.append(yourdfpy.Joint("ee_joint", "fixed", f"link{params.n}", "ee",
                                 origin=_origin((params.lengths[-1], 0.0, 0.0))))
    robot = yourdfpy.Robot(name, links=links, joints=joints, materials=[grey, dark, *colours])
    return yourdfpy.URDF(robot, build_scene_graph=False, load_meshes=False)


def _header(params: PlanarArmParameters) -> str:
    rows = "\n".join(
        f"    link {i + 1}: m = {params.masses[i]:.6g} kg, l = {params.lengths[i]:.6g} m, "
        f"com = {params.com_distances[i]:.6g} m, I = {params.inertias[i]:.6g} kg m^2"
        for i in range(params.n))
    return (f"\n  A {params.n}-link planar arm generated by pdsc.model.urdf_gen.\n\n"
            "  The arm moves in the world x-z plane: joint axes point along -y, so a positive angle\n"
            "  turns a link from +x towards +z, and gravity (0, 0, -9.81) acts in the plane of motion.\n"
            "  Angles are relative; q = 0 stretches the arm along +x; frame \"ee\" is at the tip.\n"
            "  Inertias are about each link's centre of mass (Iyy = Izz = I, Ixx small).\n\n"
            f"{rows}\n")


def _check_loaded(model: pin.Model, params: PlanarArmParameters):
    """The model Pinocchio builds from the XML must be the one the parameters describe."""
    names = list(model.names)[1:]
    if model.nv != params.n or names != [f"joint{i + 1}" for i in range(params.n)]:
        raise RobotModelError(f"generated URDF loads with joints {names}, expected {params.n} joints")
    for i in range(params.n):
        inertia = model.inertias[i + 1]
        expected = np.diag([params.axial_inertias[i], params.inertias[i], params.inertias[i]])
        # Pinocchio rounds the rotational inertia in its last bits; 1e-12 still catches a lost digit.
        if not (np.isclose(inertia.mass, params.masses[i], rtol=1e-12, atol=0)
                and np.allclose(inertia.lever, [params.com_distances[i], 0, 0], rtol=0, atol=1e-12 * params.lengths[i])
                and np.allclose(inertia.inertia, expected, rtol=0, atol=1e-12 * params.inertias[i])):
            raise RobotModelError(f"link {i + 1}: the generated URDF does not reproduce the inertial parameters")
        principal = np.linalg.eigvalsh(inertia.inertia)
        if principal.min() <= 0 or 2 * principal.max() > principal.sum() * (1 + 1e-12):
            raise RobotModelError(f"link {i + 1}: principal inertias {principal} violate the triangle inequality")


def planar_arm_urdf(params: PlanarArmParameters, name: str | None = None) -> str:
    """URDF text of the planar arm described by ``params`` (default name ``planar_<n>r``).

    Raises
    ------
    RobotModelError
        If yourdfpy's validation fails or the model Pinocchio loads from the text
        differs from ``params``.
    """
    name = name or f"planar_{params.n}r"
    urdf = _yourdfpy_model(params, name)
    if not urdf.validate():
        raise RobotModelError(f"{name}: yourdfpy rejects the generated URDF: {'; '.join(map(str, urdf.errors))}")
    root = urdf.write_xml().getroot()
    root.insert(0, etree.Comment(_header(params)))
    xml = etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="utf-8").decode()
    _check_loaded(pin.buildModelFromXML(xml), params)
    return xml


def write_planar_arm_urdf(params: PlanarArmParameters, path, name: str | None = None) -> Path:
    """Write the URDF of :func:`planar_arm_urdf` to ``path``, whole or not at all; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, planar_arm_urdf(params, name))


__all__ = ["MAX_LINKS", "MIN_LINKS", "PAPER_LINKS", "AXIAL_INERTIA_RATIO", "PlanarArmParameters",
           "planar_arm_urdf", "write_planar_arm_urdf"]
