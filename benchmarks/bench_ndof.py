"""How the cost of one simulated second grows with the number of joints.

Run: ``.venv/bin/python benchmarks/bench_ndof.py [--t-end 2] [--repeat 2] [--engine native]``.
Every arm follows the zigzag (automatic placement, gains from the inertia rule
on every arm, the 3-link one included, so that only the arm changes), for
``--t-end`` simulated seconds and each of the four controllers. Printed per
arm and controller: wall time per simulated second of the closed loop (the
best of ``--repeat``), its ratio to the 3-link arm's, solver steps, right-hand
side evaluations and the wall time per evaluation (the run's whole wall time,
Jacobians and linear solves included, over its right-hand side evaluations);
then, per arm, the one-off cost of placing the contour and building the joint
trajectory. All measured in this one invocation.
"""

import argparse
import time

from results import save, table

from pdsc.sim.engine import SolverOptions
from pdsc.experiments.case import prepare, run_case
from pdsc.experiments.config import StudyConfig

CONTROLLERS = ("TDC-PD", "PSC", "PDC-PD", "PDSC")
PLANAR = tuple(f"planar_{n}r" for n in range(2, 11))
SPATIAL = ("ur5", "kinova", "panda", "xarm7")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=2.0, help="simulated seconds per run (default 2)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per case; the fastest counts (default 2)")
    ap.add_argument("--arms", nargs="+", default=list(PLANAR + SPATIAL))
    ap.add_argument("--engine", default="native", choices=["native", "python"])
    args = ap.parse_args()

    rows, setup = [], {}
    for urdf in args.arms:
        # planar_3r is the bundled (the paper's) arm, here on the rule's gains like the others.
        config = StudyConfig(urdf=urdf, contours=("zigzag",), t_end=args.t_end, gain_source="rule",
                             solver=SolverOptions(engine=args.engine))
        t0 = time.perf_counter()
        case = prepare(config, "zigzag")
        setup[urdf] = (case.robot.nv, time.perf_counter() - t0, case.placement.scale, case.placement.task.kind)
        for k in CONTROLLERS:
            best = None
            for _ in range(args.repeat):
                sim = run_case(config, "zigzag", k, prepared=case).simulation
                if best is None or sim.stats["wall_time"] < best.stats["wall_time"]:
                    best = sim
            st = best.stats
            rows.append((urdf, case.robot.nv, k, st["wall_time"] / best.t[-1], st["steps"], st["rhs_evaluations"],
                         st["wall_time"] / max(st["rhs_evaluations"], 1), best.status))
    ref = {k: next((r[3] for r in rows if r[0] == "planar_3r" and r[2] == k), float("nan")) for k in CONTROLLERS}
    print(f"{args.engine} engine; zigzag, {args.t_end:g} s simulated per run, best of {args.repeat}; "
          "ratio = wall per simulated second "
          "over the 3-link arm's, same controller\n")
    print(f"{'arm':<11} {'nv':>3} {'controller':<8} {'wall/sim s':>10} {'ratio':>6} {'steps':>6} {'rhs evals':>9} "
          f"{'us/eval':>7} status")
    for urdf, nv, k, per_s, steps, nfev, per_eval, status in rows:
        print(f"{urdf:<11} {nv:3d} {k:<8} {per_s:10.4f} {per_s / ref[k]:6.2f} {steps:6d} {nfev:9d} "
              f"{per_eval * 1e6:7.1f} {status}")
    print(f"\n{'arm':<11} {'nv':>3} {'placement + trajectory [s]':>26} {'scale':>6}  task")
    for urdf, (nv, t, scale, kind) in setup.items():
        print(f"{urdf:<11} {nv:3d} {t:26.2f} {scale:6.3f}  {kind}")
    save("bench_ndof", "Cost of one simulated second against the number of joints", [
        table(["arm", "joints", "controller", "wall s per simulated s", "ratio to planar_3r", "steps", "rhs evals",
               "us per eval", "status"],
              [(u, nv, k, per_s, per_s / ref[k], steps, nfev, per_eval * 1e6, status)
               for u, nv, k, per_s, steps, nfev, per_eval, status in rows],
              f"{args.engine} engine, zigzag, {args.t_end:g} s simulated per run, best of {args.repeat}"),
        table(["arm", "joints", "placement + trajectory [s]", "scale", "task"],
              [(u, nv, t, scale, kind) for u, (nv, t, scale, kind) in setup.items()], "one-off set-up per arm")])


if __name__ == "__main__":
    main()
