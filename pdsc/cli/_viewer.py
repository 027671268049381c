"""The Meshcat options shared by ``pdsc study`` and ``pdsc view``."""

from __future__ import annotations

from pdsc.plotting import MAGNIFICATION
from pdsc.cli._args import positive_float, writable_file

__all__ = ["add_viewer_arguments", "new_scene", "viewer", "export_viewer", "close_viewer"]


def add_viewer_arguments(p):
    p.add_argument("--meshcat", action="store_true",
                   help="show the runs live in Meshcat (runs serially), then keep the viewer up until Ctrl-C")
    p.add_argument("--html", type=writable_file, default=None, metavar="FILE",
                   help="write the finished scene (arm, contours, traces, replay) as a static HTML file")
    p.add_argument("--realtime", type=positive_float, default=None, metavar="SPEED",
                   help="with --meshcat, pace the runs to SPEED x real time")
    p.add_argument("--magnify", type=positive_float, default=MAGNIFICATION, metavar="K",
                   help=f"draw each trace as desired + K x (actual - desired) (default {MAGNIFICATION:g}, as in the "
                        "path figures; 1: true scale)")
    p.add_argument("--host", default="127.0.0.1", metavar="ADDRESS",
                   help="address the viewer's web page listens on (default 127.0.0.1: this machine only); "
                        "0.0.0.0 shares it with the network, where anyone who reaches it can send it commands")


def new_scene(args):
    """The Meshcat scene (with its own server) the viewer options ask for (:func:`pdsc.viz.viewer_scene`)."""
    from pdsc.viz import viewer_scene
    return viewer_scene(args.magnify, host=args.host)


def viewer(args):
    """The scene and ``observers_for`` the viewer options ask for; (None, None) without them."""
    if not (args.meshcat or args.html):
        return None, None
    from pdsc.viz import LiveDrawing, study_observers
    return study_observers(new_scene(args), live=LiveDrawing(realtime=args.realtime))


def export_viewer(args, scene):
    """Write the static HTML of a scene made by :func:`viewer` (with ``--html``), whole or not at all."""
    if scene is not None and args.html:
        scene.save_html(args.html)
        print(f"static scene written to {args.html}", flush=True)


def close_viewer(args, scene, export=True):
    """Export (``export``: :func:`export_viewer`) and/or serve (until Ctrl-C) a scene made by
    :func:`viewer`, then stop its server."""
    if scene is None:
        return
    if export:
        export_viewer(args, scene)
    if args.meshcat:
        from pdsc.viz import serve_until_interrupt
        serve_until_interrupt(scene)
    else:
        scene.close()
