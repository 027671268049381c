"""Geometry of the drawn traces: tubes around polylines, and colours.

WebGL ignores line widths (a ``Line`` is always one pixel wide), so the actual
end-effector traces are drawn as thin tubes, which have a size in metres and
stay visible at any zoom; the desired contour stays a one-pixel line.
"""

from __future__ import annotations

import re

import numpy as np

from pdsc.errors import PdscError

__all__ = ["parse_color", "color_hex", "color_rgb", "tube_mesh", "nearest_on_polyline", "magnify"]

_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def parse_color(color, what="colour") -> int:
    """A colour as the 0xRRGGBB integer three.js wants.

    Parameters
    ----------
    color : str or int or sequence of float
        ``"#rrggbb"``, an integer 0xRRGGBB, or RGB components in [0, 1].
    what : str
        What the colour is for, used in the error message.
    """
    if isinstance(color, str):
        m = _HEX.match(color.strip())
        if m:
            return int(m.group(1), 16)
    elif isinstance(color, (int, np.integer)) and not isinstance(color, bool):
        if 0 <= int(color) <= 0xFFFFFF:
            return int(color)
    else:
        try:
            rgb = np.asarray(color, dtype=float)
        except (TypeError, ValueError):
            rgb = None
        if rgb is not None and rgb.shape == (3,) and np.all((rgb >= 0) & (rgb <= 1)):
            r, g, b = np.round(rgb * 255).astype(int)
            return int(r) << 16 | int(g) << 8 | int(b)
    raise PdscError(f"{what} {color!r} is not '#rrggbb', an integer 0xRRGGBB or three numbers in [0, 1]")


def color_hex(color: int) -> str:
    """``"#rrggbb"`` of a 0xRRGGBB integer."""
    return f"#{int(color):06x}"


def color_rgb(color: int) -> tuple[float, float, float]:
    """RGB components in [0, 1] of a 0xRRGGBB integer."""
    return ((color >> 16 & 0xFF) / 255.0, (color >> 8 & 0xFF) / 255.0, (color & 0xFF) / 255.0)


def tube_mesh(points, radius, sides=8, normal_hint=(0.0, -1.0, 0.0)):
    """Triangle mesh of a tube of constant radius around a polyline.

    Parameters
    ----------
    points : (n, 3) array
        The polyline. Consecutive repeated points are dropped.
    radius : float
    sides : int
        Vertices per ring (>= 3).
    normal_hint : (3,) array
        A direction the rings' first axis is taken normal to (cross product with the
        tangent). The plane normal of a planar curve is the natural choice; where the
        tangent is parallel to it, the coordinate axis least aligned with the tangent
        is used instead.

    Returns
    -------
    vertices : (n * sides, 3) float32 array or None
    faces : (2 * (n - 1) * sides, 3) uint32 array or None
        None when fewer than two distinct points remain.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) > 1:
        keep = np.ones(len(p), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9
        p = p[keep]
    n = len(p)
    if n < 2:
        return None, None
    tangent = np.empty_like(p)
    tangent[1:-1] = p[2:] - p[:-2]
    tangent[0] = p[1] - p[0]
    tangent[-1] = p[-1] - p[-2]
    # A curve that doubles back on itself has a zero central difference there.
    flat = np.linalg.norm(tangent, axis=1) < 1e-12
    tangent[flat] = np.vstack([p[1:], p[-1:]])[flat] - p[flat]
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    hint = np.asarray(normal_hint, dtype=float)
    n1 = np.cross(tangent, hint)
    weak = np.linalg.norm(n1, axis=1) < 1e-6
    if np.any(weak):
        axes = np.eye(3)[np.argmin(np.abs(tangent[weak]), axis=1)]
        n1[weak] = np.cross(tangent[weak], axes)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    n2 = np.cross(tangent, n1)
    angle = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.cos(angle)[None, :, None] * n1[:, None, :] + np.sin(angle)[None, :, None] * n2[:, None, :]
    vertices = (p[:, None, :] + radius * ring).reshape(-1, 3)
    i = np.arange(n - 1)[:, None]
    j = np.arange(sides)[None, :]
    a = i * sides + j
    b = i * sides + (j + 1) % sides
    c = a + sides
    d = b + sides
    faces = np.concatenate([np.stack([a, c, b], axis=-1), np.stack([b, c, d], axis=-1)], axis=1).reshape(-1, 3)
    return vertices.astype(np.float32), faces.astype(np.uint32)


def nearest_on_polyline(points, polyline, chunk=256):
    """For each point, the nearest point of a polyline (its segments, not only its vertices).

    Parameters
    ----------
    points : (n, 3) array
    polyline : (m, 3) array, m >= 2
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    line = np.asarray(polyline, dtype=float).reshape(-1, 3)
    a, ab = line[:-1], np.diff(line, axis=0)
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    out = np.empty_like(p)
    for lo in range(0, len(p), chunk):
        q = p[lo:lo + chunk, None, :]
        s = np.clip(np.einsum("kij,ij->ki", q - a, ab) / ab2, 0.0, 1.0)
        foot = a + s[..., None] * ab
        best = np.argmin(np.einsum("kij,kij->ki", q - foot, q - foot), axis=1)
        out[lo:lo + chunk] = foot[np.arange(len(best)), best]
    return out


def magnify(points, polyline, factor):
    """Points moved away from the polyline: nearest + ``factor`` x (point - nearest).

    With ``factor`` = 1 the points are returned as they are; with ``factor`` = K a
    trace's distance from the desired contour is drawn K times larger, as the
    path figures of :mod:`pdsc.plotting` draw it.

    Examples
    --------
    >>> line = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    >>> magnify(np.array([[0.5, 0.0, 0.001]]), line, 50.0)
    array([[0.5 , 0.  , 0.05]])
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if factor == 1.0 or len(p) == 0:
        return p
    near = nearest_on_polyline(p, polyline)
    return near + float(factor) * (p - near)
