"""``pdsc tune``: search a controller's gains with Optuna; ``--all`` tunes the four the same way."""

from __future__ import annotations

import time
from pathlib import Path

from pdsc.motion.contours import PAPER_CONTOURS, paper_contour
from pdsc.control.laws import CONTROLLERS
from pdsc.errors import PdscError
from pdsc.util.extras import require_extra
from pdsc.util.progress import add_quiet_argument, progress_bar
from pdsc.cli._args import nonnegative_float, nonnegative_int, positive_float, positive_int
from pdsc.cli.study import add_arm_argument

__all__ = ["register", "run"]


def register(sub):
    p = sub.add_parser(
        "tune", help="tune a controller's gains (Optuna), in continuous time or at a sample rate; resumable",
        description="Search Kp, Kd per joint (B and Ks where the law has them, optionally v_min) minimising the "
                    "contour error under constraints (no divergence, keeping pace, torque limit, optionally the "
                    "stability theorem), with Optuna's TPE or CMA-ES. Every trial is stored in --out (optuna.db); "
                    "--resume continues an interrupted tuning. Writes gains.json (for pdsc study --gains tuned:FILE), "
                    "trials.csv/.parquet and figures per tuning; --all also writes table.md.")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--controller", choices=list(CONTROLLERS))
    what.add_argument("--all", action="store_true",
                      help="tune all four controllers with the same budget, per contour kind (linear, nonlinear), "
                           "in continuous time and at --all-rate; write table.md")
    p.add_argument("--contour", nargs="+", choices=list(PAPER_CONTOURS), default=None,
                   help="contours of each trial (default: zigzag; with --all: all four, grouped by kind)")
    p.add_argument("--out", default="results/tune", help="output folder (default: results/tune)")
    p.add_argument("--rate", type=positive_float, default=None, metavar="HZ",
                   help="controller sampled at HZ behind a zero-order hold (default: continuous time)")
    p.add_argument("--all-rate", type=positive_float, default=1000.0, metavar="HZ",
                   help="with --all: the sampled execution model besides continuous time (default 1000)")
    p.add_argument("--executions", nargs="+", choices=["continuous", "sampled"], default=["continuous", "sampled"],
                   help="with --all: which execution models to tune (default both)")
    p.add_argument("--noise", type=nonnegative_float, default=0.0, metavar="RAD",
                   help="RMS measurement noise on each joint angle (pdsc.sim.perturbations)")
    p.add_argument("--encoder-bits", type=positive_int, default=None, help="encoder quantisation (counts = 2**BITS)")
    p.add_argument("--objective", choices=["mean", "max", "weighted"], default="mean",
                   help="mean contour error over the contours (default), the largest, or mean + W * RMS torque")
    p.add_argument("--torque-weight", type=nonnegative_float, default=1e-3, metavar="W",
                   help="mm per N m of RMS torque (--objective weighted)")
    p.add_argument("--torque-limit", type=positive_float, nargs="+", default=None, metavar="NM",
                   help="per-joint limit on |tau| (one value or one per joint)")
    p.add_argument("--max-lag", type=positive_float, default=0.01, metavar="M",
                   help="limit on the end effector's distance from the desired point at the same time (m)")
    p.add_argument("--stability", nargs="*", default=None, metavar="C",
                   help="PDSC/PDC-PD: require these conditions of the theorem along the desired motion "
                        "(no value: C1 C2 C4 C5)")
    p.add_argument("--sampler", choices=["tpe", "cmaes"], default="tpe")
    p.add_argument("--trials", type=positive_int, default=50, help="budget per tuning, the starting gains included")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--batch", type=positive_int, default=4, help="trials asked at once (the result depends on it)")
    p.add_argument("--workers", type=positive_int, default=1, help="local worker processes")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler (as pdsc sweep)")
    p.add_argument("--resume", action="store_true", help="continue the tuning(s) stored in --out")
    p.add_argument("--low-decades", type=nonnegative_float, default=3.0,
                   help="Kp, Kd searched down to 10**-D times the starting gains (default 3; in continuous time, "
                        "or at a rate with --sampled-box start)")
    p.add_argument("--high-decades", type=nonnegative_float, default=0.5,
                   help="... and up to 10**D times them (default 0.5)")
    p.add_argument("--sampled-box", choices=["zoh", "start"], default="zoh",
                   help="at a sample rate, search Kp, Kd as fractions of each joint's zero-order-hold stability cap "
                        "(zoh, default; pdsc.control.zoh_limits) or around the starting gains as in continuous time (start)")
    p.add_argument("--zoh-decades", type=positive_float, nargs=2, default=(3.0, 2.0), metavar=("KP", "KD"),
                   help="with --sampled-box zoh: Kp and Kd searched down to 10**-D times their caps (default 3 2)")
    p.add_argument("--tune-v-min", type=positive_float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                   help="also search v_min (rad/s) of PDC-PD and PDSC in [LOW, HIGH]")
    p.add_argument("--v-min", type=positive_float, default=None, help="v_min of the runs (rad/s; default the study's)")
    p.add_argument("--t-end", type=positive_float, default=None,
                   help="cut every run at this time (s; past the contour's end only with --hold)")
    p.add_argument("--hold", type=nonnegative_float, default=0.0, metavar="SECONDS",
                   help="hold each contour's end for SECONDS after it (default 0)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--report", action="store_true",
                   help="with --all: write table.md from OUT/gains.json without tuning (what is finished)")
    # The trials load the arm by name or path in each worker, so no joints are locked here.
    add_arm_argument(p, locks=False)
    add_quiet_argument(p)
    p.set_defaults(func=run)


def _settings(args):
    from dataclasses import replace

    from pdsc.experiments.tune.search import ExecutionModel, Objective, SearchSpace
    from pdsc.experiments.config import StudyConfig
    if args.scheduler and args.workers > 1:
        raise PdscError("--workers sizes the local pool; it does not go with --scheduler")
    stability = None
    if args.stability is not None:
        stability = tuple(args.stability) or ("C1", "C2", "C4", "C5")
    objective = Objective(args.objective, args.torque_weight,
                          None if args.torque_limit is None else tuple(args.torque_limit), args.max_lag, stability)
    space = SearchSpace(args.low_decades, args.high_decades,
                        v_min_range=tuple(args.tune_v_min) if args.tune_v_min else None,
                        sampled_box=args.sampled_box, zoh_decades=tuple(args.zoh_decades))
    config = StudyConfig(urdf=args.arm, t_end=args.t_end, hold=args.hold)
    if args.v_min is not None:
        config = replace(config, floor=replace(config.floor, v_min=args.v_min))

    def execution(rate):
        return ExecutionModel(rate, args.noise, encoder_bits=args.encoder_bits, seed=args.seed)
    return config, objective, space, execution


def _jobs(args, execution):
    """(controller, contours, execution model) of every tuning the command runs."""
    if not args.all:
        return [(args.controller, tuple(args.contour or ["zigzag"]), execution(args.rate))]
    contours = args.contour or list(PAPER_CONTOURS)
    groups = {}
    for c in contours:
        groups.setdefault(paper_contour(c).kind, []).append(c)
    rates = [r for name, r in (("continuous", None), ("sampled", args.all_rate)) if name in args.executions]
    return [(ctrl, tuple(group), execution(rate)) for rate in rates
            for ctrl in CONTROLLERS for group in groups.values()]


def run(args):
    require_extra("tune", "optuna", "pyarrow", *(("cmaes",) if args.sampler == "cmaes" else ()), feature="tuning")
    from pdsc.util.folder import OutputFolder
    args.outputs_written = False
    with OutputFolder(args.out, "pdsc tune", manifest=False):
        status = _run(args)
    args.outputs_written = True
    return status


def _run(args):
    from pdsc.experiments.tune.search import tune
    from pdsc.experiments.tune.files import TunedGains
    from pdsc.util.files import write_json, write_text
    config, objective, space, execution = _settings(args)
    jobs = _jobs(args, execution)
    out = Path(args.out)
    gains_file = out / "gains.json"
    if args.report:
        from pdsc.experiments.tune.files import comparison_table
        if not args.all:
            raise PdscError("--report goes with --all")
        table = comparison_table(TunedGains.load(gains_file).entries, args.trials, args.seed, args.sampler)
        write_text(out / "table.md", table)
        print(table)
        return 0
    print(f"pdsc tune: {len(jobs)} tuning(s) of {args.trials} trials ({args.sampler}, seed {args.seed}, batch "
          f"{args.batch}, objective {args.objective}); writing to {out}", flush=True)
    t0 = time.perf_counter()
    results = []
    for controller, contours, exe in jobs:
        folder = out / exe.name / f"{controller}_{'+'.join(contours)}"
        with progress_bar(args.trials, f"{controller} {'+'.join(contours)} {exe.name}", enabled=not args.quiet,
                          unit="trial") as bar:
            def progress(done, total, record, bar=bar):
                bar.update_to(done, postfix=f"value {record['value']:.4g}")
            result = tune(controller, contours, config=config, execution=exe, objective=objective, space=space,
                          sampler=args.sampler, n_trials=args.trials, seed=args.seed, batch_size=args.batch,
                          out=folder, resume=args.resume, workers=args.workers, scheduler=args.scheduler,
                          progress=progress)
        for note in result.write(folder, figures=not args.no_figures):
            print(f"  note: {note}")
        print(result.summary(), flush=True)
        results.append(result)
        stored = TunedGains.load(gains_file) if gains_file.is_file() else TunedGains([])
        stored.merged(TunedGains([result.entry()])).save(gains_file)
    if args.all:
        from pdsc.experiments.tune.files import comparison_table
        table = comparison_table([r.entry() for r in results], args.trials, args.seed, args.sampler)
        write_text(out / "table.md", table)
        print("\n" + table)
    argv = {k: v for k, v in vars(args).items() if k != "outputs_written"} | {"func": None}
    write_json(out / "command.json", {"argv": argv, "wall_time_s": time.perf_counter() - t0}, indent=1, default=str)
    print(f"\nwall time {time.perf_counter() - t0:.1f} s; best gains in {gains_file} "
          f"(pdsc study --gains tuned:{gains_file})")
    return 0 if all(r.best_trial is not None for r in results) else 1
