"""Where the Meshcat camera looks from, and the picture frame fitted to a scene.

Meshcat 0.3.2's camera sits at ``/Cameras/default/rotated/<object>``, below a node
rotated by +90 deg about x (so that the viewer's y-up becomes the world's z-up),
and its orbit controls always aim at the world origin: a camera can choose the
direction it looks from but not the point it looks at. The orthographic
projection therefore frames a region with an off-centre frustum
(left/right/bottom/top), which keeps the view exactly normal to the plane of a
planar arm; the perspective one looks at the origin (the robot's base) from far
enough away to see the region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdsc.errors import PdscError

__all__ = ["WORLD_UP", "CameraView", "CameraFrame"]

#: The world's z axis, which Meshcat keeps pointing up on the screen.
WORLD_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class CameraView:
    """How the viewer looks at a scene.

    Parameters
    ----------
    projection : {"orthographic", "perspective"}
        Orthographic is the default: for the planar arm (plane x-z) it shows the
        contour undistorted, as in the paper's figures.
    view_from : (3,) tuple
        Direction from the scene towards the camera, world frame. The default, -y,
        puts the bundled arm's plane (x-z, joint axes along -y) face on with x to the
        right and z up. It must not be vertical (the screen's up is the world's z).
    margin : float
        Space added around the fitted region, as a fraction of its larger side.
    aspect : float
        Width/height of the window the frame is fitted for. Meshcat keeps the
        frame's left, bottom and top edges when the window has another shape and
        moves the right edge, so wider windows show more on the right.
    fov : float
        Vertical field of view in degrees (perspective only).
    bounds : (4,) tuple, optional
        ``(left, right, bottom, top)`` of the picture in metres, along the screen's
        right and up axes through the world origin; default: fitted to the scene.
    fit_to : {"all", "contour"}
        What the fitted picture must show: the arms, contours and traces (``"all"``),
        or the desired contours and the traces as drawn (``"contour"``), which fills
        the picture with the contour so that the traces' differences show.
    """

    projection: str = "orthographic"
    view_from: tuple[float, float, float] = (0.0, -1.0, 0.0)
    margin: float = 0.12
    aspect: float = 4.0 / 3.0
    fov: float = 50.0
    bounds: tuple[float, float, float, float] | None = None
    fit_to: str = "all"

    def __post_init__(self):
        if self.fit_to not in ("all", "contour"):
            raise PdscError(f"camera fit_to {self.fit_to!r} is not 'all' or 'contour'")
        if self.projection not in ("orthographic", "perspective"):
            raise PdscError(f"camera projection {self.projection!r} is not 'orthographic' or 'perspective'")
        v = np.asarray(self.view_from, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0.0:
            raise PdscError(f"camera view_from {self.view_from!r} is not a non-zero 3-vector")
        if np.linalg.norm(np.cross(v / np.linalg.norm(v), WORLD_UP)) < 1e-6:
            raise PdscError(f"camera view_from {self.view_from!r} is vertical; the screen's up is the world's z, "
                            "so the camera must look from a direction with a horizontal component")
        if not self.margin >= 0.0:
            raise PdscError(f"camera margin {self.margin!r} must be >= 0")
        if not self.aspect > 0.0:
            raise PdscError(f"camera aspect {self.aspect!r} must be > 0")
        if not 0.0 < self.fov < 180.0:
            raise PdscError(f"camera fov {self.fov!r} must lie in (0, 180) degrees")
        if self.bounds is not None:
            left, right, bottom, top = (float(b) for b in self.bounds)
            if not (left < right and bottom < top):
                raise PdscError(f"camera bounds {self.bounds!r} need left < right and bottom < top")

    def axes(self):
        """World unit vectors of the screen's right, up and the direction towards the camera."""
        back = np.asarray(self.view_from, dtype=float)
        back = back / np.linalg.norm(back)
        right = np.cross(-back, WORLD_UP)
        right /= np.linalg.norm(right)
        up = np.cross(right, -back)
        return right, up, back

    def fit(self, points) -> CameraFrame:
        """The picture frame showing ``points`` (an (n, 3) array, world frame)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) == 0:
            points = np.zeros((1, 3))
        right, up, back = self.axes()
        if self.bounds is not None:
            left, rgt, bottom, top = (float(b) for b in self.bounds)
        else:
            a, b = points @ right, points @ up
            # A lone point or a straight line still gets a picture of sensible size.
            width, height = max(np.ptp(a), 0.1), max(np.ptp(b), 0.1)
            pad = self.margin * max(width, height)
            width, height = width + 2 * pad, height + 2 * pad
            height = max(height, width / self.aspect)
            ac, bc = 0.5 * (a.min() + a.max()), 0.5 * (b.min() + b.max())
            left, rgt = ac - 0.5 * height * self.aspect, ac + 0.5 * height * self.aspect
            bottom, top = bc - 0.5 * height, bc + 0.5 * height
        reach = float(np.max(np.linalg.norm(points, axis=1)))
        if self.projection == "orthographic":
            distance = 2.0 * reach + 2.0
        else:
            # The orbit controls aim at the origin, so the camera backs off until the
            # frame's farthest edge from the origin is inside the field of view.
            t = np.tan(np.radians(self.fov) / 2.0)
            depth = max(float(np.max(points @ back)), 0.0)
            distance = max(max(abs(left), abs(rgt)) / (t * self.aspect), max(abs(bottom), abs(top)) / t) + depth
        return CameraFrame(self.projection, tuple(right), tuple(up), tuple(back),
                           float(left), float(rgt), float(bottom), float(top), float(distance),
                           float(self.fov), float(self.aspect))


@dataclass(frozen=True)
class CameraFrame:
    """A fitted camera: its axes, picture bounds (metres) and distance from the origin.

    ``left``, ``right``, ``bottom``, ``top`` are coordinates along the screen's
    ``right`` and ``up`` axes (world unit vectors through the origin); for the
    orthographic projection they are the frustum's edges.
    """

    projection: str
    right_axis: tuple[float, float, float]
    up_axis: tuple[float, float, float]
    back_axis: tuple[float, float, float]
    left: float
    right: float
    bottom: float
    top: float
    distance: float
    fov: float
    aspect: float

    @property
    def position(self) -> np.ndarray:
        """World position of the camera."""
        return self.distance * np.asarray(self.back_axis)

    def local_position(self) -> list[float]:
        """The camera position in the frame of its parent node ``/Cameras/default/rotated``.

        That node is rotated by +90 deg about x, which maps local (x, y, z) to world
        (x, -z, y); the inverse maps world (X, Y, Z) to local (X, Z, -Y).
        """
        x, y, z = self.position
        return [float(x), float(z), float(-y)]
