"""The two CPU ratios of issue 29, side by side: the figures' share of the paper's study, and
the panda's placements against the paper arm's.

Run: ``.venv/bin/python benchmarks/bench_ratios.py [--pairs 3] [--baseline REV [--baseline-native FILE]]
[--only NAME] [--out FILE]``.

- **figures**: ``pdsc study`` (its 20 figures) over ``pdsc study --no-figures``, the paper's
  arm, two workers (the default).
- **panda**: ``pdsc study --urdf panda --no-figures --t-end 0.2`` over ``pdsc study
  --no-figures --t-end 0.2`` (the paper's arm): most of the panda's cost is its placement
  search, the epitrochoid's failing in the end.

CPU is the user plus system time of the whole process tree (the study and the workers it
reaps, from ``getrusage(RUSAGE_CHILDREN)`` around each fresh process, as ``/usr/bin/time``
counts it). Each ratio is taken pair by pair, A then B at once, ``--pairs`` times, the two
ratios' pairs interleaved (figures A, B, panda A, B, figures A, B, ...), so that a drift of the
machine's speed falls on both commands of a pair; printed: each pair, then the median ratio and
the median CPU of each command.

``--baseline REV``: the same pairs of the code at commit REV as well (a ``git worktree`` of it,
as ``bench_main_job.py --baseline`` makes one), in the same turns, printed beside this
checkout's; where REV's C++ sources differ from this checkout's, ``--baseline-native`` names the
compiled module built from them. ``--only NAME``: that ratio alone (printed, and to ``--out``: not to the results file). The table (both ratios side by side, a row per
code) goes to ``benchmarks/results/ratios.json`` (:func:`results.save`, with the machine it
was measured on), which the documentation's performance page shows; ``--out FILE``: also the
raw record, every pair, with the load average before and after.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack

from bench_main_job import ROOT, children_cpu, study_command, worktree
from results import machine, save, table

from pdsc.util.files import write_text

#: (name, the A command's arm and extra options, the B command's): A / B is the ratio.
RATIOS = (("figures", ("planar_3r", ()), ("planar_3r", ("--no-figures",))),
          ("panda", ("panda", ("--no-figures", "--t-end", "0.2")), ("planar_3r", ("--no-figures", "--t-end", "0.2"))))

#: Exit statuses of a study that ran (1: a run diverged, 3: contours skipped, as the panda's epitrochoid).
RAN = (0, 1, 3)


def cpu_of(arm, extra, tree):
    """CPU seconds (user + system) of one fresh ``pdsc study`` and every process it reaped."""
    with tempfile.TemporaryDirectory() as out:
        before = children_cpu()
        proc = subprocess.run(study_command(arm, 2, out, extra, tree), capture_output=True, text=True, cwd=out)
        cpu = children_cpu() - before
    if proc.returncode not in RAN:
        sys.exit(f"bench_ratios: pdsc study {' '.join(extra)} ({arm}) exited {proc.returncode}: "
                 f"{proc.stderr.strip()[-300:]}")
    return cpu


def commit(tree=None):
    return subprocess.run(["git", "-C", tree or ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()


def measure(trees, pairs, ratios=RATIOS):
    """{code label: {ratio name: [(cpu A, cpu B), ...]}}, the pairs interleaved over ratios and codes."""
    found = {label: {name: [] for name, _, _ in ratios} for label, _ in trees}
    for p in range(pairs):
        for name, (arm_a, extra_a), (arm_b, extra_b) in ratios:
            for label, tree in trees:
                a, b = cpu_of(arm_a, extra_a, tree), cpu_of(arm_b, extra_b, tree)
                found[label][name].append((a, b))
                print(f"  pair {p + 1} {name:<8} {label:<10} A {a:6.2f} s  B {b:6.2f} s  A/B {a / b:5.2f}",
                      flush=True)
    return found


def summary(found):
    """Per code and ratio: the median ratio of the pairs and the median CPU of A and of B."""
    return {label: {name: {"ratio_median": statistics.median(a / b for a, b in ps),
                           "cpu_a_median_s": statistics.median(a for a, _ in ps),
                           "cpu_b_median_s": statistics.median(b for _, b in ps),
                           "pairs": [[round(a, 3), round(b, 3)] for a, b in ps]}
                    for name, ps in per.items()}
            for label, per in found.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=3, help="pairs of each ratio (default 3)")
    ap.add_argument("--baseline", metavar="REV", help="also measure the code at commit REV")
    ap.add_argument("--baseline-native", metavar="FILE",
                    help="the compiled module (_native*.so) built from REV's C++ sources, where they differ from "
                         "this checkout's (e.g. the one in a checkout of REV)")
    ap.add_argument("--only", choices=[name for name, _, _ in RATIOS], help="measure this ratio alone")
    ap.add_argument("--out", default=None,
                    help="also write the raw record (every pair) to this JSON file")
    args = ap.parse_args()
    if args.pairs < 1:
        ap.error(f"--pairs must be >= 1; got {args.pairs}")
    ratios = [r for r in RATIOS if args.only in (None, r[0])]
    with ExitStack() as stack:
        trees = [("this", None)]
        commits = {"this": commit()}
        if args.baseline:
            tree = stack.enter_context(worktree(args.baseline, args.baseline_native))
            trees.insert(0, ("baseline", tree))
            commits["baseline"] = commit(tree)
        load_before = os.getloadavg()[0]
        t0 = time.perf_counter()
        results = summary(measure(trees, args.pairs, ratios))
    where = machine() | {"load_average_before": round(load_before, 2), "load_average_after": round(os.getloadavg()[0], 2)}
    print(f"\nmachine: {where['cpu']}, {where['cores']} cores, load average {load_before:.1f} before, "
          f"{where['load_average_after']:.1f} after; {time.perf_counter() - t0:.0f} s")
    print(f"{'code':<10} {'commit':<9} " + "  ".join(f"{name + ' A/B (A s, B s)':<28}" for name, _, _ in ratios))
    for label, per in results.items():
        cells = [f"{r['ratio_median']:5.2f}x ({r['cpu_a_median_s']:5.2f}, {r['cpu_b_median_s']:5.2f})"
                 for r in per.values()]
        print(f"{label:<10} {commits[label]:<9} " + "  ".join(f"{c:<28}" for c in cells))
    # One row per code, the ratios side by side.
    columns = ["code", "commit"] + [f"{name} {c}" for name, _, _ in ratios
                                    for c in ("A/B (median)", "A CPU [s]", "B CPU [s]")]
    rows = [[label, commits[label]] + [v for r in per.values()
                                       for v in (r["ratio_median"], r["cpu_a_median_s"], r["cpu_b_median_s"])]
            for label, per in results.items()]
    commands = "; ".join(f"{name}: A = `{' '.join(study_command(arm_a, 2, 'OUT', extra_a)[2:])}`, "
                         f"B = `{' '.join(study_command(arm_b, 2, 'OUT', extra_b)[2:])}`"
                         for name, (arm_a, extra_a), (arm_b, extra_b) in ratios)
    if args.only:
        print("--only: not written to benchmarks/results/ratios.json, which holds both ratios side by side")
    else:
        save("ratios", "CPU ratios of issue 29: the study with and without its figures, the panda against the paper arm",
             [table(columns, rows)],
             notes=f"Median over {args.pairs} interleaved pairs of the CPU (user + system) of each whole process tree "
                   f"(the study and its workers); load average {load_before:.2f} before, "
                   f"{where['load_average_after']:.2f} after. {commands}.")
    if args.out is None:
        return
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    record = {"measured": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "machine": where,
              "pairs": args.pairs, "commits": commits, "ratios": results,
              "commands": {name: {"A": " ".join(study_command(arm_a, 2, "OUT", extra_a)[2:]),
                                  "B": " ".join(study_command(arm_b, 2, "OUT", extra_b)[2:])}
                           for name, (arm_a, extra_a), (arm_b, extra_b) in ratios}}
    write_text(args.out, json.dumps(record, indent=1) + "\n")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
