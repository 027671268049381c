"""Which sampler for ``pdsc tune --pareto``: the hypervolume NSGA-II and multi-objective TPE reach.

Run: ``.venv/bin/python benchmarks/bench_pareto_samplers.py [--trials 32] [--seeds 0 1 2] [--t-end 0.3]
[--controllers PDSC TDC-PD] [--out docs/pareto/samplers.md]``.

For each controller, sampler and seed, one Pareto tuning (contour error against RMS
torque, :mod:`pdsc.experiments.tune.front`) of the zigzag cut at ``--t-end`` s, in
continuous time, batch 4, under the paper's arm's effort limits. The hypervolume of
the front after every ``--step`` trials is measured against one reference point per
controller, shared by both samplers and all seeds (the worst error and torque of any
front, times 1.1), and divided by the area of the box from the origin to it. Printed
(and written to ``--out`` as Markdown): mean, SD and per-seed values, with the wall
time of each tuning. All from this one invocation.
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from results import save
from results import table as table_of

from pdsc.experiments.case import prepared_case
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.tune.front import effort_limits
from pdsc.experiments.tune.pareto import hypervolume, nondominated, reference_point
from pdsc.experiments.tune.search import Objective, tune


def _fronts_by_budget(result, budgets):
    """The feasible (error m, RMS torque) front among the first ``b`` trials, for each budget ``b``."""
    trials = sorted(result.study.trials, key=lambda t: t.number)
    out = {}
    for b in budgets:
        pts = np.array([[t.values[0] * 1e-3, t.values[1]] for t in trials[:b]
                        if t.user_attrs.get("feasible")]).reshape(-1, 2)
        out[b] = pts[nondominated(pts)] if len(pts) else pts
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--step", type=int, default=8)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--t-end", type=float, default=0.3)
    ap.add_argument("--controllers", nargs="+", default=["PDSC", "TDC-PD"])
    ap.add_argument("--out", default=None, help="also write the table here (Markdown)")
    args = ap.parse_args()
    config = StudyConfig(t_end=args.t_end)
    objective = Objective("pareto", torque_limit=effort_limits(prepared_case(config, "zigzag").robot))
    budgets = list(range(args.step, args.trials + 1, args.step))
    lines = [f"Hypervolume (share of the reference box) of the Pareto front after N trials; zigzag cut at "
             f"{args.t_end:g} s, continuous time, batch 4, seeds {', '.join(map(str, args.seeds))}; mean ± SD "
             "(per seed). Reference point per controller, shared by both samplers and all seeds.", "",
             "| controller | sampler | " + " | ".join(f"N = {b}" for b in budgets) + " | wall per tuning [s] |",
             "|---|---|" + "---|" * len(budgets) + "---|"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for controller in args.controllers:
            runs = {}
            for sampler in ("nsga2", "tpe"):
                for seed in args.seeds:
                    t0 = time.perf_counter()
                    result = tune(controller, ("zigzag",), config=config, objective=objective, sampler=sampler,
                                  n_trials=args.trials, seed=seed, batch_size=4,
                                  out=Path(tmp) / f"{controller}_{sampler}_{seed}")
                    runs[(sampler, seed)] = (_fronts_by_budget(result, budgets), time.perf_counter() - t0)
            ref = reference_point([f for fronts, _ in runs.values() for f in fronts.values()])
            area = ref[0] * ref[1]
            for sampler in ("nsga2", "tpe"):
                cells = []
                for b in budgets:
                    hv = np.array([hypervolume(runs[(sampler, s)][0][b], ref) / area for s in args.seeds])
                    cells.append(f"{hv.mean():.3f} ± {hv.std(ddof=1) if len(hv) > 1 else 0:.3f} "
                                 f"({', '.join(f'{x:.3f}' for x in hv)})")
                wall = np.mean([runs[(sampler, s)][1] for s in args.seeds])
                lines.append(f"| {controller} | {sampler} | " + " | ".join(cells) + f" | {wall:.1f} |")
                rows.append([controller, sampler, *cells, round(float(wall), 1)])
                print(lines[-1], flush=True)
    table = "\n".join(lines) + "\n"
    print("\n" + table)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(table)
    columns = ["controller", "sampler", *(f"hypervolume share, N = {b}" for b in budgets), "wall per tuning [s]"]
    save("bench_pareto_samplers", "Pareto samplers: hypervolume reached by NSGA-II and multi-objective TPE",
         [table_of(columns, rows)], notes=lines[0])


if __name__ == "__main__":
    main()
