"""Scaling a contour about its centre, the first step of putting it into an arm's workspace.

The paper's contours are given in the plane of its 3R arm, in metres, relative
to the arm's base; a smaller or larger arm needs them **scaled**
(:func:`scale_contour`): a new :class:`~pdsc.motion.contours.Contour` whose
geometry is shrunk or grown about its centre (:func:`contour_centre`), durations
kept or scaled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdsc.errors import ContourError
from pdsc.motion.contours import Contour, LineSegment, PathSample, Segment, TrochoidSegment

__all__ = ["ScaledSegment", "contour_centre", "scale_contour"]


def contour_centre(contour: Contour, n_per_segment: int = 2001) -> np.ndarray:
    """Centre of a contour: the middle of the bounding box of its (x, y) path.

    Sampled densely; 2001 samples a segment include u = 1/4, 1/2, 3/4, so the
    bounding box of a circle is exact.
    """
    p = contour.sample_path(n_per_segment)[:, :2]
    return 0.5 * (p.min(axis=0) + p.max(axis=0))


@dataclass(frozen=True)
class ScaledSegment(Segment):
    """Any segment with its (x, y) scaled by ``scale`` about ``centre``; phi unchanged."""

    base: Segment
    scale: float
    centre: tuple
    duration: float

    def path(self, u):
        s = self.base.path(u)
        k = np.array([self.scale, self.scale, 1.0])
        c = np.array([self.centre[0], self.centre[1], 0.0])
        return PathSample(c + (s.p - c) * k, s.dp * k, s.ddp * k)


def _scale_segment(seg, scale, c, time_factor):
    """``seg`` scaled by ``scale`` about ``c``, its duration multiplied by ``time_factor``."""
    duration = seg.duration * time_factor
    if isinstance(seg, LineSegment):
        def moved(pose):
            return (c[0] + scale * (pose[0] - c[0]), c[1] + scale * (pose[1] - c[1]), *pose[2:])
        return LineSegment(moved(seg.start), moved(seg.end), duration)
    if isinstance(seg, TrochoidSegment):
        # (R1 + R2) / R2 is scale-free, so the scaled curve is the same trochoid.
        return TrochoidSegment(seg.R1 * scale, seg.R2 * scale, seg.d * scale, c[0] + scale * (seg.a - c[0]),
                               c[1] + scale * (seg.b - c[1]), seg.phi, duration)
    return ScaledSegment(seg, float(scale), (float(c[0]), float(c[1])), duration)


def scale_contour(contour: Contour, scale: float, centre=None, duration_power: float = 0.0, name=None) -> Contour:
    """A contour with its geometry scaled by ``scale`` about its centre.

    Parameters
    ----------
    contour : Contour
    scale : float
        > 0; 1 returns an equal contour.
    centre : (2,) array_like, optional
        The fixed point of the scaling; default :func:`contour_centre`.
    duration_power : float
        Segment durations are multiplied by ``scale ** duration_power``: 0 (default)
        keeps them, so speeds scale with the contour and accelerations too; 1 keeps
        the speeds; 0.5 keeps the accelerations.
    name : str, optional
        Default: the contour's own name (the results stay keyed by it).

    Line segments stay :class:`LineSegment` and trochoids :class:`TrochoidSegment`
    (so their exact distance functions are kept); other segments are wrapped in
    :class:`ScaledSegment`.
    """
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0):
        raise ContourError(f"contour {contour.name!r}: scale must be finite and > 0, got {scale!r}")
    c = contour_centre(contour) if centre is None else np.asarray(centre, dtype=float)
    factor = scale ** float(duration_power)
    return Contour(name or contour.name, tuple(_scale_segment(s, scale, c, factor) for s in contour.segments),
                   contour.kind)
