"""``pdsc arms``: the registry table (every named arm, its placements, gains and contour errors)."""

from __future__ import annotations


from pdsc.motion.contours import PAPER_CONTOURS
from pdsc.control.laws import CONTROLLERS
from pdsc.util.files import write_json
from pdsc.util.progress import add_quiet_argument, progress_bar
from pdsc.model.robot import REGISTRY
from pdsc.experiments.config import StudyConfig
from pdsc.cli._args import positive_float, positive_int, writable_file

__all__ = ["register", "run"]


def register(sub):
    p = sub.add_parser("arms", help="the registry table: each named arm's placements, gains and contour errors",
                       description="Run the study (pdsc study --arm NAME, without its figures and stability "
                                   "section) on every arm of the registry and print, as Markdown tables, each "
                                   "arm's joints, master, task, the scale at which each contour places, the range "
                                   "of the gains' Kp and each controller's mean contour error on each placed "
                                   "contour. Exit status 0, or 1 if a run diverged.")
    p.add_argument("--arm", nargs="+", choices=list(REGISTRY), default=list(REGISTRY),
                   help="arms of the registry (default: all)")
    p.add_argument("--contour", nargs="+", choices=list(PAPER_CONTOURS), default=list(PAPER_CONTOURS))
    p.add_argument("--controller", nargs="+", choices=list(CONTROLLERS), default=list(CONTROLLERS))
    p.add_argument("--t-end", type=positive_float, default=None, help="cut every run at this time (a quick table)")
    p.add_argument("--jobs", type=positive_int, default=1, help="local worker processes per arm (default 1)")
    p.add_argument("--json", type=writable_file, default=None, metavar="FILE", help="also write the table as JSON records")
    add_quiet_argument(p)
    p.set_defaults(func=run)


def run(args):
    from pdsc.experiments.registry_table import registry_table
    total = len(args.arm) * len(args.contour) * len(args.controller)
    with progress_bar(total, "pdsc arms", enabled=not args.quiet) as bar:
        def progress(arm, done, n, case):
            bar.update(1, postfix=f"{arm} {case.contour} {case.controller}")
            if case.error:
                bar.write(f"{arm} {case.contour} {case.controller}: DIVERGED: {case.error}")
        table = registry_table(args.arm, args.contour, args.controller, args.t_end, StudyConfig(jobs=args.jobs),
                               progress)
    print(table.to_markdown())
    if args.json:
        frame = table.to_frame()
        args.json.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.json, frame.to_dict(orient="records"), indent=1, default=str)
    return 1 if any(r.diverged for r in table.rows) else 0
