"""The arm's geometry a placement needs: its home angles, joint axes, default plane, reach and limits.

A contour is **placed** (:class:`~pdsc.model.kinematics.Placement`) by putting its
plane in the world with an origin and an orientation. The functions here say
where an arm can put it: the axis of a joint (:func:`joint_axis`), the default
plane (:func:`master_plane`), an upper bound of the reach (:func:`reach`),
whether the arm moves only in one plane (:func:`moves_in_plane`) and the joint
limits the checks hold it to (:func:`effective_limits`).

**Reading**: the default plane is the one *normal to the master joint's axis*,
through that axis, with its x axis pointing from the axis towards the end
effector at the home configuration. For the paper's arm this is its own plane
(world x-z, normal -y), so the paper's placement comes out unchanged; for a
spatial arm with a vertical base axis it is a horizontal plane. In that plane a
straight segment that avoids the axis always turns the master monotonically,
and the paper's closed contours (circle, epitrochoid) wind once around it: the
two properties the position domain needs.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["effective_limits", "home_angles", "joint_axis", "master_plane", "moves_in_plane", "reach"]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
WORLD = pin.ReferenceFrame.WORLD


def home_angles(robot) -> np.ndarray:
    """Joint angles zero, clipped into the joint limits (the reference configuration)."""
    lo, hi = robot.angle_limits
    return np.clip(np.zeros(robot.nv), lo, hi)


def _joint_id(robot, v_index):
    """Pinocchio's id of the joint whose velocity index is ``v_index``."""
    return next(j for j in range(1, robot.model.njoints) if robot.model.joints[j].idx_v == v_index)


def joint_axis(robot, v_index, theta=None):
    """World point on, and unit direction of, the axis of joint ``v_index`` at ``theta`` (default home)."""
    theta = home_angles(robot) if theta is None else np.asarray(theta, dtype=float)
    jid = _joint_id(robot, v_index)
    pin.computeJointJacobians(robot.model, robot.data, robot.configuration(theta))
    J = pin.getJointJacobian(robot.model, robot.data, jid, WORLD)
    axis = J[3:, v_index]
    return robot.data.oMi[jid].translation.copy(), axis / np.linalg.norm(axis)


def master_plane(robot, theta=None):
    """The default contour plane (see the module docstring): (point on the master axis, 3x3 rotation).

    The rotation's columns are e1 (from the axis towards the end effector), e2 = n x e1
    and n, the master's axis direction.
    """
    theta = home_angles(robot) if theta is None else theta
    point, n = joint_axis(robot, robot.master, theta)
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    d = robot.data.oMf[robot.ee_frame_id].translation - point
    e1 = d - (d @ n) * n
    if np.linalg.norm(e1) < 1e-6:
        # End effector on the axis (an arm standing upright): any perpendicular will do.
        ref = np.eye(3)[int(np.argmin(np.abs(n)))]
        e1 = ref - (ref @ n) * n
    e1 = e1 / np.linalg.norm(e1)
    return point, np.column_stack([e1, np.cross(n, e1), n])


def reach(robot, theta=None) -> float:
    """An upper bound of the end effector's distance from the first joint: the sum of the link lengths."""
    theta = home_angles(robot) if theta is None else theta
    pin.framesForwardKinematics(robot.model, robot.data, robot.configuration(theta))
    pts = [robot.data.oMi[j].translation for j in range(1, robot.model.njoints)]
    pts.append(robot.data.oMf[robot.ee_frame_id].translation)
    return float(sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))


def moves_in_plane(robot, rotation, n_samples=4, seed=0) -> bool:
    """Whether the end effector can only move in planes with this orientation (a planar arm)."""
    R = np.asarray(rotation, dtype=float)
    rng = np.random.default_rng(seed)
    for k in range(n_samples):
        th = home_angles(robot) if k == 0 else robot.random_angles(rng)
        J = pin.computeFrameJacobian(robot.model, robot.data, robot.configuration(th), robot.ee_frame_id, LWA)
        # Out-of-plane velocity and rotation about in-plane axes.
        if max(np.abs(R[:, 2] @ J[:3]).max(), np.abs(R[:, :2].T @ J[3:]).max()) > 1e-9:
            return False
    return True


def effective_limits(robot, full_turn_unlimited=True):
    """Joint limits for the placement check.

    **Reading**: a revolute joint whose URDF range is a full turn or more
    (``upper - lower >= 2 pi - 0.01``, so that the common +-3.14 counts) is read as unlimited when
    ``full_turn_unlimited``: such limits (the bundled arm's +-pi, UR's +-2 pi) say
    that the joint turns freely, and the paper's own circle turns the bundled arm's
    joint 1 through 6.3 rad.
    """
    lo, hi = (a.copy() for a in robot.angle_limits)
    if full_turn_unlimited:
        free = (hi - lo) >= 2 * np.pi - 0.01
        lo[free], hi[free] = -np.inf, np.inf
    return lo, hi
