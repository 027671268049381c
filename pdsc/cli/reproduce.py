"""``pdsc reproduce``: the study beside the paper's tables, under every documented reading."""

from __future__ import annotations

import shlex
import time

from pdsc.util.folder import OutputFolder
from pdsc.util.progress import add_quiet_argument, progress_bar
from pdsc.cli._args import creatable_dir, positive_float, positive_int

__all__ = ["register", "run"]


def register(sub):
    p = sub.add_parser("reproduce", help="the study under the defaults and each alternative reading, beside the "
                                         "paper's tables; writes a report",
                       description="Run the paper's study (Sec. 5) under the defaults and under each alternative "
                                   "reading the project documents, and write comparison.csv, sensitivity.csv, "
                                   "summary.csv, claims.csv, metadata.json, report.md and report.html (figures "
                                   "embedded) to --out. Every number of the report comes from these files.")
    p.add_argument("--out", type=creatable_dir, default="results/reproduce",
                   help="output folder (default: results/reproduce)")
    p.add_argument("--jobs", type=positive_int, default=2, help="local worker processes per study (default 2)")
    p.add_argument("--reading", nargs="+", default=None, metavar="KEY",
                   help="only these alternative readings (default: all; see --list)")
    p.add_argument("--list", action="store_true", help="list the alternative readings and exit")
    p.add_argument("--t-end", type=positive_float, default=None,
                   help="cut every run at this time (a shortened reproduction, e.g. for tests)")
    add_quiet_argument(p)
    p.set_defaults(func=run)


def run(args):
    from pdsc.paper.reproduce import alternative_readings, select_readings
    from pdsc.experiments.config import StudyConfig
    base = StudyConfig(jobs=args.jobs, t_end=args.t_end)
    every = alternative_readings(base)
    if args.list:
        for r in every:
            print(f"{r.key:<18} {r.kind:<10} {r.point}: {r.setting}")
        return 0
    readings = select_readings(every, args.reading)
    args.outputs_written = False
    with OutputFolder(args.out, "pdsc reproduce") as folder:
        return _run(args, base, readings, folder)


def _run(args, base, readings, folder):
    from pdsc.paper.reproduce import reproduce
    n = (1 + len(readings)) * len(base.contours) * len(base.controllers)
    print(f"pdsc reproduce: the default study and {len(readings)} alternative(s), {n} runs, {base.jobs} worker(s); "
          f"writing to {args.out}", flush=True)
    t0 = time.perf_counter()
    command = shlex.join(["pdsc", "reproduce", "--out", str(args.out)] + (["--jobs", str(args.jobs)] if args.jobs != 2 else [])
                         + (["--t-end", f"{args.t_end:g}"] if args.t_end else [])
                         + (["--reading", *args.reading] if args.reading else []))
    with progress_bar(n, "pdsc reproduce", enabled=not args.quiet) as bar:
        out = reproduce(args.out, base, readings, bar, command=command, folder=folder)
    args.outputs_written = True
    print(f"wall time {time.perf_counter() - t0:.1f} s; results in {out}/ (comparison.csv, sensitivity.csv, "
          f"summary.csv, claims.csv, metadata.json, report.md, report.html, figures/)")
    return 0
