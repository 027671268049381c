"""``pdsc check``: properties P1-P3 of an arm's dynamics (see :mod:`pdsc.model.properties`).

Exit status 0 if every property holds within the tolerance, 1 if one fails;
bad input (a missing or invalid URDF, an unknown frame or master) exits with 2
through :func:`pdsc.cli.main`.
"""

from __future__ import annotations


from pdsc.errors import PdscError
from pdsc.util.files import write_json
import pdsc
from pdsc.model.properties import DEFAULT_FD_STEP, DEFAULT_TOL, DMDT_METHODS
from pdsc.cli.study import add_arm_argument
from pdsc.cli._args import alias, master_joint, nonnegative_float, nonnegative_int, positive_float, positive_int, writable_file

__all__ = ["register", "run"]


def register(subparsers):
    parser = subparsers.add_parser(
        "check", help="check properties P1-P3 of an arm's dynamics",
        description="Sample states within the joint limits and check, for the full matrices and the slave "
                    "blocks, P1 (M symmetric positive definite), P2 (dM/dt - 2C skew-symmetric) and P3 "
                    "(dM/dt = C + C^T), with dM/dt computed independently of C. Exit status 0 if all "
                    "hold within the tolerance, 1 otherwise, 2 on bad input.")
    parser.add_argument("positional_arm", nargs="?", default=None, metavar="NAME_OR_URDF",
                        help="the arm, as --arm (kept for the earlier spelling `pdsc check ARM`)")
    add_arm_argument(parser)
    alias(parser, parser.add_argument("--n-samples", type=positive_int, default=200,
                                      help="number of random states (default 200; also --samples)"), "--samples")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    parser.add_argument("--speed", type=nonnegative_float, default=2.0,
                        help="joint velocities are uniform in [-SPEED, SPEED] rad/s (default 2)")
    alias(parser, parser.add_argument("--dmdt-method", choices=DMDT_METHODS, default="rnea",
                                      help="dM/dt from RNEA derivatives (default) or central differences of M "
                                           "(also --dmdt)"), "--dmdt")
    parser.add_argument("--fd-step", type=positive_float, default=DEFAULT_FD_STEP,
                        help=f"central differences: displacement of the fastest joint in rad "
                             f"(default {DEFAULT_FD_STEP:g})")
    parser.add_argument("--tol", type=positive_float, default=None,
                        help="tolerance on the relative errors (default "
                             + ", ".join(f"{v:g} for {k}" for k, v in DEFAULT_TOL.items()) + ")")
    parser.add_argument("--json", type=writable_file, default=None, metavar="FILE",
                        help="also write the full report (every sample) as JSON to FILE")
    parser.add_argument("--ee-frame", default=None, metavar="NAME", help="end-effector frame (validated)")
    parser.add_argument("--master", type=master_joint, default=0, metavar="J",
                        help="master joint: index (0-based) or name (default 0, the first joint)")
    parser.set_defaults(func=run)


def run(args) -> int:
    if args.positional_arm is not None and args.arm is not None and args.positional_arm != args.arm:
        raise PdscError(f"two arms given: {args.positional_arm} and --arm {args.arm}; give one")
    report = pdsc.check(args.arm or args.positional_arm, ee_frame=args.ee_frame, master=args.master,
                        locked_joints=args.locked_joints, n_samples=args.n_samples, seed=args.seed, tol=args.tol,
                        speed=args.speed, dmdt_method=args.dmdt_method, fd_step=args.fd_step)
    print(report.to_text())
    if args.json is not None:
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise PdscError(f"cannot write the JSON report to {args.json}: {exc.strerror}") from None
        write_json(args.json, report.to_dict(), indent=1)
        print(f"JSON report written to {args.json}")
    return 0 if report.passed else 1
