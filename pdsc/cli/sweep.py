"""``pdsc sweep``: a parameter sweep, in parallel, resumable."""

from __future__ import annotations

import os
import sys
from dataclasses import fields

from pdsc.util import validation
from pdsc.util.progress import add_quiet_argument, progress_bar
from pdsc.cli._args import creatable_dir, positive_int

__all__ = ["register", "parameter_table", "run"]


def register(sub):
    p = sub.add_parser(
        "sweep", help="run a parameter sweep (perturbations, gains, controllers) in parallel, resumably",
        description="Run every run of a sweep spec (YAML, or a .py file defining SPEC) on local worker processes "
                    "(default), on the Dask scheduler at --scheduler, or serially; every finished run is stored in "
                    "--out/runs/ as it arrives, and --resume continues an interrupted sweep without redoing "
                    "finished runs. Writes results.csv (and results.parquet with pyarrow), summary.md and figures/.")
    p.add_argument("spec", nargs="?", help="sweep spec file (.yaml, .yml or .py)")
    p.add_argument("--out", type=creatable_dir, default=None, help="results folder (default: results/sweeps/<spec name>)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, e.g. tcp://10.0.0.5:8786 (default: local worker processes)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local worker processes (default: the CPU count)")
    p.add_argument("--serial", action="store_true", help="run in this process, one run after another")
    p.add_argument("--resume", action="store_true", help="continue the sweep stored in --out")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--params", action="store_true", help="list the sweep parameters and exit")
    add_quiet_argument(p)
    p.add_argument("--engine", default=None, choices=["native", "python"],
                   help="closed-loop engine of the runs, as the spec's base 'engine' (default: the spec's, else native)")
    p.set_defaults(func=run)


def parameter_table() -> str:
    from pdsc.experiments.sweep.spec import RunParams
    lines = [f"{'parameter':<22} {'kind':<7} {'unit':<6} {'default':<14} description"]
    for f in fields(RunParams):
        choices = f.metadata["choices"]
        doc = f.metadata["doc"] + (f" ({', '.join(map(str, choices))})" if choices else "")
        lines.append(f"{f.name:<22} {f.metadata['kind']:<7} {f.metadata['unit']:<6} {str(f.default):<14} {doc}")
    return "\n".join(lines)


def run(args):
    from pdsc.errors import PdscError, advice_for
    from pdsc.experiments.sweep.driver import run_sweep
    from pdsc.experiments.sweep.spec import SweepSpec
    if args.params:
        print(parameter_table())
        return 0
    if not args.spec:
        raise PdscError("give a sweep spec file (or --params to list the parameters)")
    if args.scheduler and args.serial:
        raise PdscError("--scheduler and --serial exclude each other")
    if args.workers is not None and (args.scheduler or args.serial):
        raise PdscError("--workers sizes the local pool; it does not go with --scheduler or --serial")
    # The spec's settings are its keys, Python's keywords: its errors name them so.
    with advice_for("python"):
        spec = SweepSpec.from_file(args.spec)
        if args.engine:
            spec = SweepSpec.from_dict({**spec.raw, "base": {**spec.raw.get("base", {}), "engine": args.engine}},
                                       spec.source)
    out = args.out or validation.creatable_dir(f"results/sweeps/{spec.name}", "--out")
    varied = spec.varied()
    where = ("serially" if args.serial else f"on the Dask scheduler at {args.scheduler}" if args.scheduler
             else f"on {args.workers or os.cpu_count() or 1} local worker process(es)")
    print(f"pdsc sweep {spec.name}: {len(spec.runs)} runs varying {', '.join(varied) or 'nothing'}, {where}; "
          f"results in {out}/", flush=True)
    bars = []

    def progress(done, total, record, elapsed):
        # Made at the first finished run: on --resume the stored runs count as done from the start.
        if not bars:
            bars.append(progress_bar(total, f"pdsc sweep {spec.name}", enabled=not args.quiet, initial=done - 1))
        p = record["params"]
        bars[0].update_to(done, postfix=" ".join(f"{k}={p[k]}" for k in varied))
        if record["status"] != "ok" and record["error"]:
            bars[0].write(f"  {record['status']}: {' '.join(f'{k}={p[k]}' for k in varied)}: "
                          f"{record['error'].splitlines()[0]}")

    args.outputs_written = False
    try:
        outcome = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers, serial=args.serial,
                            resume=args.resume, progress=progress, figures=not args.no_figures)
    except KeyboardInterrupt:
        print(f"pdsc sweep: interrupted; finished runs are stored in {out}/ - continue with\n"
              f"  pdsc sweep {args.spec} --out {out} --resume", file=sys.stderr)
        return 130
    finally:
        for bar in bars:
            bar.close()
    args.outputs_written = True
    print()
    print(outcome.summary())
    print(f"{outcome.n_executed} run(s) executed, {outcome.n_skipped} already stored, {outcome.n_failed} not ok; "
          f"wall time {outcome.wall_time:.1f} s; table {out}/results.csv")
    return 0
