"""Wall time of the paper's full study (16 runs, 88 s simulated) and of each run.

Run: ``.venv/bin/python benchmarks/bench_study.py [--jobs N]``. Prints, per run,
the wall time and the ratio of simulated to wall time, then the whole study's
wall time with N worker processes, all measured in this one invocation.
"""

import argparse
import time

from results import save, table

from pdsc.experiments.config import StudyConfig
from pdsc.experiments.study import run_study


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()

    serial = run_study(StudyConfig(jobs=1), stability=False)
    print(f"{'contour':<12} {'controller':<8} {'simulated [s]':>13} {'wall [s]':>9} {'sim/wall':>9} {'steps':>7}")
    runs = []
    for c in serial:
        runs.append((c.contour, c.controller, c.simulation.t[-1], c.wall_time, c.simulation.t[-1] / c.wall_time,
                     c.simulation.stats["steps"]))
        sim_t = c.simulation.t[-1]
        print(f"{c.contour:<12} {c.controller:<8} {sim_t:13.2f} {c.wall_time:9.2f} {sim_t / c.wall_time:9.2f} "
              f"{c.simulation.stats['steps']:7d}")
    total_sim = sum(c.simulation.t[-1] for c in serial)
    total_serial = sum(c.wall_time for c in serial)
    t0 = time.perf_counter()
    run_study(StudyConfig(jobs=args.jobs), stability=False)
    wall = time.perf_counter() - t0
    print(f"\nserial: {total_sim:.1f} s simulated in {total_serial:.1f} s wall (sim/wall {total_sim / total_serial:.2f})")
    print(f"study with {args.jobs} workers: {wall:.1f} s wall (sim/wall {total_sim / wall:.2f}); "
          f"speed-up over serial {total_serial / wall:.2f}x")
    save("bench_study", "The whole study of the paper (16 runs)", [
        table(["contour", "controller", "simulated [s]", "wall [s]", "sim/wall", "steps"], runs, "each run, serially"),
        table(["configuration", "simulated [s]", "wall [s]", "sim/wall"],
              [("serial (sum of the runs)", total_sim, total_serial, total_sim / total_serial),
               (f"study on {args.jobs} workers", total_sim, wall, total_sim / wall)], "the whole study")])


if __name__ == "__main__":
    main()
