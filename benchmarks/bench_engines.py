"""The two closed-loop engines side by side on the paper's 16 runs, and the integrator table.

Run: ``.venv/bin/python benchmarks/bench_engines.py [--no-tight]``. One invocation:

1. every (contour, controller) run of the paper's study on the native engine and
   on the Python engine, alternately, each timed by its CPU time
   (``time.process_time``) and wall time: per run the steps, right-hand sides,
   Jacobians and the native engine's speed-up; then the 16 native runs' summed
   CPU time and the median and smallest speed-up;
2. the integrator table: for the native engine's RADAU5 and rosenbrock4 and the
   Python engine's scipy Radau, the summed steps, right-hand sides, Jacobians and
   closed-loop wall time of the four controllers on the zigzag's first
   ``--table-t-end`` seconds (rosenbrock4 is too slow for the whole study), and
   the accuracy: the largest relative change of any statistic (mean, sd, max of
   every error quantity of ``summary.csv``) against the same integrator 100x
   tighter (skipped with ``--no-tight``).
"""

import argparse
import statistics
import time
from dataclasses import replace

from pdsc.motion.contours import PAPER_CONTOURS
from pdsc.control.laws import CONTROLLERS
from pdsc.sim.engine import SolverOptions
from pdsc.experiments.case import prepare, run_case
from pdsc.experiments.config import StudyConfig
from results import save, table as result_table


def run(config, contour, name, prepared):
    c0, w0 = time.process_time(), time.perf_counter()
    case = run_case(config, contour, name, prepared=prepared)
    sim_cpu, sim_wall = time.process_time() - c0, time.perf_counter() - w0
    assert case.error is None, case.error
    # The closed loop alone: the run's own wall time from simulate (metrics excluded).
    return case, sim_cpu, sim_wall


def stats_rows(case):
    return {tuple(r[:4]): r[4:7] for r in case.metrics.rows()}


def deviation(a, b):
    """Largest relative difference of any statistic of ``a`` from ``b``."""
    ra, rb = stats_rows(a), stats_rows(b)
    worst = 0.0
    for k, vb in rb.items():
        for x, y in zip(ra[k], vb):
            worst = max(worst, abs(x - y) / max(abs(y), 1e-300))
    return worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-tight", action="store_true", help="skip the 100x tighter runs of the accuracy column")
    ap.add_argument("--table-t-end", type=float, default=1.0,
                    help="simulated seconds of the zigzag in the integrator table (default 1)")
    args = ap.parse_args()
    base = StudyConfig()
    engines = {e: replace(base, solver=replace(base.solver, engine=e)) for e in ("native", "python")}
    prepared = {c: prepare(base, c) for c in PAPER_CONTOURS}
    runs = {}
    print(f"{'contour':<12} {'controller':<8} {'engine':<7} {'steps':>7} {'rhs':>8} {'jac':>7} "
          f"{'loop wall [s]':>13} {'loop cpu [s]':>12} {'run cpu [s]':>11}")
    for c in PAPER_CONTOURS:
        for k in CONTROLLERS:
            for e, config in engines.items():
                case, cpu, _ = run(config, c, k, prepared[c])
                s = case.simulation.stats
                runs[c, k, e] = (case, cpu)
                print(f"{c:<12} {k:<8} {e:<7} {s['steps']:7d} {s['rhs_evaluations']:8d} "
                      f"{s['jacobian_evaluations']:7d} {s['wall_time']:13.4f} {s['cpu_time']:12.4f} {cpu:11.4f}")
    ratios, engine_rows, integrator_rows = [], [], []
    print(f"\n{'contour':<12} {'controller':<8} {'python/native (loop wall)':>26} {'max stat diff':>14}")
    for c in PAPER_CONTOURS:
        for k in CONTROLLERS:
            n, p = runs[c, k, "native"][0], runs[c, k, "python"][0]
            r = p.simulation.stats["wall_time"] / n.simulation.stats["wall_time"]
            ratios.append(r)
            engine_rows.append((c, k, n.simulation.stats["steps"], p.simulation.stats["steps"], r,
                                f"{100 * deviation(n, p):.3f}%"))
            print(f"{c:<12} {k:<8} {r:26.1f} {100 * deviation(n, p):13.3f}%")
    for e in ("native", "python"):
        loop = [runs[key][0].simulation.stats for key in runs if key[2] == e]
        print(f"\n{e} engine, 16 closed loops: {sum(s['cpu_time'] for s in loop):.3f} s CPU, "
              f"{sum(s['wall_time'] for s in loop):.3f} s wall summed (whole runs incl. metrics: "
              f"{sum(runs[key][1] for key in runs if key[2] == e):.3f} s CPU)", end="")
    print()
    print(f"speed-up of the native engine (loop wall): median {statistics.median(ratios):.1f}x, "
          f"smallest {min(ratios):.1f}x")

    # The integrator table: the zigzag's first --table-t-end seconds, every controller.
    table = {"native / radau5": SolverOptions(), "native / rosenbrock4": SolverOptions(native_integrator="rosenbrock4"),
             "python / scipy Radau": SolverOptions(engine="python")}
    print(f"\nintegrators on the zigzag, first {args.table_t_end:g} s, 4 controllers summed; accuracy: largest "
          "relative change of a summary statistic against the same integrator 100x tighter")
    print(f"{'engine / integrator':<24} {'steps':>8} {'rhs':>9} {'jac':>8} {'wall [s]':>9} {'accuracy':>9}")
    for label, solver in table.items():
        config = replace(base, solver=solver, t_end=args.table_t_end)
        tight = replace(config, solver=solver.tightened(100.0))
        cases = [run(config, "zigzag", k, prepared["zigzag"])[0] for k in CONTROLLERS]
        tot = {q: sum(x.simulation.stats[q] for x in cases) for q in ("steps", "rhs_evaluations",
                                                                       "jacobian_evaluations", "wall_time")}
        acc = "-"
        if not args.no_tight:
            try:
                acc = max(deviation(x, run(tight, "zigzag", x.controller, prepared["zigzag"])[0]) for x in cases)
                acc = f"{100 * acc:.3f}%"
            except AssertionError as exc:  # the tighter run did not finish
                acc = f"tight run failed: {str(exc).split(': ', 1)[1]}"
        integrator_rows.append((label, tot["steps"], tot["rhs_evaluations"], tot["jacobian_evaluations"],
                                tot["wall_time"], acc))
        print(f"{label:<24} {tot['steps']:8d} {tot['rhs_evaluations']:9d} {tot['jacobian_evaluations']:8d} "
              f"{tot['wall_time']:9.3f} {acc:>9}")
    save("bench_engines", "The native and the Python engine on the 16 runs of the study", [
        result_table(["contour", "controller", "native steps", "python steps", "python/native (loop wall)",
                      "largest statistic difference"], engine_rows,
                     f"speed-up of the native engine: median {statistics.median(ratios):.1f}x, "
                     f"smallest {min(ratios):.1f}x"),
        result_table(["engine / integrator", "steps", "rhs", "jac", "wall [s]", "accuracy"], integrator_rows,
                     f"integrators on the zigzag, first {args.table_t_end:g} s, 4 controllers summed; accuracy: "
                     "largest relative change of a summary statistic against the same integrator 100x tighter")])


if __name__ == "__main__":
    main()
