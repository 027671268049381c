"""Meshcat visualisation: the arm, the desired contour and the live end-effector trace.

- :class:`MeshcatServer` starts, reports and stops a meshcat server process;
- :class:`MeshcatScene` draws runs into a viewer (one colour per label), replays
  them as a Meshcat animation, exports static HTML and notebook cells;
- :class:`MeshcatTrace` is the simulation observer (``on_start``, ``on_log``,
  ``on_finish``) that draws a run while it is computed;
- :func:`viewer_scene` is the scene the commands and ``pdsc.Run.show`` use: errors
  magnified (x50 by default, as in the path figures), a legend, the camera on the contour;
- :func:`study_observers` gives :func:`pdsc.experiments.study.run_study` a live viewer;
- :func:`serve_until_interrupt` keeps the viewer up for the user until Ctrl-C.
"""

from __future__ import annotations

import sys
import time

from dataclasses import replace

from pdsc.plotting import MAGNIFICATION
from pdsc.util.extras import require_extra

require_extra("viewer", "meshcat", feature="the Meshcat viewer")

# The viewer's modules import meshcat: checked above, so that its absence is one line.
from pdsc.viz.camera import CameraFrame, CameraView
from pdsc.viz.geometry import magnify, tube_mesh
from pdsc.viz.scene import DEFAULT_PALETTE, MeshcatScene, RunTrace, SceneStyle
from pdsc.viz.server import MeshcatServer, MeshcatServerError
from pdsc.viz.trace import LiveDrawing, MeshcatTrace

__all__ = [
    "CameraFrame",
    "CameraView",
    "DEFAULT_PALETTE",
    "LiveDrawing",
    "MeshcatScene",
    "MeshcatServer",
    "MeshcatServerError",
    "MeshcatTrace",
    "RunTrace",
    "SceneStyle",
    "serve_until_interrupt",
    "study_observers",
    "tube_mesh",
    "magnify",
    "viewer_scene",
]


def viewer_scene(magnify=MAGNIFICATION, camera=CameraView(fit_to="contour"), style=SceneStyle(), **kwargs):
    """A :class:`MeshcatScene` as the viewer commands draw it.

    Each trace is drawn as desired + ``magnify`` x (actual - desired), with the
    desired contour and a legend of the controllers' colours, and the camera
    frames the contour (not the whole arm).

    Parameters
    ----------
    magnify : float
        Default :data:`pdsc.plotting.MAGNIFICATION`, the path figures' factor; 1 draws
        the traces where the end effector was.
    camera : CameraView
    style : SceneStyle
        Its ``magnify`` and ``legend`` are replaced.
    **kwargs
        Passed to :class:`MeshcatScene` (``server``, ``zmq_url``, ...).
    """
    return MeshcatScene(camera=camera, style=replace(style, magnify=float(magnify), legend=True), **kwargs)


def study_observers(scene: MeshcatScene | None = None, live: LiveDrawing = LiveDrawing(), stream=None,
                    magnify=MAGNIFICATION):
    """A viewer for a study: the scene, and the ``observers_for`` that ``run_study`` takes.

    Each (contour, controller) run is drawn by its own :class:`MeshcatTrace`,
    grouped by contour: a controller keeps its colour on every contour, and the
    viewer shows the contour being run (the others stay in its scene tree).

    Parameters
    ----------
    scene : MeshcatScene, optional
        Default: a new :func:`viewer_scene` with its own server.
    live : LiveDrawing
    stream : file, optional
        Where the viewer's URL is printed, right away so that the runs can be
        watched (default ``sys.stdout``).
    magnify : float
        Magnification of the new scene's traces (see :func:`viewer_scene`).

    Returns
    -------
    scene : MeshcatScene
    observers_for : callable
        ``observers_for(contour, controller) -> [MeshcatTrace]``; the contour may be
        a name or an object with a ``name``.
    """
    scene = viewer_scene(magnify) if scene is None else scene
    print(f"Meshcat viewer: {scene.url}", file=sys.stdout if stream is None else stream, flush=True)

    def observers_for(contour, controller):
        return [MeshcatTrace(scene, live, group=contour if isinstance(contour, str) else contour.name)]

    return scene, observers_for


def serve_until_interrupt(scene: MeshcatScene, stream=None, poll_interval=0.5) -> bool:
    """Print the viewer's URL and keep the server up until Ctrl-C, then close the scene.

    The replay animation of the finished runs is loaded first (not playing).

    Parameters
    ----------
    scene : MeshcatScene
    stream : file, optional
        Where to print (default ``sys.stdout``).
    poll_interval : float
        Seconds between checks that the server is still alive.

    Returns
    -------
    bool
        True when the user interrupted, False when the server process ended by
        itself (it was killed, say).
    """
    out = sys.stdout if stream is None else stream
    # Everything from the first line that invites Ctrl-C on is inside the try: a SIGINT
    # that arrives while the prompt is still being written (the reader has it, this
    # process has not returned from write()) must stop the viewer like any later one.
    try:
        scene.replay(play=False)
        print(f"Meshcat viewer: {scene.url}", file=out)
        for label, color in scene.legend().items():
            print(f"  {label}: {color}", file=out)
        print("Serving; press Ctrl-C to stop.", file=out, flush=True)
        while scene.server is None or scene.server.running:
            time.sleep(poll_interval)
        print("The meshcat server has stopped.", file=out, flush=True)
        return False
    except KeyboardInterrupt:
        print("Stopped.", file=out, flush=True)
        return True
    finally:
        scene.close()
