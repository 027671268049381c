"""``pdsc study``: the paper's simulation study from one command."""

from __future__ import annotations

import sys
import time
from dataclasses import replace

from ..contours import PAPER_CONTOURS
from ..controllers import CONTROLLERS, MasterRateFloor
from ..simulation import SolverOptions
from ..trajectory import IKOptions


def register(sub):
    p = sub.add_parser("study", help="run the paper's simulation study (contours x controllers) and write its results",
                       description="Run the contours x controllers of Ouyang & Pano (2014), Sec. 5, print one table "
                                   "per contour and write summary.csv, metadata.json, figures/ and runs/ to --out.")
    p.add_argument("--out", default="results/study", help="output folder (default: results/study)")
    p.add_argument("--contour", nargs="+", choices=list(PAPER_CONTOURS), default=list(PAPER_CONTOURS))
    p.add_argument("--controller", nargs="+", choices=list(CONTROLLERS), default=list(CONTROLLERS))
    p.add_argument("--urdf", default=None, help="URDF file or registry name (default: the bundled 3R arm)")
    p.add_argument("--ee-frame", default=None)
    p.add_argument("--master", default="0", help="master joint: index (0-based) or name")
    p.add_argument("--jobs", type=int, default=2, help="local worker processes (default 2)")
    p.add_argument("--method", default="Radau", choices=["Radau", "BDF", "LSODA"])
    p.add_argument("--rtol", type=float, default=SolverOptions.rtol)
    p.add_argument("--atol", type=float, default=SolverOptions.atol)
    p.add_argument("--v-min", type=float, default=MasterRateFloor.v_min,
                   help="floor of the master's progress rate in the relative derivative (rad/s)")
    p.add_argument("--psc-coupling", default="proportional", choices=["proportional", "integral"])
    p.add_argument("--elbow", type=int, default=1, choices=[1, -1], help="elbow branch: +1 (q2 >= 0) or -1")
    p.add_argument("--pd-sampling", default="master", choices=["master", "time"])
    p.add_argument("--t-end", type=float, default=None, help="cut every run at this time (a shortened study)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--meshcat", action="store_true", help="show the runs live in Meshcat (runs serially)")
    p.set_defaults(func=run)


def config_from_args(args):
    from ..study import StudyConfig
    master = int(args.master) if str(args.master).lstrip("-").isdigit() else args.master
    return StudyConfig(
        contours=tuple(args.contour), controllers=tuple(args.controller), urdf=args.urdf, ee_frame=args.ee_frame,
        master=master, solver=SolverOptions(method=args.method, rtol=args.rtol, atol=args.atol),
        floor=MasterRateFloor(v_min=args.v_min), psc_coupling=args.psc_coupling,
        ik=replace(IKOptions(), elbow=args.elbow), pd_sampling=args.pd_sampling, t_end=args.t_end, jobs=args.jobs)


def run(args):
    from ..study import format_tables, run_study, write_outputs
    config = config_from_args(args)
    n = len(config.contours) * len(config.controllers)
    print(f"pdsc study: {n} runs ({', '.join(config.contours)} x {', '.join(config.controllers)}), "
          f"{config.jobs} worker(s); writing to {args.out}", flush=True)
    t0 = time.perf_counter()

    def progress(done, total, case):
        status = "ok" if case.error is None else "DIVERGED"
        sim_t = case.simulation.t[-1] if len(case.simulation.t) else 0.0
        print(f"  [{done:2d}/{total}] {case.contour:<12} {case.controller:<7} {status:<8} "
              f"{sim_t:5.2f} s simulated in {case.wall_time:5.2f} s wall", flush=True)
        if case.error:
            print(f"      {case.error}", flush=True)

    observers_for = None
    scene = None
    if args.meshcat:
        from ..viz import study_observers
        scene, observers_for = study_observers()
    results = run_study(config, progress, observers_for)
    print(format_tables(results))
    out = write_outputs(config, results, args.out, figures=not args.no_figures)
    print(f"\nwall time {time.perf_counter() - t0:.1f} s; results in {out}/ (summary.csv, metadata.json, "
          f"figures/, runs/)")
    if scene is not None:
        from ..viz import serve_until_interrupt
        serve_until_interrupt(scene)
    return 1 if any(c.error for c in results) else 0
