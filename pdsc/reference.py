"""Position-domain references: desired slave motion as functions of the master position.

The paper's "lookup table" (Remark 4). The master's desired motion is split
into monotonic segments; on each, the desired slave angles and their first and
second relative derivatives are functions of the master angle,

    q_sd(q_m),   q_sd'(q_m) = dq_sd/dq_m,   q_sd''(q_m) = d^2 q_sd / dq_m^2,

built from the joint path's nodes in the path parameter u (Eqs. 1-2 with u in
place of t, which stays regular where the master's *time* velocity vanishes at
a segment's ends):

    q_s'  = (dq_s/du) / (dq_m/du),
    q_s'' = (d^2q_s/du^2 - q_s' d^2q_m/du^2) / (dq_m/du)^2.

**Reading**: consecutive contour segments in which the master moves the same
way form one position-domain segment (``merge_segments=True``; not merging them
roughly doubles the errors, see ``psc-law.md``). With ``merge_segments=False``
every contour segment is a position-domain segment of its own. The active segment is decided by time (the segment schedule);
the measured master position is saturated smoothly to the segment's range
before the lookup.

Within a merged segment each contour segment stays its own *piece*: at the
junction (a corner of the contour) q_sd is continuous but q_sd' jumps, a
discontinuity of the closed loop's right-hand side in the state. The
simulator treats the crossing of a junction by the measured master as an event
(:meth:`PositionDomainReference.junction`), switching pieces there, rather than
letting the solver step across it (which stalls stiff solvers at tight
tolerances). Each piece extends polynomially beyond its ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SegmentError
from .interpolation import QuinticHermite


@dataclass(frozen=True)
class MasterSegment:
    """One monotonic stretch of the master's desired motion.

    Attributes
    ----------
    t_start, t_end : float
        Its time interval.
    direction : int
        +1 where the master's angle increases, -1 where it decreases (sign of qd_m).
    q_min, q_max : float
        Range of the master's desired angle.
    contour_segments : tuple of int
        The (0-based) contour segments merged into it, in time order.
    pieces : tuple of QuinticHermite
        One interpolant per contour segment, in q_m.
    junctions : tuple of float
        Master angle at the end of each piece but the last (where the next begins).
    """

    t_start: float
    t_end: float
    direction: int
    q_min: float
    q_max: float
    contour_segments: tuple
    pieces: tuple
    junctions: tuple

    def piece_at(self, x):
        """Piece index for master angle(s) ``x``: the number of junctions passed."""
        x = np.asarray(x, dtype=float)
        passed = [self.direction * (x - j) >= 0 for j in self.junctions]
        return np.sum(passed, axis=0).astype(int) if passed else np.zeros(x.shape, dtype=int)


class PositionDomainReference:
    """Lookup of the desired slave motion at a measured master position.

    Parameters
    ----------
    trajectory : pdsc.trajectory.JointTrajectory
    margin : float
        Width w (rad) of the smooth saturation of the measured master angle beyond
        the segment's range: ``x -> q_max + w * tanh((x - q_max) / w)`` (C2 at the
        bound, identity inside). **Reading** (``psc-law.md``): beyond its range the
        reference holds the segment's end values. A hard clamp (w -> 0) makes the
        right-hand side discontinuous and stiff solvers stall, so the band has a
        width; inside it the path's polynomial runs on past the segment's end by up
        to w |q_s'|, and |q_s'| reaches about 5 at the zigzag's end. The band must
        therefore be narrow against the contour errors being measured (0.1 mm):
        w = 1e-3 rad sends the end effector about 2 mm past the contour's end, the
        default w = 2e-5 rad about 0.05 mm, and it stays narrow against the master's
        overshoot at a segment end (about 0.85 mrad under gravity on the zigzag),
        so the slaves are held over practically the whole overshoot.
    min_master_rate : float
        Smallest |dq_m/du| (rad per unit path parameter) accepted inside a segment;
        below it the master is taken to stall or reverse there.
    merge_segments : bool
        Merge consecutive contour segments with the same master direction into one
        position-domain segment (the default; see the module docstring).
    """

    def __init__(self, trajectory, margin=2e-5, min_master_rate=1e-6, merge_segments=True):
        self.trajectory = trajectory
        self.robot = trajectory.robot
        self.margin = float(margin)
        self.min_master_rate = float(min_master_rate)
        self.merge_segments = bool(merge_segments)
        self.segments = self._build()
        self._starts = [s.t_start for s in self.segments]

    def _build(self):
        robot, contour = self.robot, self.trajectory.contour
        m, sl = robot.master, robot.slaves
        directions = []
        for k, (u, th, d1, _) in enumerate(self.trajectory.nodes):
            rate = d1[:, m]
            # End nodes can sit at a turning point of the path; judge the interior.
            inner = rate[1:-1]
            if np.all(np.abs(inner) < self.min_master_rate):
                raise SegmentError(
                    f"the master joint {robot.joint_names[m]!r} does not move in contour segment {k + 1} "
                    f"(t = {contour.boundaries[k]:.3f} .. {contour.boundaries[k + 1]:.3f} s); "
                    "the position domain needs a moving master (choose another master joint)")
            sign = np.sign(inner)
            if np.any(sign != sign[0]) or np.any(np.abs(inner) < self.min_master_rate):
                flip = np.flatnonzero((sign != sign[0]) | (np.abs(inner) < self.min_master_rate))[0] + 1
                t_flip = float(contour.time_of(k, u[flip])[0])
                raise SegmentError(
                    f"the master joint {robot.joint_names[m]!r} reverses inside contour segment {k + 1} "
                    f"(t = {contour.boundaries[k]:.3f} .. {contour.boundaries[k + 1]:.3f} s), near t = {t_flip:.3f} s, "
                    f"where dq_s/dq_m is unbounded; split the contour there or choose another elbow branch/master")
            directions.append(int(sign[0]))
        groups = [[0]]
        for k in range(1, len(directions)):
            same = self.merge_segments and directions[k] == directions[k - 1]
            (groups[-1].append(k) if same else groups.append([k]))
        out = []
        b = contour.boundaries
        for g in groups:
            sigma = directions[g[0]]
            pieces, ends = [], []
            for k in g:
                _, th, d1, d2 = self.trajectory.nodes[k]
                dm = d1[:, [m]]
                rel1 = d1[:, sl] / dm
                rel2 = (d2[:, sl] - rel1 * d2[:, [m]]) / dm**2
                x, y, dy, ddy = th[:, m], th[:, sl], rel1, rel2
                if sigma < 0:
                    x, y, dy, ddy = x[::-1], y[::-1], dy[::-1], ddy[::-1]
                pieces.append(QuinticHermite(x, y, dy, ddy))
                ends.append(float(th[-1, m]))
            xs = np.concatenate([[p.x_min, p.x_max] for p in pieces])
            out.append(MasterSegment(float(b[g[0]]), float(b[g[-1] + 1]), sigma, float(xs.min()), float(xs.max()),
                                     tuple(g), tuple(pieces), tuple(ends[:-1])))
        return out

    # ------------------------------------------------------------------ lookup
    def segment_at(self, t: float) -> int:
        """Index of the master segment active at time ``t`` (by the schedule)."""
        i = 0
        for j, s in enumerate(self._starts):
            if t >= s:
                i = j
        return i

    def saturate(self, seg: MasterSegment, q_m):
        """Smoothly saturated master angle x = sat(q_m) and its first two derivatives.

        Works on a scalar or an array of master angles.
        """
        q_m = np.asarray(q_m, dtype=float)
        w = self.margin
        bound = np.where(q_m > seg.q_max, seg.q_max, np.where(q_m < seg.q_min, seg.q_min, q_m))
        outside = bound != q_m
        th = np.where(outside, np.tanh((q_m - bound) / w), 0.0)
        x = np.where(outside, bound + w * th, q_m)
        d1 = np.where(outside, 1.0 - th * th, 1.0)
        d2 = np.where(outside, -2.0 * th * (1.0 - th * th) / w, 0.0)
        return x, d1, d2

    def lookup(self, t: float, q_m: float, piece=None):
        """Desired slave values at the measured master angle ``q_m`` at time ``t``.

        The lookup is the function ``r(q_m) = q_sd(sat(q_m))``: inside the segment's
        range it is the table itself, beyond it the slaves are held (within the band
        ``margin``) at the segment's end values. It returns r and its derivatives
        with respect to the measured q_m, chain rule through the saturation
        included (``psc-law.md``), so that a law built on them, and its Jacobian,
        are one function beyond the range as inside it.

        Parameters
        ----------
        piece : int, optional
            The active piece of the segment (a simulation's discrete mode, see the
            module docstring); default: the one whose range holds ``q_m``.

        Returns
        -------
        seg : MasterSegment
        q_sd, dq_sd, ddq_sd : (n,) arrays
            r, dr/dq_m and d2r/dq_m2 at the measured master angle.
        """
        seg = self.segments[self.segment_at(t)]
        x, s1, s2 = self.saturate(seg, q_m)
        x, s1, s2 = float(x), float(s1), float(s2)
        k = int(seg.piece_at(x)) if piece is None else piece
        v, d, dd = seg.pieces[k].eval3(x)
        return seg, v, d * s1, dd * (s1 * s1) + d * s2

    def junction(self, t: float, piece: int):
        """Master angle at which the active segment's ``piece`` ends (None for its last) and the direction."""
        seg = self.segments[self.segment_at(t)]
        return (seg.junctions[piece] if piece < len(seg.junctions) else None), seg.direction

    def sample(self, t, q_m):
        """Vectorised :meth:`lookup` over samples: r, r', r'' each (N, n) and directions (N,).

        The piece of a merged segment is the one whose range holds the sample's
        (saturated) master angle.
        """
        t = np.atleast_1d(t)
        q_m = np.atleast_1d(q_m)
        idx = np.searchsorted(np.asarray(self._starts), t, side="right") - 1
        idx = np.clip(idx, 0, len(self.segments) - 1)
        n = self.robot.n_slaves
        v, d, dd = (np.empty((len(t), n)) for _ in range(3))
        sigma = np.empty(len(t), dtype=int)
        for i, seg in enumerate(self.segments):
            sel = idx == i
            if not sel.any():
                continue
            x, s1, s2 = self.saturate(seg, q_m[sel])
            k = seg.piece_at(x)
            vv, dv, ddv = (np.empty((len(x), n)) for _ in range(3))
            for j, sp in enumerate(seg.pieces):
                pj = k == j
                if pj.any():
                    vv[pj], dv[pj], ddv[pj] = sp.derivatives(x[pj])
            v[sel] = vv
            d[sel] = dv * s1[:, None]
            dd[sel] = ddv * (s1 * s1)[:, None] + dv * s2[:, None]
            sigma[sel] = seg.direction
        return v, d, dd, sigma

    def describe(self) -> str:
        """Where the master's motion is split, one line per segment (for docs and reports)."""
        lines = []
        for i, s in enumerate(self.segments):
            segs = ", ".join(str(k + 1) for k in s.contour_segments)
            lines.append(f"master segment {i + 1}: t = {s.t_start:.2f}..{s.t_end:.2f} s, "
                         f"direction {'+' if s.direction > 0 else '-'}, q_m in [{s.q_min:.4f}, {s.q_max:.4f}] rad, "
                         f"contour segment(s) {segs}")
        return "\n".join(lines)
