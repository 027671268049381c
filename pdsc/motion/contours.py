"""Desired contours: the quintic timing law, the paper's four contours, user contours.

A contour is a sequence of segments. Each segment is a geometric path of the
end-effector pose ``p(u) = (x, y, phi)`` in the contour's plane, ``u`` in
[0, 1], traversed in ``duration`` seconds with the quintic timing law of
Eq. (41), ``u = r(t / T)``. Pose, velocity and acceleration at any time follow
from the path's analytic derivatives and the timing law's, never from finite
differences of samples. The same paths give the geometry against which the
contour error (distance to the desired contour) is measured.

Coordinates are the paper's: (x, y) in the plane of motion, phi the
end-effector orientation in that plane. :mod:`pdsc.model.kinematics` places the plane
in the world.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pdsc.errors import ContourError

__all__ = [
    "quintic",
    "PathSample",
    "Segment",
    "LineSegment",
    "TrochoidSegment",
    "FunctionSegment",
    "Contour",
    "PHI_LINEAR",
    "zigzag",
    "diamond",
    "circle",
    "epitrochoid",
    "PAPER_CONTOURS",
    "paper_contour",
    "read_contour_csv",
    "contour_to_dict",
    "contour_from_dict",
]


def quintic(tau):
    """Quintic timing law, Eq. (41): r = 10 tau^3 - 15 tau^4 + 6 tau^5.

    Parameters
    ----------
    tau : array_like
        Normalised time t / T, clipped to [0, 1] (the pose rests outside).

    Returns
    -------
    r, dr, ddr : arrays
        r and its first and second derivatives with respect to tau.
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    r = t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    dr = 30.0 * t2 * (1.0 - tau) ** 2
    ddr = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return r, dr, ddr


@dataclass(frozen=True)
class PathSample:
    """Poses (N, 3) as (x, y, phi) with first and second derivatives (by u or by t)."""

    p: np.ndarray
    dp: np.ndarray
    ddp: np.ndarray


class Segment:
    """A geometric path p(u), u in [0, 1], traversed in ``duration`` seconds."""

    duration: float

    def path(self, u) -> PathSample:
        """Pose and its derivatives with respect to u at path parameters ``u`` (N,)."""
        raise NotImplementedError

    def nearest(self, points, n_samples=2000, n_candidates=4):
        """Distance from ``points`` (N, 2) to this path, and the nearest path parameters.

        The ``n_candidates`` samples of a dense grid of ``n_samples`` nearest to each
        point (found with a KD-tree) each start a Newton refinement of
        ``(p(u) - x) . p'(u) = 0`` bounded to their neighbouring samples, and the
        nearest result is kept: several starts guard against a nearest sample that
        lies in the basin of a slightly farther local minimum. Where the best sample
        is an end of the path, the other end is refined too: on a closed path both
        ends are the same point, and the nearest point may lie on either side of it.
        """
        from scipy.spatial import cKDTree

        points = np.atleast_2d(np.asarray(points, dtype=float))
        u_grid = np.linspace(0.0, 1.0, n_samples)
        k = max(1, min(int(n_candidates), n_samples))
        idx = cKDTree(self.path(u_grid).p[:, :2]).query(points, k=k)[1].reshape(len(points), k)
        best = idx[:, 0]
        end = (best == 0) | (best == n_samples - 1)
        starts = [idx[:, j] for j in range(k)] + [np.where(end, np.where(best == 0, n_samples - 1, 0), best)]
        dist, u = self._refine(points, u_grid, starts[0])
        for start in starts[1:]:
            # A start next to the first one lies in the bracket already refined.
            far = np.flatnonzero(np.abs(start - best) > 1)
            if far.size == 0:
                continue
            d_other, u_other = self._refine(points[far], u_grid, start[far])
            take = d_other < dist[far]
            dist[far[take]], u[far[take]] = d_other[take], u_other[take]
        return dist, u

    def _refine(self, points, u_grid, best):
        """Newton steps from the grid samples ``best``, kept between their neighbours."""
        n_samples = len(u_grid)
        lo = u_grid[np.maximum(best - 1, 0)]
        hi = u_grid[np.minimum(best + 1, n_samples - 1)]
        u = u_grid[best]
        for _ in range(8):
            s = self.path(u)
            r = s.p[:, :2] - points
            g = (r * s.dp[:, :2]).sum(-1)
            h = (s.dp[:, :2] ** 2).sum(-1) + (r * s.ddp[:, :2]).sum(-1)
            step = np.where(h > 0, g / np.where(h > 0, h, 1.0), 0.0)
            u = np.clip(u - step, lo, hi)
        dist = np.linalg.norm(self.path(u).p[:, :2] - points, axis=1)
        return dist, u


@dataclass(frozen=True)
class LineSegment(Segment):
    """Straight line between two poses; phi interpolated with the same r (constant if equal)."""

    start: tuple
    end: tuple
    duration: float

    def path(self, u):
        u = np.atleast_1d(np.asarray(u, dtype=float))
        a = np.asarray(self.start, dtype=float)
        b = np.asarray(self.end, dtype=float)
        p = a + (b - a) * u[:, None]
        dp = np.broadcast_to(b - a, p.shape).copy()
        return PathSample(p, dp, np.zeros_like(p))

    def nearest(self, points, n_samples=None):
        """Exact perpendicular distance to the segment (clamped to its ends)."""
        points = np.atleast_2d(points)
        a = np.asarray(self.start[:2], dtype=float)
        d = np.asarray(self.end[:2], dtype=float) - a
        L2 = d @ d
        u = np.zeros(len(points)) if L2 == 0 else np.clip((points - a) @ d / L2, 0.0, 1.0)
        return np.linalg.norm(a + u[:, None] * d - points, axis=1), u


@dataclass(frozen=True)
class TrochoidSegment(Segment):
    """The paper's nonlinear contours (Sec. 5.1.2), one segment over the whole duration.

        x = (R1+R2) cos(2 pi u) - d cos(2 pi (R1+R2)/R2 u) + a
        y = (R1+R2) sin(2 pi u) - d sin(2 pi (R1+R2)/R2 u) + b

    with phi constant. d = 0 is a circle of radius R1 + R2 about (a, b).
    """

    R1: float
    R2: float
    d: float
    a: float
    b: float
    phi: float
    duration: float

    def path(self, u):
        u = np.atleast_1d(np.asarray(u, dtype=float))
        R = self.R1 + self.R2
        w1 = 2 * np.pi
        w2 = 2 * np.pi * R / self.R2
        c1, s1 = np.cos(w1 * u), np.sin(w1 * u)
        c2, s2 = np.cos(w2 * u), np.sin(w2 * u)
        x = R * c1 - self.d * c2 + self.a
        y = R * s1 - self.d * s2 + self.b
        dx = -R * w1 * s1 + self.d * w2 * s2
        dy = R * w1 * c1 - self.d * w2 * c2
        ddx = -R * w1**2 * c1 + self.d * w2**2 * c2
        ddy = -R * w1**2 * s1 + self.d * w2**2 * s2
        phi = np.full_like(u, self.phi)
        zero = np.zeros_like(u)
        return PathSample(np.stack([x, y, phi], 1), np.stack([dx, dy, zero], 1), np.stack([ddx, ddy, zero], 1))

    def circle_distance(self, points):
        """Closed-form distance to the circle (d = 0 only), a check of :meth:`nearest`."""
        if self.d != 0:
            raise ContourError("circle_distance needs d = 0 (a circle)")
        points = np.atleast_2d(points)
        return np.abs(np.linalg.norm(points - [self.a, self.b], axis=1) - (self.R1 + self.R2))


@dataclass(frozen=True)
class FunctionSegment(Segment):
    """A user's parametric path: ``func(u) -> (N, 3)`` poses for u in [0, 1].

    ``dfunc`` and ``ddfunc`` give the derivatives with respect to u; where they are
    omitted they are computed from ``func`` itself by fourth-order central
    differences with step ``h`` (truncation error ~h^4, round-off ~eps/h^2: about
    1e-9 relative for h = 1e-3 on smooth paths).
    """

    func: Callable
    duration: float
    dfunc: Callable | None = None
    ddfunc: Callable | None = None
    h: float = 1e-3

    def _eval(self, f, u):
        out = np.asarray(f(u), dtype=float)
        if out.shape != (len(u), 3):
            raise ContourError(f"a parametric path must return an array of shape (N, 3) = (x, y, phi); got {out.shape}")
        return out

    def path(self, u):
        u = np.atleast_1d(np.asarray(u, dtype=float))
        p = self._eval(self.func, u)
        h = self.h
        if self.dfunc is not None:
            dp = self._eval(self.dfunc, u)
        else:
            fm2, fm1, fp1, fp2 = (self._eval(self.func, u + k * h) for k in (-2, -1, 1, 2))
            dp = (fm2 - 8 * fm1 + 8 * fp1 - fp2) / (12 * h)
        if self.ddfunc is not None:
            ddp = self._eval(self.ddfunc, u)
        else:
            fm2, fm1, fp1, fp2 = (self._eval(self.func, u + k * h) for k in (-2, -1, 1, 2))
            ddp = (-fm2 + 16 * fm1 - 30 * p + 16 * fp1 - fp2) / (12 * h * h)
        return PathSample(p, dp, ddp)


@dataclass(frozen=True)
class Contour:
    """A desired end-effector contour: segments traversed one after the other.

    Parameters
    ----------
    name : str
    segments : tuple of Segment
    kind : {"linear", "nonlinear"}
        Selects the paper's gain preset (Sec. 5.1.4).
    """

    name: str
    segments: tuple
    kind: str = "linear"
    boundaries: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not self.segments:
            raise ContourError(f"contour {self.name!r} has no segment")
        for i, s in enumerate(self.segments):
            if not (np.isfinite(s.duration) and s.duration > 0):
                raise ContourError(f"contour {self.name!r}: segment {i + 1} has duration {s.duration}; it must be > 0")
            if isinstance(s, LineSegment):
                a, b = np.asarray(s.start, dtype=float), np.asarray(s.end, dtype=float)
                if a.shape != (3,) or b.shape != (3,) or not (np.isfinite(a).all() and np.isfinite(b).all()):
                    raise ContourError(f"contour {self.name!r}: segment {i + 1} must run between two finite poses "
                                       f"(x, y, phi); got {s.start} to {s.end}")
                # 1e-12 (m, rad): far below any contour's scale, so a segment shorter is a repeated point.
                if np.abs(b - a).max() <= 1e-12:
                    raise ContourError(f"contour {self.name!r}: segment {i + 1} has zero length (its start and end "
                                       f"are the same pose {tuple(a.tolist())}); remove the repeated point")
        object.__setattr__(self, "boundaries", np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])]))

    # ---------------------------------------------------------------- construction
    @classmethod
    def polyline(cls, poses, durations, name="polyline", kind="linear"):
        """Straight segments through ``poses`` (K+1, 3) of (x, y, phi), one duration per segment."""
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) < 2:
            raise ContourError(f"polyline {name!r}: poses must be (K+1, 3) with K >= 1; got shape {poses.shape}")
        durations = np.asarray(durations, dtype=float)
        if durations.size not in (1, len(poses) - 1):
            raise ContourError(f"polyline {name!r}: {len(poses) - 1} segment(s) need one duration or "
                               f"{len(poses) - 1}; got {durations.size} ({durations.tolist()})")
        durations = np.broadcast_to(durations.reshape(-1), (len(poses) - 1,))
        return cls(name, tuple(LineSegment(tuple(a), tuple(b), float(T))
                               for a, b, T in zip(poses[:-1], poses[1:], durations)), kind)

    @classmethod
    def parametric(cls, func, duration, name="parametric", dfunc=None, ddfunc=None, kind="nonlinear"):
        """One segment following ``func(u) -> (N, 3)`` poses, u = r(t / duration) in [0, 1]."""
        return cls(name, (FunctionSegment(func, float(duration), dfunc, ddfunc),), kind)

    @classmethod
    def arc(cls, center, radius, start, end, duration, phi=1.047, name="arc",
            kind="nonlinear"):
        """One segment along the circle of ``radius`` about ``center`` (x, y), from angle ``start`` to ``end`` (rad),
        at constant orientation ``phi``; its derivatives are analytic."""
        cx, cy = (float(v) for v in center)
        r, a0, da = float(radius), float(start), float(end) - float(start)
        if not (np.isfinite(r) and r > 0) or not (np.isfinite(da) and da != 0):
            raise ContourError(f"arc {name!r}: radius {radius!r} must be > 0 and end {end!r} differ from start {start!r}")

        def pose(u, order):
            ang = a0 + da * np.asarray(u, dtype=float)
            c, s_ = np.cos(ang), np.sin(ang)
            k = da**order
            xy = [(c, s_), (-s_, c), (-c, -s_)][order]
            x = k * r * xy[0] + (cx if order == 0 else 0.0)
            y = k * r * xy[1] + (cy if order == 0 else 0.0)
            return np.stack([x, y, np.full_like(ang, phi if order == 0 else 0.0)], axis=1)
        return cls(name, (FunctionSegment(lambda u: pose(u, 0), float(duration), lambda u: pose(u, 1),
                                          lambda u: pose(u, 2)),), kind)

    # ---------------------------------------------------------------- time
    @property
    def duration(self) -> float:
        return float(self.boundaries[-1])

    def locate(self, t):
        """Segment index, path parameter u and its time derivatives at times ``t``.

        Returns
        -------
        k : int array, u, du_dt, d2u_dt2 : float arrays
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.clip(np.searchsorted(self.boundaries, t, side="right") - 1, 0, len(self.segments) - 1)
        T = np.array([s.duration for s in self.segments])[k]
        r, dr, ddr = quintic((t - self.boundaries[k]) / T)
        return k, r, dr / T, ddr / T**2

    def pose(self, t) -> PathSample:
        """Desired pose (x, y, phi), velocity and acceleration at times ``t``."""
        k, u, ud, udd = self.locate(t)
        p = np.empty((len(u), 3))
        v = np.empty_like(p)
        a = np.empty_like(p)
        for i, seg in enumerate(self.segments):
            sel = k == i
            if sel.any():
                s = seg.path(u[sel])
                p[sel] = s.p
                v[sel] = s.dp * ud[sel, None]
                a[sel] = s.ddp * ud[sel, None] ** 2 + s.dp * udd[sel, None]
        return PathSample(p, v, a)

    def time_of(self, k, u):
        """Time at which segment ``k`` reaches path parameter ``u`` (inverse of the quintic)."""
        u = np.atleast_1d(np.asarray(u, dtype=float))
        tau = np.linspace(0, 1, 20001)
        return self.boundaries[k] + self.segments[k].duration * np.interp(u, quintic(tau)[0], tau)

    # ---------------------------------------------------------------- geometry
    def distance(self, points):
        """Distance from end-effector positions ``points`` (N, 2) to the desired contour.

        Exact perpendicular distance for line segments, nearest point for curves.
        """
        return self.nearest_points(points, points_too=False)[0]

    def project(self, points):
        """Nearest points (N, 2) of the desired contour to ``points`` (N, 2)."""
        return self.nearest_points(points)[1]

    def nearest_points(self, points, points_too=True):
        """:meth:`distance` and :meth:`project` of ``points`` (N, 2) from one search: ``(dist, nearest)``
        (``nearest`` None with ``points_too=False``)."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        found = [seg.nearest(points) for seg in self.segments]
        dist = np.min([d for d, _ in found], axis=0)
        if not points_too:
            return dist, None
        best = np.argmin([d for d, _ in found], axis=0)
        out = np.empty_like(points)
        for k, (seg, (_, u)) in enumerate(zip(self.segments, found)):
            sel = best == k
            if sel.any():
                out[sel] = seg.path(u[sel]).p[:, :2]
        return dist, out

    def sample_path(self, n_per_segment=400):
        """Dense points (N, 3) along the geometric path, for plotting and viewers."""
        u = np.linspace(0.0, 1.0, n_per_segment)
        return np.concatenate([seg.path(u).p for seg in self.segments])


# -------------------------------------------------------------------- the paper's
PHI_LINEAR = 1.047


def zigzag() -> Contour:
    """Zigzag of Sec. 5.1.1: T = 1 s per segment, phi = 1.047 rad."""
    pts = [(0.50, 0.10), (0.60, 0.40), (0.70, 0.10), (0.80, 0.40), (0.90, 0.10)]
    return Contour.polyline([(x, y, PHI_LINEAR) for x, y in pts], 1.0, "zigzag", "linear")


def diamond() -> Contour:
    """Diamond of Sec. 5.1.1: T = 1.5 s per segment, phi = 1.047 rad."""
    pts = [(0.70, 0.70), (0.90, 0.50), (0.70, 0.30), (0.50, 0.50), (0.70, 0.70)]
    return Contour.polyline([(x, y, PHI_LINEAR) for x, y in pts], 1.5, "diamond", "linear")


def circle() -> Contour:
    """Circle of Sec. 5.1.2: R1 = 0.5, R2 = 0.1, d = a = b = 0, T = 8 s, phi = 1.047 rad."""
    return Contour("circle", (TrochoidSegment(0.5, 0.1, 0.0, 0.0, 0.0, 1.047, 8.0),), "nonlinear")


def epitrochoid() -> Contour:
    """Epitrochoid of Sec. 5.1.2: R1 = 0.3, R2 = 0.1, d = 0.08, a = b = 0.3, T = 4 s, phi = 0.524 rad."""
    return Contour("epitrochoid", (TrochoidSegment(0.3, 0.1, 0.08, 0.3, 0.3, 0.524, 4.0),), "nonlinear")


PAPER_CONTOURS = {"zigzag": zigzag, "diamond": diamond, "circle": circle, "epitrochoid": epitrochoid}


def paper_contour(name: str) -> Contour:
    """One of the paper's four contours by name."""
    if name not in PAPER_CONTOURS:
        raise ContourError(f"unknown contour {name!r}; the paper's are {', '.join(PAPER_CONTOURS)}")
    return PAPER_CONTOURS[name]()


def read_contour_csv(path, name=None, kind="linear", duration=1.0, phi=PHI_LINEAR) -> Contour:
    """A polyline contour from a CSV file of waypoints in the contour plane.

    Columns ``x,y`` (m) or ``x,y,phi`` (rad), and optionally ``duration`` (s): on row
    i >= 2, the duration of the segment from row i - 1 to row i (the first row's is
    ignored). A first line that is not numbers is a header naming the columns.

    Parameters
    ----------
    path : str or Path
    name : str, optional
        Default the file's stem.
    kind : {"linear", "nonlinear"}
        Which of the paper's gain presets a contour of this kind takes.
    duration : float
        The duration of every segment when the file has no ``duration`` column.
    phi : float
        The orientation when the file has no ``phi`` column.

    Raises
    ------
    ContourError
        Naming the file and line of a value that is not a number, a row of the wrong
        size, or a file with fewer than two waypoints.
    """
    import csv
    from pathlib import Path
    path = Path(path)
    try:
        rows = [(i + 1, r) for i, r in enumerate(csv.reader(path.read_text().splitlines())) if any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError) as exc:
        raise ContourError(f"{path}: cannot read the contour file: {exc}") from None
    columns = ["x", "y", "phi", "duration"]
    if rows:
        try:
            [float(c) for c in rows[0][1]]
        except ValueError:
            columns = [c.strip().lower() for c in rows[0][1]]
            rows = rows[1:]
            unknown = sorted(set(columns) - {"x", "y", "phi", "duration"})
            if unknown or not {"x", "y"} <= set(columns):
                raise ContourError(f"{path}: line 1: the header {','.join(columns)} must name the columns x, y "
                                   "and optionally phi and duration") from None
    values = []
    for line, row in rows:
        if not 2 <= len(row) <= len(columns):
            raise ContourError(f"{path}: line {line}: {len(row)} values; expected 2 to {len(columns)} "
                               f"({','.join(columns)})")
        try:
            values.append((line, {k: float(c) for k, c in zip(columns, row) if c.strip()}))
        except ValueError:
            raise ContourError(f"{path}: line {line}: {','.join(row)!r} is not numbers") from None
    if len(values) < 2:
        raise ContourError(f"{path}: a contour needs at least two waypoints; the file has {len(values)}")
    for line, v in values:
        if "x" not in v or "y" not in v:
            raise ContourError(f"{path}: line {line}: a waypoint needs x and y")
    poses = [(v["x"], v["y"], v.get("phi", phi)) for _, v in values]
    durations = [v.get("duration", duration) for _, v in values[1:]]
    for (line, _), d in zip(values[1:], durations):
        if not (np.isfinite(d) and d > 0):
            raise ContourError(f"{path}: line {line}: the segment's duration {d:g} must be > 0 (s)")
    if not np.all(np.isfinite(poses)):
        raise ContourError(f"{path}: every waypoint must be finite")
    return Contour.polyline(poses, durations, name or path.stem, kind)


def contour_to_dict(contour: Contour, n_samples=200) -> dict:
    """A JSON-able description of ``contour``: its line and trochoid segments exactly, a
    parametric segment as ``n_samples`` poses (read back as a polyline, ``"sampled": true``)."""
    segments = []
    for seg in contour.segments:
        if isinstance(seg, LineSegment):
            segments.append({"type": "line", "start": list(seg.start), "end": list(seg.end), "duration": seg.duration})
        elif isinstance(seg, TrochoidSegment):
            segments.append({"type": "trochoid", **{k: getattr(seg, k) for k in ("R1", "R2", "d", "a", "b", "phi",
                                                                                  "duration")}})
        else:
            poses = seg.path(np.linspace(0.0, 1.0, n_samples)).p
            segments.append({"type": "sampled", "poses": poses.tolist(), "duration": seg.duration})
    return {"name": contour.name, "kind": contour.kind, "segments": segments}


def contour_from_dict(d: dict) -> Contour:
    """The contour of :func:`contour_to_dict` (a sampled segment as straight pieces through its poses)."""
    segments = []
    for s in d["segments"]:
        if s["type"] == "line":
            segments.append(LineSegment(tuple(s["start"]), tuple(s["end"]), s["duration"]))
        elif s["type"] == "trochoid":
            segments.append(TrochoidSegment(*(s[k] for k in ("R1", "R2", "d", "a", "b", "phi", "duration"))))
        else:
            poses = np.asarray(s["poses"], dtype=float)
            piece = s["duration"] / (len(poses) - 1)
            segments.extend(LineSegment(tuple(a), tuple(b), piece) for a, b in zip(poses[:-1], poses[1:]))
    return Contour(d["name"], tuple(segments), d["kind"])
