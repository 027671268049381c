"""The legend of a scene: which colour is which controller, drawn into the scene itself.

Meshcat has no overlay of its own, so the legend is a picture (rendered with
matplotlib) on a thin box facing the camera, pinned to the top-left corner of
the camera's frame (the corner Meshcat keeps when the window is resized). Being
part of the scene, it is in the live viewer and in the static HTML alike.
"""

from __future__ import annotations

import io

import meshcat.geometry as mg
import numpy as np

__all__ = ["REFERENCE_HEIGHT_PX", "ROW_PX", "WIDTH_PX", "legend_png", "legend_object"]

#: Picture height (pixels) the legend is sized for: a row of the legend is ROW_PX of them.
REFERENCE_HEIGHT_PX = 600
ROW_PX = 22
WIDTH_PX = 150


def legend_png(entries, desired_color, magnify) -> tuple[bytes, int, int]:
    """PNG of the legend: the desired contour's line, then one coloured swatch per label.

    Parameters
    ----------
    entries : mapping of str to str
        Label -> ``"#rrggbb"``.
    desired_color : str
    magnify : float
        Shown in the header when it is not 1 (the traces' distance from the contour is magnified).

    Returns
    -------
    png : bytes
    width, height : int
        Its size in pixels.
    """
    from matplotlib.figure import Figure
    rows = [("desired", desired_color, "line")] + [(label, color, "swatch") for label, color in entries.items()]
    header = magnify != 1.0
    height = ROW_PX * (len(rows) + header) + 8
    dpi = 100
    fig = Figure(figsize=(WIDTH_PX / dpi, height / dpi), dpi=dpi)
    fig.patch.set_facecolor("white")
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    ax.set_xlim(0, WIDTH_PX)
    ax.set_ylim(height, 0)
    y = 4 + ROW_PX / 2
    if header:
        ax.text(8, y, f"error x{magnify:g}", va="center", fontsize=10, color="#333333")
        y += ROW_PX
    for label, color, kind in rows:
        if kind == "line":
            ax.plot([8, 34], [y, y], color=color, lw=1.5)
        else:
            ax.add_patch(_rectangle((8, y - 6), 26, 12, color))
        ax.text(42, y, label, va="center", fontsize=10, color="#1a1a1a")
        y += ROW_PX
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    return buf.getvalue(), WIDTH_PX, height


def _rectangle(xy, w, h, color):
    from matplotlib.patches import Rectangle
    return Rectangle(xy, w, h, facecolor=color, edgecolor="none")


def legend_object(png, width_px, height_px, frame, depth):
    """The legend's Meshcat geometry, material and pose (4 x 4) in the corner of ``frame``.

    Parameters
    ----------
    png : bytes
    width_px, height_px : int
    frame : pdsc.viz.CameraFrame
    depth : float
        Distance along the frame's back axis (towards the camera) at which it stands,
        in front of everything drawn.
    """
    metres_per_px = (frame.top - frame.bottom) / REFERENCE_HEIGHT_PX
    w, h = width_px * metres_per_px, height_px * metres_per_px
    pad = 8 * metres_per_px
    right, up, back = (np.asarray(a) for a in (frame.right_axis, frame.up_axis, frame.back_axis))
    centre = (frame.left + pad + w / 2) * right + (frame.top - pad - h / 2) * up + depth * back
    pose = np.eye(4)
    # Box axes: local x along the screen's right, y up, z towards the camera (the face the picture shows on).
    pose[:3, :3] = np.column_stack([right, up, back])
    pose[:3, 3] = centre
    geometry = mg.Box([w, h, 1e-4 * (frame.top - frame.bottom)])
    material = mg.MeshBasicMaterial(map=mg.ImageTexture(image=mg.PngImage(png)))
    return geometry, material, pose
