"""``pdsc stability``: the conditions of the stability theorem, Eq. (15), along the paper's contours.

For each contour, the desired joint trajectory is sampled in time, the slave
gains are taken from the paper's presets (entries 2..n+1 of Kp, Kd and B) and
every condition is evaluated at every sample, with K given or chosen by
:func:`pdsc.control.stability.suggest_K`. See :mod:`pdsc.control.stability` for the forms checked.

Exit status 0, or with ``--strict`` 1 if a condition fails somewhere; bad input
exits with 2 through :func:`pdsc.cli.main`.
"""

from __future__ import annotations


import numpy as np

from pdsc.motion.contours import PAPER_CONTOURS, paper_contour
from pdsc.control.laws import GAIN_PRESETS, gain_preset
from pdsc.errors import GainError
from pdsc.model.robot import load_robot
from pdsc.control.stability import CONDITIONS, READINGS, SHARP, conditions_along
from pdsc.motion.trajectory import IKOptions, JointTrajectory
from pdsc.util.files import atomic_write
from pdsc.util.validation import make_dir
from pdsc.cli._args import creatable_dir, positive_float
from pdsc.cli.study import add_arm_argument

__all__ = ["register", "check_contour", "run"]


def _K_value(text):
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        raise GainError(f"--K must be a number > 0 (K = VALUE I) or 'auto', got {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise GainError(f"--K must be a number > 0 (K = VALUE I) or 'auto', got {text!r}")
    return value


def register(subparsers):
    parser = subparsers.add_parser(
        "stability", help="check the stability theorem's conditions, Eq. (15), along the paper's contours",
        description="Evaluate the five conditions of the stability theorem (Eq. 15) of Ouyang & Pano at every "
                    "sample of a contour's desired trajectory, with the paper's slave gains and a constant K, "
                    "and report per condition whether it holds, its worst margin and where it first fails. "
                    "Positive definiteness of the non-symmetric Kps(I+BT), Kds(I+BT) is checked on their "
                    "symmetric parts.")
    parser.add_argument("--contour", nargs="+", default=list(PAPER_CONTOURS), choices=list(PAPER_CONTOURS),
                        metavar="NAME", help=f"contours ({', '.join(PAPER_CONTOURS)}; default all)")
    parser.add_argument("--gains", choices=list(GAIN_PRESETS), default=None,
                        help="gain preset of Sec. 5.1.4 (default: the contour's own type)")
    parser.add_argument("--K", type=str, default="auto", metavar="VALUE",
                        help="K = VALUE I, VALUE > 0; 'auto' (default): the K = k I maximising the smallest "
                             "margin of the K-dependent conditions 2, 4, 5")
    parser.add_argument("--reading", choices=READINGS, default="derived",
                        help="form of conditions 2, 4, 5: derived from Eqs. (26), (28) (default) or as printed")
    parser.add_argument("--rate", type=positive_float, default=1000.0, metavar="HZ",
                        help="samples per second of the desired trajectory (default 1000)")
    add_arm_argument(parser)
    parser.add_argument("--elbow", type=int, choices=(1, -1), default=1,
                        help="elbow branch of the inverse kinematics (sign of q2; default +1)")
    parser.add_argument("--out", type=creatable_dir, default=None, metavar="DIR",
                        help="write stability_<contour>.json (every sample) and stability_<contour>.png to DIR")
    parser.add_argument("--strict", action="store_true",
                        help="exit with status 1 if any of the five conditions fails at some sample")
    parser.set_defaults(func=run)


def check_contour(robot, name, gains_name=None, K="auto", reading="derived", rate=1000.0, elbow=1):
    """The conditions along one paper contour: (report, k, suggestion or None)."""
    contour = paper_contour(name)
    trajectory = JointTrajectory(robot, contour, options=IKOptions(elbow=elbow))
    return conditions_along(trajectory, gain_preset(gains_name or contour.kind), K, reading, rate)


def _table(rows):
    head = f"{'contour':12} {'K = k I':>10} " + " ".join(f"{c:>16}" for c in CONDITIONS + (SHARP,))
    lines = [head, "-" * len(head)]
    for name, report, k in rows:
        cells = []
        for c in report.conditions:
            cells.append(f"{'yes' if c.holds else 'NO'} {c.worst:>12.4g}")
        lines.append(f"{name:12} {k:10.4g} " + " ".join(f"{c:>16}" for c in cells))
    lines.append("each cell: holds at every sample, and the worst margin (N m/rad)")
    return "\n".join(lines)


def run(args) -> int:
    K = _K_value(args.K)
    robot = load_robot(args.arm, locked_joints=args.locked_joints)
    if args.out is not None:
        make_dir(args.out, "--out")
    rows = []
    for name in args.contour:
        report, k, suggestion = check_contour(robot, name, args.gains, K, args.reading, args.rate, args.elbow)
        print(f"== {name}: K = {k:.6g} I" + (" (suggested)" if suggestion else ""))
        if suggestion is not None and suggestion.reason:
            print(f"K suggestion: {suggestion.reason}")
        print(report.summary_text())
        print()
        rows.append((name, report, k))
        if args.out is not None:
            report.to_json(args.out / f"stability_{name}.json")
            fig = report.plot(title=f"{name}: stability conditions, Eq. (15), K = {k:.4g} I, {args.reading} reading")
            with atomic_write(args.out / f"stability_{name}.png", "wb") as fh:
                fig.savefig(fh, format="png", dpi=120)
            import matplotlib.pyplot as plt

            plt.close(fig)
    print(_table(rows))
    if args.out is not None:
        print(f"wrote stability_<contour>.json and .png for {len(rows)} contour(s) to {args.out}")
    if args.strict and not all(report.holds_all for _, report, _ in rows):
        return 1
    return 0
