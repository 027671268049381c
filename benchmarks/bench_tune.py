"""Gain-search throughput (trials per minute) on 1 and 2 local worker processes.

Run: ``.venv/bin/python benchmarks/bench_tune.py [--trials 16] [--t-end 1.0] [--rate HZ]``.
One tuning of PDSC on the zigzag (cut at ``--t-end`` s), TPE, seed 0, batch 4,
into a fresh folder per configuration: in this process (1 worker) and on 2
spawned worker processes. Printed per configuration: wall time (pool start-up
and every worker's first trajectory included), trials per minute, the speed-up
over 1 worker, and whether the trials are identical to the 1-worker tuning's
(they must be: the batches do not depend on the workers). All measured in this
one invocation.
"""

import argparse
import tempfile
import time

from pdsc.experiments.tune.search import ExecutionModel, tune
from pdsc.experiments.config import StudyConfig
from results import save, table


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--t-end", type=float, default=1.0, help="simulated seconds per trial (default 1)")
    ap.add_argument("--rate", type=float, default=None, help="sampled execution at HZ (default continuous)")
    ap.add_argument("--controller", default="PDSC")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            result = tune(args.controller, ("zigzag",), config=StudyConfig(t_end=args.t_end),
                          execution=ExecutionModel(args.rate), n_trials=args.trials, seed=0, batch_size=4,
                          workers=workers, out=f"{tmp}/w{workers}")
            wall = time.perf_counter() - t0
            trials = [(t.number, t.params, t.value) for t in sorted(result.study.trials, key=lambda t: t.number)]
            rows.append((workers, wall, trials, result))
    print(f"{args.controller} on the zigzag, {args.t_end:g} s simulated per trial, "
          f"{ExecutionModel(args.rate).name}, {args.trials} trials (TPE, seed 0, batch 4)\n")
    print(f"{'workers':>7} {'wall [s]':>9} {'trials/min':>11} {'speed-up vs 1':>14} {'same trials as 1':>17} "
          f"{'feasible':>9} {'best':>10}")
    cells = []
    for workers, wall, trials, result in rows:
        feasible = sum(bool(t.user_attrs.get("feasible")) for t in result.study.trials)
        cells.append((workers, wall, 60 * args.trials / wall, rows[0][1] / wall, str(trials == rows[0][2]), feasible,
                      result.best_value))
        print(f"{workers:7d} {wall:9.2f} {60 * args.trials / wall:11.1f} {rows[0][1] / wall:14.2f} "
              f"{str(trials == rows[0][2]):>17} {feasible:9d} {result.best_value:10.4g}")
    save("bench_tune", "Tuning throughput", [
        table(["workers", "wall [s]", "trials/min", "speed-up vs 1", "same trials as 1", "feasible", "best"], cells,
              f"{args.controller} on the zigzag, {args.t_end:g} s simulated per trial, "
              f"{ExecutionModel(args.rate).name}, {args.trials} trials (TPE, seed 0, batch 4)")])


if __name__ == "__main__":
    main()
