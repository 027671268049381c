"""The candidates the placement search tries: plane heights, centres in the plane, tools and elbows.

A candidate (:class:`Option`) is one way of placing a contour but for its scale:
a height of the plane along its normal (:func:`plane_heights`), a rule putting
the contour's centre in the plane (:func:`centre_rules`), optionally a tool
orientation and an elbow branch. :func:`extra_options` lists what the extended
search tries when none of the first candidates passes. The search
(:func:`pdsc.motion.placement.search.place_contour`) tries each at its scales.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pdsc.motion.placement.workspace import home_angles, joint_axis

__all__ = ["TOOL_AXES", "Option", "centre_rules", "extra_options", "plane_heights", "tool_with_axis_along_normal"]

#: The end-effector axes a tool orientation may put along the plane's normal, by name.
TOOL_AXES = {"x": (1.0, 0, 0), "-x": (-1.0, 0, 0), "y": (0, 1.0, 0), "-y": (0, -1.0, 0), "z": (0, 0, 1.0),
             "-z": (0, 0, -1.0)}


@dataclass(frozen=True)
class Option:
    """One way of placing a contour, but for its scale.

    Attributes
    ----------
    height : float
        Offset of the plane along its normal (m, from the search's origin).
    centre : str
        Name of the centre rule, for the reports.
    centre_of : callable
        scale -> where the contour's centre goes, in plane coordinates about the origin.
    tool : 3x3 array or None
        Tool orientation imposed; None: the search's.
    tool_name : str
    elbow : int or None
        Elbow branch of a closed-form IK; None: the study's.
    """

    height: float
    centre: str
    centre_of: object
    tool: np.ndarray | None = None
    tool_name: str = ""
    elbow: int | None = None

    def label(self, scale):
        """The candidate at ``scale``, as the failure reports name it."""
        out = f"scale {scale:.3g}, plane height {self.height:+.3f} m, centre {self.centre}"
        if self.tool_name:
            out += f", tool {self.tool_name}"
        if self.elbow is not None:
            out += f", elbow {self.elbow:+d}"
        return out


def plane_heights(robot, search, origin, n, r_max, planar):
    """The plane heights of the first candidates: ``search.heights``, else the defaults ``PlacementSearch`` documents.

    A planar arm: its own plane; with ``search.origin`` set: the origin's; a spatial
    arm: the shoulder's height and that height +-0.3 times the reach ``r_max``.
    """
    if search.heights is not None:
        return tuple(float(h) for h in search.heights)
    th = home_angles(robot)
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(th))
    if planar or search.origin is not None:
        # The arm's own plane: where its end effector is.
        return (float((robot.data.oMf[robot.ee_frame_id].translation - origin) @ n),) if planar else (0.0,)
    shoulder = origin
    for j in range(robot.nv):
        if j == robot.master:
            continue
        p, a = joint_axis(robot, j, th)
        if abs(a @ n) < 1 - 1e-6:
            shoulder = p
            break
    h0 = float((shoulder - origin) @ n)
    return (h0, h0 - 0.3 * r_max, h0 + 0.3 * r_max)


def centre_rules(c, search, r_max, h, n, origin, base_point):
    """(name, function scale -> where the contour's centre goes, in plane coordinates about the origin)."""
    # With its centre on the axis a closed contour winds once around it (about its
    # own centre the epitrochoid's polar angle grows monotonically).
    rules = [("scaled about the axis", lambda s: s * c), ("as given", lambda s: c),
             ("on the axis", lambda s: np.zeros(2))]
    # In-plane reach at this height, from the base.
    off = (origin + h * n - base_point) @ n
    r_plane = np.sqrt(max(r_max**2 - off**2, 0.0))
    angle0 = np.arctan2(c[1], c[0]) if np.linalg.norm(c) > 1e-9 else 0.0
    for k in range(search.ring_directions):
        a = angle0 + 2 * np.pi * k / search.ring_directions
        p = search.ring_radius * r_plane * np.array([np.cos(a), np.sin(a)])
        rules.append((f"at ({p[0]:.2f}, {p[1]:.2f}) m", lambda s, p=p: p))
    return rules


def tool_with_axis_along_normal(axis):
    """A tool orientation (plane frame <- end-effector frame) taking end-effector ``axis`` to the plane's -normal."""
    return pin.Quaternion.FromTwoVectors(np.asarray(TOOL_AXES[axis], dtype=float),
                                         np.array([0.0, 0.0, -1.0])).matrix()


def extra_options(robot, search, kind, ik, planar, heights, r_max, c, n, origin, base_point):
    """What a user would try next: the other elbow, tools along the normal, other heights."""
    rules = {h: centre_rules(c, search, r_max, h, n, origin, base_point)[:3] for h in heights}
    out = []
    if ik.method in ("auto", "closed_form") and kind == "planar" and robot.nv == 3:
        out += [Option(h, name, rule, elbow=-ik.elbow) for h in heights
                for name, rule in centre_rules(c, search, r_max, h, n, origin, base_point)]
    if not planar and kind in ("pose", "planar") and search.tool is None:
        h = heights[0]
        out += [Option(h, name, rule, tool_with_axis_along_normal(a), f"{a} along -normal")
                for a in search.tool_axes for name, rule in rules[h]]
    if not planar and search.heights is None and search.origin is None:
        for k in search.extra_heights:
            h = heights[0] + k * r_max
            out += [Option(h, name, rule) for name, rule in centre_rules(c, search, r_max, h, n, origin,
                                                                         base_point)[:3]]
    return out
