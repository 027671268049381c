"""The simulation observer that draws a run live in a Meshcat scene.

The simulator calls ``on_start`` once before integrating, ``on_log`` with every
chunk of newly logged samples, and ``on_finish`` with the whole log (also when
the run diverged). Drawing costs a round trip to the server per object, so
``on_log`` only buffers, and redraws when enough wall time has passed (or
enough samples have come); it can also hold the simulation back to real time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pdsc.errors import PdscError
from pdsc.viz.scene import MeshcatScene

__all__ = ["LiveDrawing", "MeshcatTrace"]


@dataclass(frozen=True)
class LiveDrawing:
    """When the live trace is redrawn, and how fast the run may go.

    Parameters
    ----------
    redraw_interval : float or None
        Redraw at most this often (wall seconds); None: no time criterion.
    redraw_every : int or None
        Redraw as soon as this many samples wait (a count, independent of the
        machine's speed; useful for recordings and tests); None: no count
        criterion. With both None every ``on_log`` call redraws.
    realtime : float or None
        Pace the run at this many simulated seconds per wall second (1.0: real
        time) by sleeping in ``on_log``; None: as fast as it computes.
    """

    redraw_interval: float | None = 0.05
    redraw_every: int | None = None
    realtime: float | None = None

    def __post_init__(self):
        if self.redraw_interval is not None and not self.redraw_interval >= 0:
            raise PdscError(f"redraw_interval {self.redraw_interval!r} must be >= 0 s or None")
        if self.redraw_every is not None and int(self.redraw_every) < 1:
            raise PdscError(f"redraw_every {self.redraw_every!r} must be >= 1 sample or None")
        if self.realtime is not None and not self.realtime > 0:
            raise PdscError(f"realtime {self.realtime!r} must be > 0 (simulated s per wall s) or None")


class MeshcatTrace:
    """Simulation observer drawing each run into a :class:`MeshcatScene`.

    One observer serves any number of consecutive runs: each ``on_start`` begins
    a run under its label (its own colour), and earlier runs stay in the scene.

    Parameters
    ----------
    scene : MeshcatScene
    live : LiveDrawing
    group : str, optional
        Group of the runs in the scene (the contour), see :meth:`MeshcatScene.add_run`.
    clock : callable
        Wall clock in seconds (``time.perf_counter``); replaceable for tests.
    sleep : callable
        Used for real-time pacing (``time.sleep``).
    """

    def __init__(self, scene: MeshcatScene, live: LiveDrawing = LiveDrawing(), group=None, clock=time.perf_counter,
                 sleep=time.sleep):
        self.scene = scene
        self.live = live
        self.group = group
        self._clock = clock
        self._sleep = sleep
        self.key: str | None = None
        self.redraws = 0
        self._pending: list[np.ndarray] = []
        self._n_pending = 0
        self._last_redraw = 0.0
        self._wall0 = 0.0
        self._t0: float | None = None

    def on_start(self, robot, desired_path_world, label) -> None:
        """Begin a run: draw its desired contour and its arm."""
        self.key = self.scene.add_run(robot, desired_path_world, label, self.group).key
        self.redraws = 0
        self._pending, self._n_pending = [], 0
        self._wall0 = self._last_redraw = self._clock()
        self._t0 = None

    def on_log(self, t, theta) -> None:
        """Take newly logged samples; redraw the trace and the arm when due."""
        if self.key is None:
            raise PdscError("MeshcatTrace.on_log called before on_start")
        t = np.asarray(t, dtype=float).reshape(-1)
        theta = np.asarray(theta, dtype=float)
        if theta.ndim != 2 or len(theta) != len(t):
            raise PdscError(f"run {self.key!r}: on_log got {len(t)} times and joint angles of shape "
                            f"{theta.shape}; expected a (k, nv) array with k = {len(t)}")
        if len(t) == 0:
            return
        self._pending.append(theta)
        self._n_pending += len(t)
        if self._t0 is None:
            self._t0 = float(t[0])
        now = self._clock()
        live = self.live
        due = ((live.redraw_interval is None and live.redraw_every is None)
               or (live.redraw_every is not None and self._n_pending >= live.redraw_every)
               or (live.redraw_interval is not None and now - self._last_redraw >= live.redraw_interval))
        if due:
            self.flush()
        if live.realtime is not None and np.isfinite(t[-1]):
            lag = self._wall0 + (float(t[-1]) - self._t0) / live.realtime - self._clock()
            if lag > 0:
                self._sleep(lag)

    def flush(self) -> None:
        """Draw the samples waiting, now."""
        if self._n_pending == 0:
            return
        theta = np.vstack(self._pending)
        self._pending, self._n_pending = [], 0
        self.scene.extend_trace(self.key, theta)
        self.redraws += 1
        self._last_redraw = self._clock()

    def on_finish(self, t, theta) -> None:
        """Redraw the run from its whole log (and prepare its replay animation)."""
        if self.key is None:
            raise PdscError("MeshcatTrace.on_finish called before on_start")
        self._pending, self._n_pending = [], 0
        self.scene.finish_run(self.key, t, theta)
