"""URDF -> Pinocchio robot: loading, validation and the master/slave split.

The method of Ouyang & Pano needs a fixed-base serial chain of 1-DOF revolute
joints (bounded or continuous). :class:`Robot` loads any URDF (a path or an XML
string), checks that it is such a chain, resolves its visual geometry
(``package://`` included, with the folders of the installed
``example-robot-data`` wheel), picks the end-effector frame and the master joint.

Joint *angles* ``theta`` (size ``nv``) are the coordinates the rest of pdsc works
in; the Pinocchio configuration is ``q = pin.integrate(model, q0, theta)`` with
``q0`` the neutral configuration, which is right for revolute joints (nq = nv)
and for continuous ones (nq = 2, nv = 1) alike.
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from pdsc.errors import RobotModelError
from pdsc.model.urdf_check import URDFChecks, check_urdf, parse_quietly

__all__ = [
    "model_text",
    "REVOLUTE_JOINTS",
    "BUNDLED_URDF_DIR",
    "bundled_urdf",
    "example_robot_data_share",
    "example_robot_data_urdf",
    "RobotSpec",
    "REGISTRY",
    "PLANAR_NAME",
    "urdf_file",
    "Robot",
    "load_robot",
    "planar_arm_robot",
]

#: Pinocchio joint models that are 1-DOF revolute joints.
REVOLUTE_JOINTS = {
    "JointModelRX",
    "JointModelRY",
    "JointModelRZ",
    "JointModelRevoluteUnaligned",
    "JointModelRUBX",
    "JointModelRUBY",
    "JointModelRUBZ",
    "JointModelRevoluteUnboundedUnaligned",
}

# The bundled URDFs are package data (pdsc/model/urdf/), in a checkout and in a wheel alike.
BUNDLED_URDF_DIR = Path(__file__).resolve().parent / "urdf"


def bundled_urdf(name: str = "planar_3r") -> Path:
    """Path of a URDF shipped with pdsc (``pdsc/model/urdf/<name>.urdf``)."""
    path = BUNDLED_URDF_DIR / f"{name}.urdf"
    if not path.is_file():
        raise RobotModelError(f"no bundled URDF named {name!r} (looked for {path})")
    return path


@functools.lru_cache(maxsize=1)
def example_robot_data_share() -> Path:
    """The ``share`` folder of the installed ``example-robot-data`` wheel.

    Its URDFs name meshes as ``package://example-robot-data/robots/...``, so this
    folder is the package directory to pass to the URDF parser. Version 6 has no
    Python loader, hence the lookup through the distribution's file list.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise RobotModelError("the example-robot-data package is not installed") from exc
    for f in dist.files or ():
        parts = Path(str(f)).parts
        if "example-robot-data" in parts and "robots" in parts:
            full = Path(dist.locate_file(f))
            idx = len(parts) - 1 - parts[::-1].index("example-robot-data")
            return full.parents[len(parts) - 1 - idx]
    raise RobotModelError("example-robot-data is installed but its robots/ folder was not found")


def example_robot_data_urdf(relative: str) -> Path:
    """Path of a URDF of example-robot-data, e.g. ``"ur_description/urdf/ur5_robot.urdf"``."""
    path = example_robot_data_share() / "example-robot-data" / "robots" / relative
    if not path.is_file():
        raise RobotModelError(f"example-robot-data has no file {relative!r} (looked for {path})")
    return path


@dataclass(frozen=True)
class RobotSpec:
    """How to build a named arm of the registry (see :data:`REGISTRY`)."""

    urdf: str
    """Bundled name (``bundled:NAME``) or a path relative to example-robot-data's robots/."""
    ee_frame: str | None = None
    locked_joints: tuple[str, ...] = ()
    description: str = ""

    def path(self) -> Path:
        if self.urdf.startswith("bundled:"):
            return bundled_urdf(self.urdf.split(":", 1)[1])
        return example_robot_data_urdf(self.urdf)


#: Named arms. ``panda`` is reduced to its 7 arm joints (the fingers branch the tree).
REGISTRY: dict[str, RobotSpec] = {
    "planar_3r": RobotSpec("bundled:planar_3r", "ee", description="the paper's 3R arm, Table 1"),
    "ur3": RobotSpec("ur_description/urdf/ur3_robot.urdf", "tool0", description="UR3, 6 DOF"),
    "ur5": RobotSpec("ur_description/urdf/ur5_robot.urdf", "tool0", description="UR5, 6 DOF"),
    "ur10": RobotSpec("ur_description/urdf/ur10_robot.urdf", "tool0", description="UR10, 6 DOF"),
    "panda": RobotSpec(
        "panda_description/urdf/panda.urdf",
        "panda_hand",
        ("panda_finger_joint1", "panda_finger_joint2"),
        "Franka Panda, its 7 arm joints",
    ),
    "xarm7": RobotSpec("xarm_description/urdf/xarm7.urdf", None, description="xArm 7, 7 DOF"),
    "double_pendulum": RobotSpec(
        "double_pendulum_description/urdf/double_pendulum.urdf",
        None,
        description="2-DOF double pendulum (a 2R arm)",
    ),
    "double_pendulum_continuous": RobotSpec(
        "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
        None,
        description="2-DOF double pendulum with continuous joints (nq = 4, nv = 2)",
    ),
    "twodofs": RobotSpec("asr_twodof_description/urdf/TwoDofs.urdf", "Tip",
                         description="ASR 2-DOF planar arm (horizontal plane), tip frame"),
    # Its jaw joint cannot be locked: Pinocchio's reduction trips over the joint and the
    # body both named "gripper". The jaw stays the chain's 6th joint.
    "so100": RobotSpec("so_arm_description/urdf/so100.urdf", "jaw",
                       description="SO-ARM100, 5 arm joints and the jaw (6 joints)"),
    "kinova": RobotSpec("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
                        description="Kinova Jaco j2s6s200, 6 DOF, continuous joints 1, 4, 6 (nq = 9, nv = 6)"),
}

#: ``planar_<N>r`` (N = 2..10, not in :data:`REGISTRY`) names an arm of :mod:`pdsc.model.urdf_gen`.
PLANAR_NAME = re.compile(r"planar_(\d+)r")


class Robot:
    """A fixed-base serial revolute arm loaded into Pinocchio.

    Parameters
    ----------
    model : pinocchio.Model
    visual_model : pinocchio.GeometryModel, callable or None
        A callable returning it is called on first use of :attr:`visual_model`
        (:meth:`from_urdf` passes one: meshes such as the UR5's and the panda's are slow to
        load, and only the viewer draws them). Not pickled: an arm sent to another
        process arrives without it (None).
    ee_frame : str, optional
        Name of the end-effector frame; default: the last body frame of the chain.
    master : int or str, optional
        The master joint, as an index into the velocity vector (0-based) or a joint
        name; default 0, the first actuated joint (the paper's choice).
    source : str
        Where the model came from (for messages and metadata).
    name : str, optional

    Raises
    ------
    RobotModelError
        If the chain branches, has a joint that is not 1-DOF revolute, or the
        end-effector frame or the master does not exist.
    """

    #: The joints of the source locked at their neutral value (set by the loaders).
    locked_joints: tuple = ()

    def __init__(self, model, visual_model=None, ee_frame=None, master=0, source="<model>", name=None,
                 package_dirs=()):
        self.model = model
        self.data = model.createData()
        self._visual = visual_model
        self.source = str(source)
        self.name = name or model.name
        self.package_dirs = tuple(str(p) for p in package_dirs)
        self._validate_chain()
        self.ee_frame = self._resolve_ee_frame(ee_frame)
        self.ee_frame_id = model.getFrameId(self.ee_frame)
        self.master = self._resolve_master(master)
        self.slaves = np.array([i for i in range(model.nv) if i != self.master], dtype=int)
        self.q0 = pin.neutral(model)

    @property
    def visual_model(self):
        """The visual geometry (pinocchio.GeometryModel), loaded on first use; None without one."""
        if callable(self._visual):
            self._visual = self._visual()
        return self._visual

    @visual_model.setter
    def visual_model(self, value):
        self._visual = value

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_urdf(cls, path, ee_frame=None, master=0, package_dirs=None, locked_joints=(), name=None,
                  checks=URDFChecks()):
        """Load a URDF file.

        Parameters
        ----------
        path : str or Path
        ee_frame, master : see :class:`Robot`.
        package_dirs : list of str, optional
            Folders to resolve ``package://`` mesh names; the file's own folder, its
            parents and example-robot-data's share folder are always searched.
        locked_joints : sequence of str
            Joints to lock at their neutral value (e.g. a gripper's fingers), with
            ``pin.buildReducedModel``.
        checks : URDFChecks
            Tolerances of the physical validation of the XML (:func:`pdsc.model.urdf_check.check_urdf`),
            made before Pinocchio reads the file.

        Raises
        ------
        RobotModelError
            For a file that is missing, malformed, physically invalid, or that urdfdom
            complains about, and for every reason of :class:`Robot`.
        """
        path = Path(path)
        if not path.is_file():
            raise RobotModelError(f"URDF file not found: {path}")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise RobotModelError(f"{path}: cannot read the URDF: {exc}") from None
        check_urdf(text, str(path), checks)
        return cls._build(text, str(path), ee_frame, master, cls._package_dirs(path, package_dirs),
                          locked_joints, name)

    @classmethod
    def from_xml(cls, xml, ee_frame=None, master=0, package_dirs=None, locked_joints=(), name=None,
                 checks=URDFChecks()):
        """Load a URDF given as an XML string (see :meth:`from_urdf`)."""
        check_urdf(xml, "<URDF string>", checks)
        return cls._build(xml, "<URDF string>", ee_frame, master, cls._package_dirs(None, package_dirs),
                          locked_joints, name)

    @classmethod
    def from_name(cls, name, master=0, ee_frame=None, locked_joints=()):
        """A named arm of :data:`REGISTRY` (``planar_3r``, ``ur5``, ``panda``, ...), with
        ``locked_joints`` locked beside the registry's own."""
        if name not in REGISTRY:
            raise RobotModelError(f"unknown robot {name!r}; known: {', '.join(sorted(REGISTRY))}")
        spec = REGISTRY[name]
        locked = tuple(dict.fromkeys((*spec.locked_joints, *locked_joints)))
        return cls.from_urdf(spec.path(), ee_frame=ee_frame or spec.ee_frame,
                             master=master, locked_joints=locked, name=name)

    @classmethod
    def from_model(cls, model, visual_model=None, ee_frame=None, master=0, locked_joints=(), name=None):
        """An arm from a Pinocchio model the caller built (e.g. ``pin.buildModelFromUrdf``).

        Parameters
        ----------
        model : pinocchio.Model, pinocchio.RobotWrapper or (Model, GeometryModel)
            A ``RobotWrapper`` brings its visual model; so does the pair. The model
            is used as it is (not copied): it is the one the compiled engine receives.
        visual_model : pinocchio.GeometryModel, optional
        ee_frame, master : see :class:`Robot`.
        locked_joints : sequence of str
            Joints locked at their neutral value (a reduced model, with its reduced geometry).
        name : str, optional
            Default the model's name.
        """
        if isinstance(model, tuple) and len(model) == 2:
            model, visual_model = model
        elif hasattr(model, "model") and isinstance(getattr(model, "model"), pin.Model):
            wrapper = model
            model, visual_model = wrapper.model, visual_model or getattr(wrapper, "visual_model", None)
        if not isinstance(model, pin.Model):
            raise RobotModelError(f"an arm is a registry name, a URDF path, a pinocchio.Model or a RobotWrapper; "
                                  f"got {type(model).__name__}")
        source = f"<pinocchio.Model {model.name!r}>"
        if locked_joints:
            missing = [j for j in locked_joints if not model.existJointName(j)]
            if missing:
                raise RobotModelError(f"{source}: joints to lock not found: {', '.join(missing)}")
            ids = [model.getJointId(j) for j in locked_joints]
            if visual_model is not None:
                model, visual_model = pin.buildReducedModel(model, visual_model, ids, pin.neutral(model))
            else:
                model = pin.buildReducedModel(model, ids, pin.neutral(model))
        robot = cls(model, visual_model, ee_frame, master, source, name)
        robot.locked_joints = tuple(locked_joints)
        return robot

    @staticmethod
    def _package_dirs(path, extra):
        dirs = [str(p) for p in (extra or ())]
        if path is not None:
            dirs += [str(p) for p in Path(path).resolve().parents]
        try:
            dirs.append(str(example_robot_data_share()))
        except RobotModelError:
            pass
        return dirs

    @classmethod
    def _build(cls, text, source, ee_frame, master, package_dirs, locked_joints, name):
        full = parse_quietly(lambda: pin.buildModelFromXML(text), source, "Pinocchio could not parse the URDF")
        model, ids = full, []
        if locked_joints:
            missing = [j for j in locked_joints if not full.existJointName(j)]
            if missing:
                raise RobotModelError(f"{source}: joints to lock not found: {', '.join(missing)}")
            ids = [full.getJointId(j) for j in locked_joints]
            model = pin.buildReducedModel(full, ids, pin.neutral(full))
        model.name = name or model.name

        def visual():
            geometry = parse_quietly(lambda: pin.buildGeomFromUrdfString(full, text, pin.GeometryType.VISUAL,
                                                                         package_dirs=package_dirs),
                                     source, "could not load the visual geometry")
            return pin.buildReducedModel(full, geometry, ids, pin.neutral(full))[1] if ids else geometry
        robot = cls(model, visual, ee_frame, master, source, name, package_dirs)
        robot.locked_joints = tuple(locked_joints)
        return robot

    # ------------------------------------------------------------------ checks
    def _validate_chain(self):
        m = self.model
        if m.njoints < 2:
            raise RobotModelError(f"{self.source}: the model has no actuated joint")
        # Branching first: a gripper's fingers are both prismatic and a branch, and the
        # branch is the more useful message.
        for j in range(1, m.njoints):
            if m.parents[j] != j - 1:
                children = [m.names[k] for k in range(1, m.njoints) if m.parents[k] == m.parents[j]]
                raise RobotModelError(
                    f"{self.source}: the kinematic tree branches at {m.names[m.parents[j]]!r} "
                    f"(children {', '.join(children)}); the method needs a serial chain "
                    "(lock the extra joints, e.g. a gripper's fingers)")
        for j in range(1, m.njoints):
            kind = m.joints[j].shortname()
            if kind not in REVOLUTE_JOINTS:
                raise RobotModelError(
                    f"{self.source}: joint {m.names[j]!r} is {kind}; the method needs a serial chain of "
                    "1-DOF revolute joints (lock or remove prismatic, floating and multi-DOF joints)")
        if m.njoints < 3:
            raise RobotModelError(
                f"{self.source}: the arm has one joint ({m.names[1]!r}); the method synchronizes slave joints to "
                "a master joint, so it needs at least two (a master and at least one slave)")

    def _resolve_ee_frame(self, ee_frame):
        m = self.model
        if ee_frame is None:
            bodies = [f for f in m.frames if f.type == pin.FrameType.BODY]
            return bodies[-1].name
        # getFrameId returns nframes for an unknown name instead of raising.
        if not m.existFrame(ee_frame):
            names = [f.name for f in m.frames if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)]
            raise RobotModelError(
                f"{self.source}: end-effector frame {ee_frame!r} does not exist; body frames: {', '.join(names)}")
        return ee_frame

    def _resolve_master(self, master):
        names = self.joint_names
        if isinstance(master, str):
            if master not in names:
                raise RobotModelError(f"{self.source}: master joint {master!r} not found; joints: {', '.join(names)}")
            return names.index(master)
        master = int(master)
        if not 0 <= master < self.model.nv:
            raise RobotModelError(
                f"{self.source}: master index {master} is out of range for {self.model.nv} joints (0..{self.model.nv - 1})")
        return master

    # ------------------------------------------------------------------ accessors
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def n_slaves(self) -> int:
        return self.model.nv - 1

    @property
    def joint_names(self) -> list[str]:
        return list(self.model.names)[1:]

    def configuration(self, theta):
        """Pinocchio configuration (size nq) of joint angles ``theta`` (size nv)."""
        return pin.integrate(self.model, self.q0, np.asarray(theta, dtype=float))

    def angles(self, q):
        """Joint angles (size nv) of a configuration; continuous joints wrap to (-pi, pi]."""
        return pin.difference(self.model, self.q0, np.asarray(q, dtype=float))

    @property
    def angle_limits(self):
        """Lower and upper angle limits (size nv); +-inf for continuous joints.

        A revolute joint whose URDF limits leave no range (``lower >= upper``; URDF's
        default is 0, 0, and CAD exports such as example-robot-data's double pendulum
        write ``lower="0" upper="0"``) is read as unlimited, +-inf.
        """
        lo = np.full(self.nv, -np.inf)
        hi = np.full(self.nv, np.inf)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq == 1 and self.model.lowerPositionLimit[jm.idx_q] < self.model.upperPositionLimit[jm.idx_q]:
                lo[jm.idx_v] = self.model.lowerPositionLimit[jm.idx_q]
                hi[jm.idx_v] = self.model.upperPositionLimit[jm.idx_q]
        return lo, hi

    def random_angles(self, rng, spread=np.pi):
        """Random joint angles within the limits (capped at +-spread)."""
        lo, hi = self.angle_limits
        lo = np.maximum(lo, -spread)
        hi = np.minimum(hi, spread)
        return rng.uniform(lo, hi)

    def __getstate__(self):
        # A pickled arm (sent to a worker process) carries its kinematic and dynamic model
        # but no visual geometry: meshes such as the UR5's would make every run sent to a
        # worker over a hundred megabytes, and only the viewer, in the parent, draws them.
        state = self.__dict__.copy()
        state["_visual"] = None
        del state["data"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.data = self.model.createData()

    def copy(self):
        """An independent copy (own Data) for use in another thread or process."""
        return self.with_model(self.model.copy())

    def with_model(self, model, source=None):
        """This arm with another dynamic model of the same chain (a model-error plant, a copy).

        The visual geometry is shared and stays unloaded until used: a sweep worker that
        builds payload plants never reads the meshes.
        """
        robot = Robot(model, self._visual, self.ee_frame, self.master, self.source if source is None else source,
                      self.name, self.package_dirs)
        robot.locked_joints = self.locked_joints
        return robot

    def __repr__(self):
        return (f"Robot({self.name!r}, nv={self.nv}, master={self.joint_names[self.master]!r}, "
                f"ee_frame={self.ee_frame!r}, source={self.source!r})")


def load_robot(urdf=None, ee_frame=None, master=0, locked_joints=()) -> Robot:
    """A robot from a registry name, a URDF path, a Pinocchio model, or (default) the bundled 3R arm.

    ``planar_<N>r`` with N = 2..10 other than the registry's ``planar_3r`` is the
    N-link planar arm of :func:`pdsc.model.urdf_gen.planar_arm_urdf` with the paper's link
    parameters (rule ``"scaled"``, the paper's reach and mass); its generated
    3-link arm has the bundled arm's dynamics.

    Parameters
    ----------
    urdf : str, Path, pinocchio.Model, pinocchio.RobotWrapper, (Model, GeometryModel) or None
        What to load (see :meth:`Robot.from_model` for the models).
    ee_frame, master : see :class:`Robot`.
    locked_joints : sequence of str
        Joints locked at their neutral value (``pin.buildReducedModel``), added to
        the registry's own (the panda's fingers).
    """
    locked_joints = tuple(locked_joints or ())
    if urdf is not None and not isinstance(urdf, (str, os.PathLike)):
        return Robot.from_model(urdf, ee_frame=ee_frame, master=master, locked_joints=locked_joints)
    if urdf is None:
        urdf = "planar_3r"
    if str(urdf) in REGISTRY:
        return Robot.from_name(str(urdf), master=master, ee_frame=ee_frame, locked_joints=locked_joints)
    match = PLANAR_NAME.fullmatch(str(urdf))
    if match and not os.path.exists(urdf):
        from pdsc.model.urdf_gen import PlanarArmParameters
        return planar_arm_robot(PlanarArmParameters.paper(int(match.group(1))), str(urdf), master,
                                 ee_frame or "ee", locked_joints)
    if not os.path.exists(urdf):
        raise RobotModelError(f"URDF file not found: {urdf} (nor a registry name: {', '.join(sorted(REGISTRY))})")
    return Robot.from_urdf(urdf, ee_frame=ee_frame, master=master, locked_joints=locked_joints)


def urdf_file(urdf=None) -> Path | None:
    """The file :func:`load_robot` reads for ``urdf`` (a registry name, a path, or None: the
    bundled 3R arm); None for a generated ``planar_<N>r`` arm, which is read from no file."""
    if urdf is None:
        return REGISTRY["planar_3r"].path()
    if str(urdf) in REGISTRY:
        return REGISTRY[str(urdf)].path()
    if PLANAR_NAME.fullmatch(str(urdf)) and not os.path.exists(urdf):
        return None
    return Path(urdf)


def planar_arm_robot(params, name=None, master=0, ee_frame="ee", locked_joints=()) -> Robot:
    """The planar arm of :func:`pdsc.model.urdf_gen.planar_arm_urdf` as a :class:`Robot`.

    Parameters
    ----------
    params : pdsc.model.urdf_gen.PlanarArmParameters
    name : str, optional
        Default ``planar_<n>r``.
    master, ee_frame : see :class:`Robot`.
    locked_joints : sequence of str
        Joints locked at their neutral value.
    """
    # Imported here: the generator (yourdfpy, lxml) is needed only when an arm is generated.
    from pdsc.model.urdf_gen import planar_arm_urdf
    name = name or f"planar_{params.n}r"
    return Robot.from_xml(planar_arm_urdf(params, name), ee_frame=ee_frame, master=master, name=name,
                          locked_joints=locked_joints)


_TEXTS = {}


def model_text(model) -> str:
    """``model.saveToString()`` (Pinocchio's serialization, from which the compiled module loads the model, src/pdsc/model/robot.hpp), kept per model.

    A sweep hands the same model to the compiled module for every run, and serializing
    it costs far more than comparing it with a copy kept beside its text, so the text
    is kept. A model changed in place does not equal its copy and is serialized again.
    """
    kept = _TEXTS.get(id(model))
    if kept is not None and kept[0] == model:
        return kept[1]
    text = model.saveToString()
    if len(_TEXTS) >= 256:
        _TEXTS.pop(next(iter(_TEXTS)))
    _TEXTS[id(model)] = (pin.Model(model), text)
    return text
