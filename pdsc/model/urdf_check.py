"""Physical validation of a URDF, on its XML, before Pinocchio reads it.

Pinocchio's URDF parser (urdfdom) accepts files whose numbers are physically
meaningless and, worse, drops what it cannot parse with a message on stderr
and goes on: a link with ``iyy="nan"`` loads with its inertial *removed*. So
:func:`check_urdf` reads the XML first and refuses, with a
:class:`~pdsc.errors.RobotModelError` naming the file, the link or joint, the
attribute and the value:

- every numeric attribute (origins, masses, inertias, axes, limits, dynamics,
  geometry sizes, mesh scales, colours, mimic, calibration, safety controller)
  parses as the right count of finite numbers;
- each ``<inertial>`` has a mass > 0 and an inertia tensor that is positive
  definite and satisfies the triangle inequality of its principal moments
  (``I1 + I2 >= I3``), the check Drake makes
  (``RotationalInertia::CouldBePhysicallyValid``), within :attr:`URDFChecks.inertia_rtol`.
  The six URDF values define a symmetric tensor by construction;
- every joint axis has a non-zero length;
- joint limits have ``lower <= upper`` and ``effort``, ``velocity`` >= 0;
- every link and every joint is named, and named once; each joint's parent and
  child are links of the file.

**Reading: massless links** (``docs/readings.md#massless-links``). URDFs of real arms (example-robot-data's UR, Panda,
Kinova, ASR arms) give frames such as ``tool0`` an ``<inertial>`` with
``mass="0"`` and a zero tensor. Such a link carries nothing and is accepted
(``URDFChecks.allow_massless``); mass 0 with a non-zero tensor, or a negative
mass, is refused.

:func:`capture_stderr` then runs Pinocchio's parse with the process's file
descriptor 2 redirected (urdfdom's console bridge writes there from C++, past
``sys.stderr``): whatever urdfdom says becomes a ``RobotModelError`` instead of
a message on the terminal while the load goes on.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from pdsc.errors import RobotModelError

__all__ = [
    "URDFChecks",
    "NUMERIC_ATTRIBUTES",
    "REQUIRED",
    "POSITIVE_SIZES",
    "check_urdf",
    "capture_stderr",
    "parse_quietly",
]


@dataclass(frozen=True)
class URDFChecks:
    """Tolerances of :func:`check_urdf`.

    Parameters
    ----------
    inertia_rtol : float
        Positive definiteness and the triangle inequality are checked on the
        principal moments ``I1 <= I2 <= I3`` with ``tr = I1 + I2 + I3`` as
        ``I1 >= -inertia_rtol * tr`` and ``I1 + I2 >= I3 - inertia_rtol * tr``
        (a thin rod's ``I1 = 0`` passes: strict definiteness would refuse it).
        The default 1e-6 covers the rounding of URDFs written with six
        significant digits (each moment moves by up to 5e-7 of itself) and
        nothing physical. A non-zero tensor with ``tr <= 0`` is refused.
    allow_massless : bool
        Accept ``mass = 0`` with an all-zero inertia tensor (see the module's
        "Reading").
    """

    inertia_rtol: float = 1e-6
    allow_massless: bool = True

    def __post_init__(self):
        if not (math.isfinite(self.inertia_rtol) and 0 <= self.inertia_rtol < 1):
            raise RobotModelError(f"URDF checks: inertia_rtol must be in [0, 1), got {self.inertia_rtol!r}")


#: Numeric attributes: element tag -> {attribute: count of numbers}. The element's
#: position in the file (under a link or a joint) names it in messages.
NUMERIC_ATTRIBUTES = {
    "origin": {"xyz": 3, "rpy": 3},
    "mass": {"value": 1},
    "inertia": {k: 1 for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")},
    "axis": {"xyz": 3},
    "limit": {"lower": 1, "upper": 1, "effort": 1, "velocity": 1},
    "dynamics": {"damping": 1, "friction": 1},
    "mimic": {"multiplier": 1, "offset": 1},
    "calibration": {"rising": 1, "falling": 1},
    "safety_controller": {"soft_lower_limit": 1, "soft_upper_limit": 1, "k_position": 1, "k_velocity": 1},
    "box": {"size": 3},
    "cylinder": {"radius": 1, "length": 1},
    "sphere": {"radius": 1},
    "capsule": {"radius": 1, "length": 1},
    "mesh": {"scale": 3},
    "color": {"rgba": 4},
}

#: Attributes that must be present (urdfdom refuses or defaults them otherwise).
REQUIRED = {"mass": ("value",), "box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",)}

#: Sizes that must be > 0 (a geometry of zero or negative size).
POSITIVE_SIZES = {("box", "size"), ("cylinder", "radius"), ("cylinder", "length"), ("sphere", "radius"),
                  ("capsule", "radius"), ("capsule", "length")}


_OWNERS = ("link", "joint", "material", "transmission", "gazebo")


def _where(source, path, el, attr):
    """``file: link 'l1': <inertial><inertia iyy>``: the named element holding ``el``, then the path below it."""
    owner, below = "robot", path[1:]
    for i, e in enumerate(path):
        if e.tag in _OWNERS:
            owner, below = f"{e.tag} {e.get('name')!r}", path[i + 1:]
            break
    return f"{source}: {owner}: " + "".join(f"<{e.tag}>" for e in below) + f"<{el.tag} {attr}>"


def _numbers(text, count, where):
    parts = text.split()
    if len(parts) != count:
        raise RobotModelError(f"{where} = {text!r}: expected {count} number{'s' if count > 1 else ''}")
    try:
        # Python's float() also takes "1_000", which no C parser does.
        values = [float(p) if "_" not in p else float("x") for p in parts]
    except ValueError:
        raise RobotModelError(f"{where} = {text!r}: not a number") from None
    if not all(math.isfinite(v) for v in values):
        raise RobotModelError(f"{where} = {text!r}: not finite")
    return values


def _walk(el, path):
    """Depth-first (element, path from the root down to and excluding it)."""
    for child in el:
        yield child, path
        yield from _walk(child, path + [child])


def check_urdf(text: str, source: str = "<URDF string>", checks: URDFChecks = URDFChecks()) -> ET.Element:
    """Check a URDF's XML (see the module docstring); returns its root element.

    Parameters
    ----------
    text : str
        The URDF's XML.
    source : str
        How the file is named in messages (its path).
    checks : URDFChecks

    Raises
    ------
    RobotModelError
        At the first rule broken, naming the file, the link or joint, the
        element and attribute, and the value.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        reason = str(exc).rsplit(": line ", 1)[0]
        raise RobotModelError(f"{source}: malformed XML at line {line}, column {col}: {reason}") from None
    if root.tag != "robot":
        raise RobotModelError(f"{source}: the root element is <{root.tag}>, a URDF needs <robot>")
    for el, path in _walk(root, [root]):
        for attr, count in NUMERIC_ATTRIBUTES.get(el.tag, {}).items():
            value = el.get(attr)
            if value is None:
                if attr in REQUIRED.get(el.tag, ()):
                    raise RobotModelError(f"{_where(source, path, el, attr)}: missing")
                continue
            numbers = _numbers(value, count, _where(source, path, el, attr))
            if (el.tag, attr) in POSITIVE_SIZES and min(numbers) <= 0:
                raise RobotModelError(f"{_where(source, path, el, attr)} = {value!r}: must be > 0")
    _check_names(root, source)
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is not None:
            _check_inertial(inertial, f"{source}: link {link.get('name')!r}", checks)
    for joint in root.findall("joint"):
        _check_joint(joint, f"{source}: joint {joint.get('name')!r}")
    return root


def _check_names(root, source):
    for tag in ("link", "joint"):
        seen = set()
        for i, el in enumerate(root.findall(tag)):
            name = el.get("name")
            if not name:
                raise RobotModelError(f"{source}: {tag} number {i + 1} has no name")
            if name in seen:
                raise RobotModelError(f"{source}: two {tag}s are named {name!r}")
            seen.add(name)
    links = {el.get("name") for el in root.findall("link")}
    for joint in root.findall("joint"):
        for end in ("parent", "child"):
            el = joint.find(end)
            name = None if el is None else el.get("link")
            if name is None:
                raise RobotModelError(f"{source}: joint {joint.get('name')!r}: no <{end} link=...>")
            if name not in links:
                raise RobotModelError(f"{source}: joint {joint.get('name')!r}: <{end} link> = {name!r} "
                                      f"is not a link of the file")


def _check_inertial(inertial, where, checks):
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise RobotModelError(f"{where}: <inertial> has no <mass>")
    mass = float(mass_el.get("value"))
    inertia_el = inertial.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    if inertia_el is None:
        raise RobotModelError(f"{where}: <inertial> has no <inertia>")
    missing = [k for k in keys if inertia_el.get(k) is None]
    if missing:
        raise RobotModelError(f"{where}: <inertial><inertia> lacks {', '.join(missing)}")
    v = {k: float(inertia_el.get(k)) for k in keys}
    tensor = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                       [v["ixz"], v["iyz"], v["izz"]]])
    text = " ".join(f"{k}={inertia_el.get(k)}" for k in keys)
    if mass < 0 or (mass == 0 and not (checks.allow_massless and not tensor.any())):
        detail = "" if mass < 0 or not tensor.any() else " (mass 0 is accepted only with a zero inertia tensor)"
        raise RobotModelError(f"{where}: <inertial><mass value> = {mass_el.get('value')!r}: must be > 0{detail}")
    if not tensor.any():
        return  # a point mass (or a massless frame)
    moments = np.linalg.eigvalsh(tensor)
    trace = float(moments.sum())
    if trace <= 0:
        raise RobotModelError(f"{where}: <inertial><inertia> {text}: not positive definite (trace {trace:g})")
    tol = checks.inertia_rtol * trace
    if moments[0] < -tol:
        raise RobotModelError(f"{where}: <inertial><inertia> {text}: not positive definite (principal moments "
                              f"{', '.join(f'{m:.6g}' for m in moments)})")
    if moments[0] + moments[1] < moments[2] - tol:
        raise RobotModelError(
            f"{where}: <inertial><inertia> {text}: principal moments {', '.join(f'{m:.6g}' for m in moments)} "
            f"break the triangle inequality I1 + I2 >= I3 by {moments[2] - moments[0] - moments[1]:.3g} "
            f"(tolerance {checks.inertia_rtol:g} x trace)")


def _check_joint(joint, where):
    kind = joint.get("type")
    axis = joint.find("axis")
    if axis is not None and axis.get("xyz") is not None:
        xyz = np.array([float(x) for x in axis.get("xyz").split()])
        if kind != "fixed" and np.linalg.norm(xyz) == 0:
            raise RobotModelError(f"{where}: <axis xyz> = {axis.get('xyz')!r}: the axis has zero length")
    limit = joint.find("limit")
    if limit is None:
        return
    for attr in ("effort", "velocity"):
        if limit.get(attr) is not None and float(limit.get(attr)) < 0:
            raise RobotModelError(f"{where}: <limit {attr}> = {limit.get(attr)!r}: must be >= 0")
    lower, upper = limit.get("lower"), limit.get("upper")
    if kind != "continuous" and lower is not None and upper is not None and float(lower) > float(upper):
        raise RobotModelError(f"{where}: <limit lower> = {lower!r} exceeds <limit upper> = {upper!r}")


# ------------------------------------------------------------------------ urdfdom's stderr
_stderr_lock = threading.Lock()


@contextlib.contextmanager
def capture_stderr():
    """Collect what C/C++ code writes to file descriptor 2 inside the block.

    Yields a list that holds, after the block, the captured text (one string).
    The redirection is of the whole process's fd 2, so concurrent writers in
    other threads are captured too while the block runs; a lock keeps two
    captures from nesting across threads.
    """
    captured = []
    with _stderr_lock, tempfile.TemporaryFile(mode="w+b") as tmp:
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(tmp.fileno(), 2)
            try:
                yield captured
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
        finally:
            os.close(saved)
        tmp.seek(0)
        captured.append(tmp.read().decode(errors="replace"))


def parse_quietly(build, source, what):
    """``build()`` with urdfdom's stderr captured; anything it says becomes a :class:`RobotModelError`.

    ``what`` names the step in the message ("Pinocchio could not parse the URDF").
    """
    with capture_stderr() as said:
        try:
            result = build()
            error = None
        except Exception as exc:  # Pinocchio raises bare RuntimeError/ValueError
            result, error = None, exc
    # console_bridge prefixes each line with "Error:   " / "Warning: ".
    # and follows it with the C++ source line, of no use to the user.
    message = "; ".join(" ".join(line.split()) for line in said[0].splitlines()
                        if line.strip() and not line.strip().startswith("at line "))
    if error is not None:
        detail = f"{error}" + (f" (urdfdom: {message})" if message else "")
        raise RobotModelError(f"{source}: {what}: {detail}") from None
    if message:
        raise RobotModelError(f"{source}: {what}: urdfdom reported: {message}")
    return result
