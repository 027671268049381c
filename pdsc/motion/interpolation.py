"""Piecewise quintic Hermite interpolation of vector-valued paths.

The polynomial on each interval matches value, first and second derivative at
both ends: the same interpolant as ``scipy.interpolate.BPoly.from_derivatives``
with three derivatives per node (the tests cross-check the two). It is written
out here because the closed loop evaluates it at one scalar abscissa millions
of times, value and two derivatives at once, where SciPy's general evaluators
cost several microseconds per call and derivative.
"""

from __future__ import annotations

import bisect

import numpy as np

__all__ = ["QuinticHermite"]


class QuinticHermite:
    """C2 piecewise quintic through nodes with given first and second derivatives.

    Parameters
    ----------
    x : (N,) array, strictly increasing
        Nodes.
    y, dy, ddy : (N, d) arrays
        Values and derivatives at the nodes.

    Outside [x[0], x[-1]] the end pieces are extended polynomially.
    """

    def __init__(self, x, y, dy, ddy):
        x = np.asarray(x, dtype=float)
        y, dy, ddy = (np.asarray(a, dtype=float).reshape(len(x), -1) for a in (y, dy, ddy))
        if len(x) < 2 or np.any(np.diff(x) <= 0):
            raise ValueError("QuinticHermite needs at least two strictly increasing nodes")
        x0 = x[:-1]
        h = np.diff(x)[:, None]
        a0, a1, a2 = y[:-1], dy[:-1], 0.5 * ddy[:-1]
        d0 = y[1:] - (a0 + h * (a1 + h * a2))
        d1 = dy[1:] - (a1 + 2 * a2 * h)
        d2 = ddy[1:] - 2 * a2
        a3 = (10 * d0 - 4 * d1 * h + 0.5 * d2 * h**2) / h**3
        a4 = (-15 * d0 + 7 * d1 * h - d2 * h**2) / h**4
        a5 = (6 * d0 - 3 * d1 * h + 0.5 * d2 * h**2) / h**5
        self.breaks = x0
        self.x_min, self.x_max = float(x[0]), float(x[-1])
        self.coef = np.stack([a0, a1, a2, a3, a4, a5], axis=1)  # (intervals, 6, d)
        self._breaks_list = x0.tolist()
        self.dim = y.shape[1]

    def _index(self, x):
        return max(bisect.bisect_right(self._breaks_list, x) - 1, 0)

    def eval3(self, x: float):
        """Value, first and second derivative at one abscissa (fast scalar path)."""
        i = self._index(x)
        s = x - self._breaks_list[i]
        s2 = s * s
        s3 = s2 * s
        # One small matrix product instead of three Horner schemes over arrays.
        P = np.array([[1.0, s, s2, s3, s2 * s2, s3 * s2],
                      [0.0, 1.0, 2 * s, 3 * s2, 4 * s3, 5 * s2 * s2],
                      [0.0, 0.0, 2.0, 6 * s, 12 * s2, 20 * s3]])
        v, d, dd = P @ self.coef[i]
        return v, d, dd

    def __call__(self, x, nu=0):
        """Vectorised evaluation of the ``nu``-th derivative (0, 1 or 2) at ``x`` (M,) -> (M, d)."""
        if nu not in (0, 1, 2):
            raise ValueError("nu must be 0, 1 or 2")
        return _horner(*self._pieces(x), nu)

    def derivatives(self, x):
        """Value, first and second derivative at ``x`` (M,), each (M, d): one piece look-up for all three."""
        s, c = self._pieces(x)
        return _horner(s, c, 0), _horner(s, c, 1), _horner(s, c, 2)

    def _pieces(self, x):
        x = np.atleast_1d(np.asarray(x, dtype=float))
        i = np.clip(np.searchsorted(self.breaks, x, side="right") - 1, 0, len(self.breaks) - 1)
        return (x - self.breaks[i])[:, None], self.coef[i]


def _horner(s, c, nu):
    if nu == 0:
        return c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * (c[:, 3] + s * (c[:, 4] + s * c[:, 5]))))
    if nu == 1:
        return c[:, 1] + s * (2 * c[:, 2] + s * (3 * c[:, 3] + s * (4 * c[:, 4] + s * 5 * c[:, 5])))
    return 2 * c[:, 2] + s * (6 * c[:, 3] + s * (12 * c[:, 4] + s * 20 * c[:, 5]))
