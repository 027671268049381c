"""``pdsc tune``: search a controller's gains with Optuna; ``--all`` tunes the four the same way;
``--pareto`` searches the front of contour error against RMS torque (:mod:`pdsc.experiments.tune.front`)."""

from __future__ import annotations

import time
from pathlib import Path

from pdsc.motion.contours import PAPER_CONTOURS, paper_contour
from pdsc.control.laws import CONTROLLERS
from pdsc.errors import PdscError
from pdsc.util.extras import require_extra
from pdsc.util.progress import add_quiet_argument, progress_bar
from pdsc.cli._args import alias, nonnegative_float, nonnegative_int, positive_float, positive_int
from pdsc.cli.study import add_arm_argument

__all__ = ["PARETO_SAMPLER", "register", "run"]

#: Sampler of ``--pareto`` (chosen by the hypervolume reached on a small budget: docs/pareto.md).
PARETO_SAMPLER = "nsga2"


def register(sub):
    p = sub.add_parser(
        "tune", help="tune a controller's gains (Optuna), in continuous time or at a sample rate; resumable",
        description="Search Kp, Kd per joint (B and Ks where the law has them, optionally v_min) minimising the "
                    "contour error under constraints (no divergence, keeping pace, torque limit, optionally the "
                    "stability theorem), with Optuna's TPE or CMA-ES. Every trial is stored in --out (optuna.db); "
                    "--resume continues an interrupted tuning. Writes gains.json (for pdsc study --gain-source tuned:FILE), "
                    "trials.csv/.parquet and figures per tuning; --all also writes table.md. --pareto minimises "
                    "the contour error and the RMS joint torque together and writes each tuning's front "
                    "(pareto.csv, figures/front.png; gains.json names its points as tuned:FILE#trial=N or "
                    "tuned:FILE#max_torque_rms=NM); --all --pareto compares the four fronts over the --seed values "
                    "(pareto.md, pareto.csv, figures/front_*.png).")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--controller", choices=list(CONTROLLERS))
    what.add_argument("--all", action="store_true",
                      help="tune all four controllers with the same budget, per contour kind (linear, nonlinear), "
                           "in continuous time and at --all-rate; write table.md")
    alias(p, p.add_argument("--contours", nargs="+", choices=list(PAPER_CONTOURS), default=None,
                            help="contours of each trial (default: zigzag; with --all: all four, grouped by kind; "
                                 "also --contour)"), "--contour")
    p.add_argument("--out", default="results/tune", help="output folder (default: results/tune)")
    p.add_argument("--rate", type=positive_float, default=None, metavar="HZ",
                   help="controller sampled at HZ behind a zero-order hold (default: continuous time)")
    p.add_argument("--all-rate", type=positive_float, default=1000.0, metavar="HZ",
                   help="with --all: the sampled execution model besides continuous time (default 1000)")
    p.add_argument("--executions", nargs="+", choices=["continuous", "sampled"], default=["continuous", "sampled"],
                   help="with --all: which execution models to tune (default both)")
    alias(p, p.add_argument("--noise-sigma", type=nonnegative_float, default=0.0, metavar="RAD",
                            help="RMS measurement noise on each joint angle (pdsc.sim.perturbations; also --noise)"),
          "--noise")
    p.add_argument("--encoder-bits", type=positive_int, default=None, help="encoder quantisation (counts = 2**BITS)")
    p.add_argument("--pareto", action="store_true",
                   help="two objectives, the mean contour error and the RMS joint torque: write the Pareto front "
                        "(the torque limit defaults to the URDF's effort limits)")
    p.add_argument("--objective", choices=["mean", "max", "weighted"], default="mean",
                   help="mean contour error over the contours (default), the largest, or mean + W * RMS torque")
    p.add_argument("--torque-weight", type=nonnegative_float, default=1e-3, metavar="W",
                   help="mm per N m of RMS torque (--objective weighted)")
    p.add_argument("--torque-limit", type=positive_float, nargs="+", default=None, metavar="NM",
                   help="per-joint limit on |tau| (one value or one per joint; with --pareto the default is the "
                        "URDF's effort limits)")
    p.add_argument("--max-lag", type=positive_float, default=0.01, metavar="M",
                   help="limit on the end effector's distance from the desired point at the same time (m)")
    p.add_argument("--stability", nargs="*", default=None, metavar="C",
                   help="PDSC/PDC-PD: require these conditions of the theorem along the desired motion "
                        "(no value: C1 C2 C4 C5)")
    p.add_argument("--sampler", choices=["tpe", "cmaes", "nsga2"], default=None,
                   help=f"Optuna's sampler (default tpe; with --pareto {PARETO_SAMPLER}, see docs/pareto.md)")
    alias(p, p.add_argument("--n-trials", type=positive_int, default=50,
                            help="budget per tuning, the starting gains included (also --trials)"), "--trials")
    p.add_argument("--seed", type=nonnegative_int, nargs="+", default=[0],
                   help="seed of the sampler and the noise; with --pareto, several: one tuning each (the spread "
                        "over seeds in pareto.md)")
    alias(p, p.add_argument("--batch-size", type=positive_int, default=4,
                            help="trials asked at once (the result depends on it; also --batch)"), "--batch")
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
    alias(p, p.add_argument("--v-min-range", type=positive_float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                            help="also search v_min (rad/s) of PDC-PD and PDSC in [LOW, HIGH] (also --tune-v-min)"),
          "--tune-v-min")
    p.add_argument("--v-min", type=positive_float, default=None, help="v_min of the runs (rad/s; default the study's)")
    p.add_argument("--t-end", type=positive_float, default=None,
                   help="cut every run at this time (s; past the contour's end only with --hold)")
    p.add_argument("--hold", type=nonnegative_float, default=0.0, metavar="SECONDS",
                   help="hold each contour's end for SECONDS after it (default 0)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--report", action="store_true",
                   help="with --all: write table.md from OUT/gains.json without tuning (what is finished)")
    add_arm_argument(p)
    add_quiet_argument(p)
    p.set_defaults(func=run)


def _settings(args):
    from dataclasses import replace

    from pdsc.experiments.tune.search import ExecutionModel, Objective, SearchSpace
    from pdsc.experiments.config import StudyConfig
    if args.scheduler and args.workers > 1:
        raise PdscError("--workers sizes the local pool; it does not go with --scheduler")
    if len(args.seed) > 1 and not args.pareto:
        raise PdscError(f"several --seed values ({' '.join(map(str, args.seed))}) go with --pareto")
    if args.pareto and args.objective != "mean":
        raise PdscError(f"--objective {args.objective} does not go with --pareto (its objectives are the mean "
                        "contour error and the RMS torque)")
    args.sampler = args.sampler or (PARETO_SAMPLER if args.pareto else "tpe")
    stability = None
    if args.stability is not None:
        stability = tuple(args.stability) or ("C1", "C2", "C4", "C5")
    config = StudyConfig(urdf=args.arm, locked_joints=tuple(args.locked_joints), t_end=args.t_end, hold=args.hold)
    torque_limit = None if args.torque_limit is None else tuple(args.torque_limit)
    if args.pareto and torque_limit is None:
        from pdsc.experiments.case import prepared_case
        from pdsc.experiments.tune.front import effort_limits
        torque_limit = effort_limits(prepared_case(config, (args.contours or ["zigzag"])[0]).robot)
    objective = Objective("pareto" if args.pareto else args.objective, args.torque_weight, torque_limit,
                          args.max_lag, stability)
    space = SearchSpace(args.low_decades, args.high_decades,
                        v_min_range=tuple(args.v_min_range) if args.v_min_range else None,
                        sampled_box=args.sampled_box, zoh_decades=tuple(args.zoh_decades))
    if args.v_min is not None:
        config = replace(config, floor=replace(config.floor, v_min=args.v_min))

    def execution(rate, seed):
        return ExecutionModel(rate, args.noise_sigma, encoder_bits=args.encoder_bits, seed=seed)
    return config, objective, space, execution


def _jobs(args, execution):
    """(seed, controller, contours, execution model) of every tuning the command runs."""
    if not args.all:
        return [(seed, args.controller, tuple(args.contours or ["zigzag"]), execution(args.rate, seed))
                for seed in args.seed]
    contours = args.contours or list(PAPER_CONTOURS)
    groups = {}
    for c in contours:
        groups.setdefault(paper_contour(c).kind, []).append(c)
    rates = [r for name, r in (("continuous", None), ("sampled", args.all_rate)) if name in args.executions]
    return [(seed, ctrl, tuple(group), execution(rate, seed)) for seed in args.seed for rate in rates
            for ctrl in CONTROLLERS for group in groups.values()]


def _root(args, seed) -> Path:
    """The folder of one seed's tunings and gains.json: --out, or --out/seed<N> with several seeds."""
    return Path(args.out) if len(args.seed) == 1 else Path(args.out) / f"seed{seed}"


def _tune_one(args, job, config, objective, space, out_folder):
    """Run one tuning, write its folder and merge its entry into its seed's gains.json;
    returns (seed, TuneResult, ParetoFront or None)."""
    from pdsc.experiments.tune.files import TunedGains
    from pdsc.experiments.tune.front import ParetoFront
    from pdsc.experiments.tune.search import tune
    seed, controller, contours, exe = job
    root = _root(args, seed)
    folder = root / exe.name / f"{controller}_{'+'.join(contours)}"
    label = f"{controller} {'+'.join(contours)} {exe.name}" + (f" seed {seed}" if len(args.seed) > 1 else "")
    with progress_bar(args.n_trials, label, enabled=not args.quiet, unit="trial") as bar:
        def progress(done, total, record, bar=bar):
            bar.update_to(done, postfix=f"value {record['value']:.4g}")
        result = tune(controller, contours, config=config, execution=exe, objective=objective, space=space,
                      sampler=args.sampler, n_trials=args.n_trials, seed=seed, batch_size=args.batch_size,
                      out=folder, resume=args.resume, workers=args.workers, scheduler=args.scheduler,
                      progress=progress)
    front = ParetoFront.from_result(result) if args.pareto else None
    written = front or result
    for note in written.write(folder, figures=not args.no_figures):
        print(f"  note: {note}")
    print(written.summary(), flush=True)
    gains_file = root / "gains.json"
    stored = TunedGains.load(gains_file) if gains_file.is_file() else TunedGains([])
    stored.merged(TunedGains([written.entry()])).save(gains_file)
    _record_tuning(out_folder, folder)
    out_folder.record(gains_file)
    return seed, result, front


def _write_fronts(args, done, folder):
    """``pareto.csv`` of every front in --out; with --all, ``pareto.md`` and ``figures/front_*.png``."""
    from pdsc.experiments.tune.front import compare_fronts, comparison_figures, write_front_csv
    from pdsc.util.files import write_text
    out = Path(args.out)
    fronts = [(seed, front) for seed, _, front in done]
    write_front_csv([row for seed, f in fronts for row in f.rows(seed if len(args.seed) > 1 else None)],
                    folder.path("pareto.csv"))
    if not args.all:
        return
    table = (f"Pareto fronts of mean contour error against RMS joint torque; each controller tuned with "
             f"{args.sampler.upper()}, {args.n_trials} trials per (controller, contour kind, execution model, seed).\n\n"
             + compare_fronts(fronts))
    write_text(folder.path("pareto.md"), table)
    print("\n" + table)
    if not args.no_figures:
        for path in comparison_figures(fronts, out / "figures"):
            folder.record(path)
            print(f"  figure: {path}")


def run(args):
    require_extra("tune", "optuna", "pyarrow", *(("cmaes",) if args.sampler == "cmaes" else ()), feature="tuning")
    from pdsc.util.folder import OutputFolder
    args.outputs_written = False
    with OutputFolder(args.out, "pdsc tune") as folder:
        status = _run(args, folder)
        _keep_tunings(folder)
    args.outputs_written = True
    return status


def _keep_tunings(folder):
    """Record, as this run's, the earlier tunings' files (in folders with their own manifest) and
    ``gains.json`` files: a gains file keeps every tuning's entry, so neither is stale; the
    reports (``table.md``, ``pareto.*``, ``command.json``, figures) not written again are."""
    from pdsc.util.folder import MANIFEST
    for name in folder.previous:
        path = Path(name)
        if path.name == "gains.json" or any((folder.root / p / MANIFEST).is_file() for p in path.parents
                                            if p != Path(".")):
            if (folder.root / path).is_file():
                folder.record(name)


def _record_tuning(folder, tuning):
    """Record a tuning's folder (its files, as its own manifest lists them) in --out's manifest."""
    from pdsc.util.folder import MANIFEST, read_manifest
    folder.record(*(tuning / name for name in read_manifest(tuning)), tuning / MANIFEST)


def _run(args, folder):
    from pdsc.util.files import write_json, write_text
    config, objective, space, execution = _settings(args)
    jobs = _jobs(args, execution)
    out = Path(args.out)
    if args.report:
        from pdsc.experiments.tune.files import TunedGains, comparison_table
        if not args.all or args.pareto:
            raise PdscError("--report goes with --all, without --pareto")
        table = comparison_table(TunedGains.load(out / "gains.json").entries, args.n_trials, args.seed[0],
                                 args.sampler)
        folder.record(write_text(out / "table.md", table))
        print(table)
        return 0
    what = "pareto (contour error, RMS torque)" if args.pareto else args.objective
    print(f"pdsc tune: {len(jobs)} tuning(s) of {args.n_trials} trials ({args.sampler}, seed "
          f"{' '.join(map(str, args.seed))}, batch {args.batch_size}, objective {what}); writing to {out}", flush=True)
    t0 = time.perf_counter()
    done = [_tune_one(args, job, config, objective, space, folder) for job in jobs]
    if args.pareto:
        _write_fronts(args, done, folder)
    elif args.all:
        from pdsc.experiments.tune.files import comparison_table
        table = comparison_table([r.entry() for _, r, _ in done], args.n_trials, args.seed[0], args.sampler)
        folder.record(write_text(out / "table.md", table))
        print("\n" + table)
    argv = {k: v for k, v in vars(args).items() if k != "outputs_written"} | {"func": None}
    folder.record(write_json(out / "command.json", {"argv": argv, "wall_time_s": time.perf_counter() - t0}, indent=1,
                             default=str))
    gains_file = _root(args, args.seed[0]) / "gains.json"
    print(f"\nwall time {time.perf_counter() - t0:.1f} s; best gains in {gains_file} "
          f"(pdsc study --gain-source tuned:{gains_file})")
    return 0 if all(r.best_trial is not None for _, r, _ in done) else 1
