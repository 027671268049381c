"""The Meshcat options shared by ``pdsc study`` and ``pdsc view``."""

from __future__ import annotations


def add_viewer_arguments(p):
    p.add_argument("--meshcat", action="store_true",
                   help="show the runs live in Meshcat (runs serially), then keep the viewer up until Ctrl-C")
    p.add_argument("--html", default=None, metavar="FILE",
                   help="write the finished scene (arm, contours, traces, replay) as a static HTML file")
    p.add_argument("--realtime", type=float, default=None, metavar="SPEED",
                   help="with --meshcat, pace the runs to SPEED x real time")


def viewer(args):
    """The scene and ``observers_for`` the viewer options ask for; (None, None) without them."""
    if not (args.meshcat or args.html):
        return None, None
    from ..viz import LiveDrawing, study_observers
    return study_observers(live=LiveDrawing(realtime=args.realtime))


def close_viewer(args, scene):
    """Export and/or serve (until Ctrl-C) a scene made by :func:`viewer`, then stop its server."""
    if scene is None:
        return
    if args.html:
        scene.save_html(args.html)
        print(f"static scene written to {args.html}", flush=True)
    if args.meshcat:
        from ..viz import serve_until_interrupt
        serve_until_interrupt(scene)
    else:
        scene.close()
