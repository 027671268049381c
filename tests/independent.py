"""Independent computations the tests compare pdsc against (written without pdsc's own code)."""

import numpy as np
import pinocchio as pin


def ee_plane_points(robot, thetas):
    """End-effector (x, y) in the paper's plane: the bundled arm moves in the world's x-z plane."""
    model, data = robot.model, robot.model.createData()
    out = []
    for th in thetas:
        pin.framesForwardKinematics(model, data, pin.integrate(model, pin.neutral(model), th))
        p = data.oMf[model.getFrameId(robot.ee_frame)].translation
        out.append((p[0], p[2]))
    return np.array(out)


def polyline_distance(points, corners):
    """Distance from points (N, 2) to the polyline through ``corners``: perpendicular, clamped to each segment."""
    best = np.full(len(points), np.inf)
    for a, b in zip(corners[:-1], corners[1:]):
        a, b = np.asarray(a), np.asarray(b)
        u = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        best = np.minimum(best, np.linalg.norm(a + u[:, None] * (b - a) - points, axis=1))
    return best
