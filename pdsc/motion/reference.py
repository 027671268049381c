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
roughly doubles the errors, see ``docs/readings.md#segment-merging``). With ``merge_segments=False``
every contour segment is a position-domain segment of its own. The active segment is decided
by time (the segment schedule, ``docs/readings.md#segment-schedule``);
the measured master position is saturated smoothly to the segment's range
before the lookup. A simulation fixes the segment for each solver run, the one
scheduled at the run's start (``segment`` of :meth:`PositionDomainReference.evaluate`): a
run ends at a segment's end, and its closing instant must still be evaluated in
that segment, not in the next one (whose table differs there where the master
has not reached the turning point: a right-hand side discontinuous at the very
point the solver must land on, where its step underflowed).

**Reading** (``reversal_blend``, ``docs/readings.md#reversal-blend``): at a master reversal the schedule hands the
lookup over from one segment to the next, but the measured master may not have
reached the turning point yet: friction and gravity hold it short, by 0.6 mrad
(Kp_m e_m ~ f_s) on SO-100's diamond at t = 3 s and by 0.8 and 1.2 mrad at the
paper's zigzag's turns at t = 1 and 3 s. There the two segments' tables differ,
q_sd by about (q_sd,new' - q_sd,old') times the shortfall (2.7 mrad on that
diamond), and q_sd' changes sign. With the default, ``reversal_blend=0``, the
lookup switches at the instant: the solver restarts there, and e_s jumps by that
difference (the reading of the independent reproduction too,
``tests/test_independent_reproduction.py``). With ``reversal_blend > 0`` the
hand-over is blended over that many seconds after the segment's start, with the
quintic law of Eq. (41), beta(t) from 0 to 1 with zero first and second
derivatives at both ends:

    r = (1 - beta) r_old(q_m) + beta r_new(q_m),   sigma = (1 - beta) sigma_old + beta sigma_new,

so r, r', r'' and the law are C2 in time across the switch and at the switch
equal to the old segment's: e_s does not jump when a segment starts. r depends
on t during the blend, and the relative derivative of the desired slave motion
along the run gains r_t / w, r_t = beta' (r_new - r_old)
(:meth:`PositionDomainReference.evaluate`). Where the master has passed the
turning point, both tables hold the same end values and the blend changes
nothing. On the paper's study a blend of 0.02 s lowers PDC-PD's mean contour
error on the zigzag from 0.265 to 0.153 mm and on the diamond raises it from
0.131 to 0.138 mm; PDSC's moves by less than 1 % (``pdsc study --reversal-blend 0.02``).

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

from pdsc.motion.contours import quintic
from pdsc.errors import SegmentError
from pdsc.motion.interpolation import QuinticHermite
from pdsc.util.validation import check_number

__all__ = ["MasterSegment", "PositionDomainReference"]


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
    trajectory : pdsc.motion.trajectory.JointTrajectory
    margin : float
        Width w (rad) of the smooth saturation of the measured master angle beyond
        the segment's range: ``x -> q_max + w * tanh((x - q_max) / w)`` (C2 at the
        bound, identity inside). **Reading** (``docs/readings.md#lookup-saturation``): beyond its range the
        reference holds the segment's end values. A hard clamp (w -> 0) makes the
        right-hand side discontinuous and stiff solvers stall, so the band has a
        width; inside it the path's polynomial runs on past the segment's end by up
        to w |q_s'|, and |q_s'| reaches about 5 at the zigzag's end. The band must
        therefore be narrow against the contour errors being measured (0.1 mm):
        w = 1e-3 rad sends the end effector about 2 mm past the contour's end, the
        default w = 2e-5 rad about 0.05 mm, and it stays narrow against the master's
        overshoot where it passes a segment's end (on the paper's zigzag under PDSC,
        0.48 mrad at 2 s and 0.85 mrad at the contour's end; at 1 s and 3 s it stops
        0.81 and 1.18 mrad short instead, see ``reversal_blend``), so the slaves are
        held over practically the whole overshoot.
    min_master_rate : float
        Smallest |dq_m/du| (rad per unit path parameter) accepted inside a segment;
        below it the master is taken to stall or reverse there.
    merge_segments : bool
        Merge consecutive contour segments with the same master direction into one
        position-domain segment (the default; see the module docstring).
    reversal_blend : float
        Duration (s) of the hand-over from one segment to the next at a master
        reversal (**Reading**, see the module docstring); 0 (the default)
        switches at the instant. It must be shorter than every segment after the first.
    """

    def __init__(self, trajectory, margin=2e-5, min_master_rate=1e-6, merge_segments=True, reversal_blend=0.0):
        self.trajectory = trajectory
        self.robot = trajectory.robot
        self.margin = float(margin)
        self.min_master_rate = float(min_master_rate)
        self.merge_segments = bool(merge_segments)
        self.reversal_blend = check_number("reversal_blend", reversal_blend, low=0.0)
        self.segments = self._build()
        self._starts = [s.t_start for s in self.segments]
        for k, s in enumerate(self.segments[1:], start=2):
            if self.reversal_blend >= s.t_end - s.t_start:
                raise SegmentError(
                    f"reversal_blend = {self.reversal_blend:g} s is not shorter than master segment {k} "
                    f"(t = {s.t_start:.3f} .. {s.t_end:.3f} s); choose a shorter blend")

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
        """Desired slave values at the measured master angle ``q_m`` on the segment active at ``t``.

        The lookup is the function ``r(q_m) = q_sd(sat(q_m))``: inside the segment's
        range it is the table itself, beyond it the slaves are held (within the band
        ``margin``) at the segment's end values. It returns r and its derivatives
        with respect to the measured q_m, chain rule through the saturation
        included (``docs/readings.md#lookup-saturation``), so that a law built on them, and its Jacobian,
        are one function beyond the range as inside it. The hand-over at a
        reversal is :meth:`evaluate`'s.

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
        return (seg,) + self._table(seg, q_m, piece)

    def _table(self, seg, q_m, piece):
        x, s1, s2 = self.saturate(seg, q_m)
        x, s1, s2 = float(x), float(s1), float(s2)
        k = int(seg.piece_at(x)) if piece is None else piece
        v, d, dd = seg.pieces[k].eval3(x)
        return v, d * s1, dd * (s1 * s1) + d * s2

    def blend_weight(self, t, k):
        """The hand-over weight beta of segment ``k`` at time(s) ``t`` and d(beta)/dt (module docstring).

        beta = 1 after the blend, on the first segment and with ``reversal_blend=0``.
        """
        tau = self.reversal_blend
        if k == 0 or tau == 0:
            return np.ones_like(np.asarray(t, dtype=float)), np.zeros_like(np.asarray(t, dtype=float))
        b, db, _ = quintic(np.clip((np.asarray(t, dtype=float) - self.segments[k].t_start) / tau, 0.0, 1.0))
        return b, db / tau

    def evaluate(self, t: float, q_m: float, pieces=None, segment=None):
        """The reference the position-domain laws use at ``t``: :meth:`lookup` with the hand-over at a reversal.

        Parameters
        ----------
        pieces : sequence of int, optional
            The active piece of every segment (the simulation's mode); default: by ``q_m``.
        segment : int, optional
            The active segment (the simulation's mode for a solver run, see the module
            docstring); default: the one scheduled at ``t``.

        Returns
        -------
        sigma : float
            The direction, blended from the old segment's to the new one's.
        q_sd, dq_sd, ddq_sd : (n,) arrays
            r, dr/dq_m, d2r/dq_m2.
        r_t, r_tq : (n,) arrays
            dr/dt and d2r/(dt dq_m), non-zero only during a hand-over.
        """
        k = self.segment_at(t) if segment is None else segment
        seg = self.segments[k]
        v, d, dd = self._table(seg, q_m, None if pieces is None else pieces[k])
        beta, dbeta = (float(x) for x in self.blend_weight(t, k))
        if beta == 1.0:
            zero = np.zeros_like(v)
            return float(seg.direction), v, d, dd, zero, zero
        old = self.segments[k - 1]
        va, da, dda = self._table(old, q_m, None if pieces is None else pieces[k - 1])
        sigma = old.direction + beta * (seg.direction - old.direction)
        return (sigma, va + beta * (v - va), da + beta * (d - da), dda + beta * (dd - dda),
                dbeta * (v - va), dbeta * (d - da))

    def junction(self, t: float, piece: int, segment=None):
        """Master angle at which the active segment's ``piece`` ends (None for its last) and the direction.

        ``segment`` as in :meth:`evaluate`."""
        seg = self.segments[self.segment_at(t) if segment is None else segment]
        return (seg.junctions[piece] if piece < len(seg.junctions) else None), seg.direction

    def sample(self, t, q_m):
        """Vectorised :meth:`evaluate` over samples: r, r', r'' each (N, n) and directions (N,).

        The piece of a merged segment is the one whose range holds the sample's
        (saturated) master angle; the direction is the scheduled segment's.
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
            v[sel], d[sel], dd[sel] = self._tables(seg, q_m[sel])
            sigma[sel] = seg.direction
            beta = self.blend_weight(t[sel], i)[0]
            mix = beta < 1.0
            if mix.any():
                rows = np.flatnonzero(sel)[mix]
                b = beta[mix][:, None]
                for out, old in zip((v, d, dd), self._tables(self.segments[i - 1], q_m[rows])):
                    out[rows] = old + b * (out[rows] - old)
        return v, d, dd, sigma

    def _tables(self, seg, q_m):
        """:meth:`_table` over an array of master angles, pieces by position."""
        n = self.robot.n_slaves
        x, s1, s2 = self.saturate(seg, q_m)
        k = seg.piece_at(x)
        vv, dv, ddv = (np.empty((len(x), n)) for _ in range(3))
        for j, sp in enumerate(seg.pieces):
            pj = k == j
            if pj.any():
                vv[pj], dv[pj], ddv[pj] = sp.derivatives(x[pj])
        return vv, dv * s1[:, None], ddv * (s1 * s1)[:, None] + dv * s2[:, None]

    def describe(self) -> str:
        """Where the master's motion is split, one line per segment (for docs and reports)."""
        lines = []
        for i, s in enumerate(self.segments):
            segs = ", ".join(str(k + 1) for k in s.contour_segments)
            lines.append(f"master segment {i + 1}: t = {s.t_start:.2f}..{s.t_end:.2f} s, "
                         f"direction {'+' if s.direction > 0 else '-'}, q_m in [{s.q_min:.4f}, {s.q_max:.4f}] rad, "
                         f"contour segment(s) {segs}")
        return "\n".join(lines)
