"""``pdsc view``: runs of one contour drawn live in Meshcat, then kept up until Ctrl-C."""

from __future__ import annotations

from pdsc.util.progress import add_quiet_argument, progress_bar, study_callback
from pdsc.cli._viewer import add_viewer_arguments, close_viewer, new_scene
from pdsc.cli.study import add_arm_arguments, add_run_arguments, config_from_args

__all__ = ["register", "run"]


def register(sub):
    p = sub.add_parser("view", help="watch runs live in Meshcat: the arm, the desired contour and the traces",
                       description="Run the chosen controllers on one contour (default: the circle, all four "
                                   "controllers) while Meshcat draws the arm and each end-effector trace live; "
                                   "then keep the viewer up until Ctrl-C (--no-serve: exit at once, e.g. with "
                                   "--html). Nothing else is written.")
    add_run_arguments(p, ["circle"])
    p.set_defaults(default_contours=["circle"])
    add_viewer_arguments(p)
    p.add_argument("--no-serve", action="store_true", help="do not keep the viewer up after the runs")
    add_quiet_argument(p)
    add_arm_arguments(p)
    p.set_defaults(func=run)


def run(args):
    from pdsc.experiments.outputs import format_tables
    from pdsc.experiments.study import run_study
    from pdsc.viz import LiveDrawing, study_observers
    args.meshcat = not args.no_serve
    config = config_from_args(args)
    robot = config.load_robot()
    scene, observers_for = study_observers(new_scene(args), live=LiveDrawing(realtime=args.realtime))
    try:
        with progress_bar(len(config.contours) * len(config.controllers), "pdsc view",
                          enabled=not args.quiet) as bar:
            results = run_study(config, study_callback(bar), observers_for, robot=robot)
        print(format_tables(results, robot.joint_names))
    finally:
        close_viewer(args, scene)
    return 1 if any(c.error for c in results) else 0
