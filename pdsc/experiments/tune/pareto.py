"""Pareto arithmetic of two minimised objectives: the non-dominated set, hypervolume, dominance shares.

A point ``p`` *dominates* ``q`` when it is no worse in every objective and
better in at least one (``p <= q`` everywhere, ``p < q`` somewhere); the
*front* of a set is its non-dominated points. The *hypervolume* of a front
against a reference point ``r`` is the area of the union of the boxes
``[p, r]`` over its points (points not below ``r`` in every objective add
nothing), so a larger hypervolume is a front nearer the origin, and the
hypervolumes of several fronts compare only against one shared ``r``
(:func:`reference_point`). The *dominated share* of front A by front B is the
fraction of A's points that some point of B dominates: 1 when B's front lies
wholly below A's, 0 when no point of A is beaten.

Everything here is pure NumPy on arrays of shape (n, 2) (contour error,
RMS torque in :mod:`pdsc.experiments.tune.front`).
"""

from __future__ import annotations

import numpy as np

from pdsc.errors import PdscError

__all__ = ["dominates", "nondominated", "hypervolume", "dominated_share", "reference_point"]


def _points(points, name="points") -> np.ndarray:
    p = np.asarray(points, dtype=float).reshape(-1, 2) if np.size(points) else np.zeros((0, 2))
    if not np.all(np.isfinite(p)):
        raise PdscError(f"{name} must be finite (got {p.tolist()})")
    return p


def dominates(p, q) -> bool:
    """True when ``p`` is no worse than ``q`` in both objectives and better in one (both minimised)."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    return bool(np.all(p <= q) and np.any(p < q))


def nondominated(points) -> np.ndarray:
    """Boolean mask of the points that no other point dominates (equal points are all kept)."""
    p = _points(points)
    no_worse = np.all(p[:, None, :] <= p[None, :, :], axis=2)   # [j, i]: p_j <= p_i everywhere
    better = np.any(p[:, None, :] < p[None, :, :], axis=2)      # [j, i]: p_j < p_i somewhere
    return ~np.any(no_worse & better, axis=0)


def hypervolume(points, reference) -> float:
    """Area dominated by ``points`` and bounded by ``reference`` (both objectives minimised).

    Points that are not strictly below the reference in both objectives add nothing.
    With the front sorted by its first objective, the area is the sum of the strips
    ``(x_{i+1} - x_i) * (r_y - y_i)`` (``x_{n+1} = r_x``).
    """
    r = np.asarray(reference, dtype=float).reshape(2)
    p = _points(points)
    p = p[np.all(p < r, axis=1)]
    if not len(p):
        return 0.0
    p = p[nondominated(p)]
    p = p[np.lexsort((p[:, 1], p[:, 0]))]
    x_next = np.append(p[1:, 0], r[0])
    return float(np.sum((x_next - p[:, 0]) * (r[1] - p[:, 1])))


def dominated_share(a, b) -> float:
    """Fraction of the points of ``a`` that at least one point of ``b`` dominates (nan for an empty ``a``)."""
    a, b = _points(a, "a"), _points(b, "b")
    if not len(a):
        return float("nan")
    if not len(b):
        return 0.0
    no_worse = np.all(b[:, None, :] <= a[None, :, :], axis=2)
    better = np.any(b[:, None, :] < a[None, :, :], axis=2)
    return float(np.mean(np.any(no_worse & better, axis=0)))


def reference_point(fronts, margin=0.1) -> np.ndarray:
    """One reference point for several fronts: the worst value of each objective over all their
    points, times ``1 + margin`` (so that every front's extreme points add some area)."""
    pts = [_points(f) for f in fronts]
    pts = [p for p in pts if len(p)]
    if not pts:
        raise PdscError("no front has a point: no reference point")
    return np.max(np.vstack(pts), axis=0) * (1.0 + float(margin))
