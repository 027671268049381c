"""``pdsc urdf planar N``: the URDF of an N-link planar arm (see :mod:`pdsc.model.urdf_gen`)."""

from __future__ import annotations

from pdsc.cli._args import int_in, writable_file

__all__ = ["register", "run"]


def register(subparsers):
    parser = subparsers.add_parser("urdf", help="generate URDFs", description="Generate URDFs.")
    kinds = parser.add_subparsers(dest="kind", required=True, metavar="KIND")
    planar = kinds.add_parser(
        "planar", help="an N-link planar arm with the paper's link parameters",
        description="Write the URDF of an N-link planar arm (x-z plane, frame 'ee' at the tip) "
                    "with the paper's Table 1 link parameters, extended to N links by --rule.")
    planar.add_argument("n", type=int_in(2, 10), metavar="N", help="number of links, 2..10")
    planar.add_argument("--rule", choices=("scaled", "repeat"), default="scaled",
                        help="scaled: keep the paper's 1.3 m reach and 2.5 kg; repeat: inner links as the "
                             "paper's links 1-2, the last as its link 3 (default: scaled)")
    planar.add_argument("--name", help="robot name (default planar_<N>r)")
    planar.add_argument("--out", type=writable_file, metavar="FILE", help="write to FILE instead of printing")
    planar.set_defaults(func=run)


def run(args) -> int:
    # urdf_gen loads yourdfpy and lxml, which are slow to import: only this command needs them,
    # not every `pdsc` start.
    from pdsc.model.urdf_gen import PlanarArmParameters, planar_arm_urdf, write_planar_arm_urdf
    params = PlanarArmParameters.paper(args.n, rule=args.rule)
    if args.out:
        print(write_planar_arm_urdf(params, args.out, args.name))
    else:
        print(planar_arm_urdf(params, args.name), end="")
    return 0
