"""The whole main job, ``pdsc study`` with every output, per arm: one against two worker processes
side by side, and where a serial study spends its time.

Run: ``.venv/bin/python benchmarks/bench_main_job.py [--arms planar_3r ur5 panda planar_10r]
[--jobs 1 2] [--repeat N] [--split-arms ARM ...] [--study-args "--ik-engine native"]
[--baseline REV]``.

Wall time: for each arm in turn, ``pdsc study [--urdf ARM] --jobs J --quiet --out TMP`` as a
fresh process (imports, placement, runs, stability section, figures, every file), once per J,
one after the other, all of that ``--repeat`` times; printed with the CPU time of the process and
its workers, the exit status (0 all runs fine, other: see ``pdsc study --help``), the load
average of the machine before each (other work on the machine slows the wall time, and a
parallel study most), then per arm the medians and the speed-up of the largest J over the
smallest (of the median walls).

Baseline (``--baseline REV``): the same studies, in the same turns, of the code at the
commit REV (a ``git worktree`` of it, removed afterwards, run by ``benchmarks/run_tree.py``),
printed beside this checkout's with the ratio of the median walls. REV is either pure Python
or has this checkout's C++ sources (``src/``, ``CMakeLists.txt``): it then runs on this
checkout's compiled module, copied into its tree, so that changes to the Python alone are
compared on one compiled closed loop. The cores of a shared machine differ in speed
from one machine to the next and from one minute to the next: the ratio of two codes measured
in turn in one invocation says more than either wall alone. For example ``--baseline cb648df``
compares with a pure-Python closed loop. The baseline's studies run with ``--quiet`` where its
code has the option (cb648df does not); ``--study-args`` go to both codes.

Machine (printed first and last): what two processes gain on this machine's cores with
nothing of pdsc's in the way: about the most a second worker can gain. A pure-Python loop (no
memory traffic, no lock, no I/O) is timed alone, then in two processes at once (the best of 3
each): the gain is twice the time alone over the time of the pair. 2.00x is two full cores; two
virtual cores that share one physical core, or a busy host, give less. A single process may also
run faster while the other core idles, and the cores' speed drifts: one reading varies by about
a tenth.

Split (on ``--split-arms``, default every arm; none with an empty list): the same study in
this process with one worker, its wall time divided, exclusively (a part called inside another counts in the inner one),
into set-up (loading, placement, trajectories, gains), simulations, contour distances
(``Contour.nearest_points``, behind ``distance`` and ``project``: in the metrics, whose
nearest points the path figures draw), the stability
section and figures, and the rest (metrics' other parts, writing files). All measured in this
one invocation.
"""

import argparse
import functools
import importlib.util
import os
import resource
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack, contextmanager

import numpy as np

ARMS = ("planar_3r", "ur5", "panda", "planar_10r")
PARTS = ("set-up", "simulations", "distances", "stability", "figures", "rest")


HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def study_command(arm, jobs, out, extra=(), tree=None):
    """``pdsc study`` of this checkout, or (``tree``) of another source tree, through run_tree.py."""
    if tree is None:
        cmd = [sys.executable, "-m", "pdsc", "study", "--quiet"]
    else:
        cmd = _tree_command(tree, "study") + (["--quiet"] if _has_quiet(tree) else [])
    cmd += ["--jobs", str(jobs), "--out", out]
    return cmd + ([] if arm == "planar_3r" else ["--urdf", arm]) + list(extra)


#: What the compiled module is built from: a commit with these as this checkout has them runs
#: on this checkout's build of it.
NATIVE_SOURCES = ("src", "CMakeLists.txt")


def _tree_command(tree, *args):
    """``pdsc ARGS`` of the source tree ``tree``, through run_tree.py."""
    return [sys.executable, os.path.join(HERE, "run_tree.py"), tree, *args]


@functools.lru_cache
def _has_quiet(tree):
    """Whether the ``pdsc study`` of ``tree`` has ``--quiet`` (asked of its ``--help``)."""
    return "--quiet" in subprocess.run(_tree_command(tree, "study", "--help"), capture_output=True, text=True).stdout


@contextmanager
def worktree(rev, native=None):
    """A detached ``git worktree`` of ``rev`` in a temporary folder, removed afterwards.

    Where ``rev`` has C++ sources (:data:`NATIVE_SOURCES`), they must be this checkout's: the
    compiled module of this checkout's install is then copied into the tree's ``pdsc/``, so that
    a commit that changed only Python runs on the same compiled closed loop. ``native``: the
    compiled module (a ``_native*.so`` built from ``rev``'s sources, e.g. in a checkout of it) to
    copy instead, for a ``rev`` whose C++ sources differ."""
    with tempfile.TemporaryDirectory() as parent:
        path = os.path.join(parent, "tree")
        subprocess.run(["git", "-C", HERE, "worktree", "add", "--detach", "--quiet", path, rev], check=True)
        try:
            if native is not None:
                if not os.path.isfile(native):
                    sys.exit(f"bench_main_job: no compiled module {native}")
                shutil.copy2(native, os.path.join(path, "pdsc"))
            elif os.path.isdir(os.path.join(path, "src")):
                if subprocess.run(["git", "-C", ROOT, "diff", "--quiet", rev, "--", *NATIVE_SOURCES]).returncode:
                    sys.exit(f"bench_main_job: the C++ sources of {rev} ({', '.join(NATIVE_SOURCES)}) differ from "
                             "this checkout's, so it has no compiled module to run on; choose a commit with the "
                             "same C++ sources or a pure-Python one")
                spec = importlib.util.find_spec("pdsc._native")
                if spec is None:
                    sys.exit("bench_main_job: this checkout has no compiled pdsc._native to lend the baseline; "
                             "run scripts/install first")
                shutil.copy2(spec.origin, os.path.join(path, "pdsc"))
            # Byte-compiled as scripts/install does this checkout: where PYTHONDONTWRITEBYTECODE is
            # set, each of its studies would otherwise compile its modules again, in its timed wall.
            subprocess.run([sys.executable, "-m", "compileall", "-q", os.path.join(path, "pdsc")], check=True,
                           stdout=subprocess.DEVNULL)
            yield path
        finally:
            subprocess.run(["git", "-C", HERE, "worktree", "remove", "--force", path], check=True)


def children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _spin(n):
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i & 7
    return time.perf_counter() - t0


def machine_gain(n=20_000_000, rounds=3):
    """(time of the loop alone, time of two at once, gain 2 t_alone / t_pair): the best of ``rounds``."""
    import multiprocessing
    ctx = multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")
    alone, pair = [], []
    with ctx.Pool(2) as pool:
        for _ in range(rounds):
            alone.append(pool.apply(_spin, (n,)))
            pair.append(max(pool.map(_spin, [n, n], chunksize=1)))
    t1, t2 = min(alone), min(pair)
    return t1, t2, 2 * t1 / t2


def print_machine_gain():
    t1, t2, gain = machine_gain()
    print(f"machine: a CPU-bound loop took {t1:.2f} s alone and {t2:.2f} s as two processes at once: "
          f"two processes do {gain:.2f}x the work of one (load average {os.getloadavg()[0]:.1f})", flush=True)


def wall_times(arms, jobs_list, extra=(), repeat=1, trees=(("", None),)):
    """(arm, code, jobs, wall s, CPU s of the process and its workers, exit status, load average
    before), ``repeat`` times for each arm, the codes (``trees``: (label, source tree or None for
    this checkout)) and in each the job counts in turn each time."""
    rows = []
    for arm in arms:
        for _ in range(repeat):
            for label, tree in trees:
                for jobs in jobs_list:
                    with tempfile.TemporaryDirectory() as out:
                        load = os.getloadavg()[0]
                        cpu0, t0 = children_cpu(), time.perf_counter()
                        proc = subprocess.run(study_command(arm, jobs, out, extra, tree), capture_output=True,
                                              text=True)
                        rows.append((arm, label, jobs, time.perf_counter() - t0, children_cpu() - cpu0,
                                     proc.returncode, load))
                        if proc.returncode not in (0, 1, 3):  # 1: a run diverged, 3: contours skipped
                            print(f"  {arm}{label} --jobs {jobs}: exit {proc.returncode}: "
                                  f"{proc.stderr.strip()[-300:]}", flush=True)
                    print(f"  {arm + label:<20} --jobs {jobs}: {rows[-1][3]:6.1f} s wall, {rows[-1][4]:6.1f} s CPU, "
                          f"exit {rows[-1][5]}, load average {load:.1f} before", flush=True)
    return rows


class Split:
    """Exclusive wall and CPU time per part: time spent in a nested part is taken from the enclosing one."""

    def __init__(self):
        self.total = dict.fromkeys(PARTS, 0.0)
        self.cpu = dict.fromkeys(PARTS, 0.0)
        self.stack = []

    @contextmanager
    def part(self, name):
        t0, c0 = time.perf_counter(), time.process_time()
        self.stack.append(np.zeros(2))
        try:
            yield
        finally:
            elapsed = np.array([time.perf_counter() - t0, time.process_time() - c0])
            inner = self.stack.pop()
            self.total[name] += elapsed[0] - inner[0]
            self.cpu[name] += elapsed[1] - inner[1]
            if self.stack:
                self.stack[-1] += elapsed

    def wrap(self, owner, attr, name):
        original = getattr(owner, attr)

        def timed(*args, **kwargs):
            with self.part(name):
                return original(*args, **kwargs)
        setattr(owner, attr, timed)
        return lambda: setattr(owner, attr, original)


def split_times(arm, extra=()):
    import pdsc.plotting
    import pdsc.experiments.study
    from pdsc.cli import main
    from pdsc.motion.contours import Contour

    split = Split()
    undo = [split.wrap(pdsc.experiments.study, "prepare", "set-up"), split.wrap(pdsc.experiments.study, "load_robot", "set-up"),
            split.wrap(pdsc.experiments.study, "simulate", "simulations"),
            split.wrap(Contour, "nearest_points", "distances"),
            split.wrap(pdsc.experiments.study, "case_stability", "stability"),
            split.wrap(pdsc.plotting, "contour_figures", "figures")]
    try:
        with tempfile.TemporaryDirectory() as out:
            argv = (["study", "--jobs", "1", "--quiet", "--out", out] + ([] if arm == "planar_3r" else ["--urdf", arm])
                    + list(extra))
            t0, c0 = time.perf_counter(), time.process_time()
            with split.part("rest"):
                status = main(argv)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        for u in undo:
            u()
    return wall, cpu, status, split.total, split.cpu


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--arms", nargs="+", default=list(ARMS))
    ap.add_argument("--jobs", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--split-arms", nargs="*", default=None, help="arms of the split (default: --arms; none: no split)")
    ap.add_argument("--study-args", default="", help="further options of every study, e.g. '--ik-engine native'")
    ap.add_argument("--repeat", type=int, default=1,
                    help="studies per arm and job count, the job counts taken in turn; the table shows medians "
                         "(on a shared machine the speed of the cores drifts from one minute to the next)")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also time the studies of the code at this commit (pure Python, or with this "
                         "checkout's C++ sources), in the same turns")
    args = ap.parse_args()
    extra = shlex.split(args.study_args)

    print_machine_gain()
    print("wall time of the whole main job (a fresh `pdsc study` process each):", flush=True)
    with ExitStack() as stack:
        trees = [("", None)]
        if args.baseline:
            trees.append((f" @{args.baseline}", stack.enter_context(worktree(args.baseline))))
        rows = wall_times(args.arms, args.jobs, extra, args.repeat, trees)
    j_max = max(args.jobs)
    median = "median of " + str(args.repeat) + " " if args.repeat > 1 else ""
    print(f"\n{'arm':<20}" + "".join(f" {'jobs ' + str(j) + ' wall':>12} {'CPU':>6}" for j in args.jobs)
          + f" {'speed-up':>9}  exit")
    walls = {}
    for arm in args.arms:
        for label, _ in trees:
            sel = {j: [r for r in rows if r[:3] == (arm, label, j)] for j in args.jobs}
            w = {j: (np.median([r[3] for r in sel[j]]), np.median([r[4] for r in sel[j]]),
                     ",".join(sorted({str(r[5]) for r in sel[j]}))) for j in args.jobs}
            walls[arm, label] = {j: w[j][0] for j in args.jobs}
            speed = w[min(args.jobs)][0] / w[j_max][0]
            print(f"{arm + label:<20}" + "".join(f" {w[j][0]:12.1f} {w[j][1]:6.1f}" for j in args.jobs)
                  + f" {speed:8.2f}x  {';'.join(w[j][2] for j in args.jobs)}")
    print(f"({median}wall and CPU in s; CPU summed over the process and its workers; speed-up of the median walls; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} now)")
    if args.baseline:
        label = trees[1][0]
        print(f"\nthis checkout against{label}, ratio of the median walls (how many times faster):")
        for arm in args.arms:
            print(f"{arm:<11}" + "".join(f"  jobs {j}: {walls[arm, label][j] / walls[arm, ''][j]:5.2f}x"
                                         for j in args.jobs))
    split_arms = args.arms if args.split_arms is None else args.split_arms
    if split_arms:
        print_split(split_arms, extra)
    print_machine_gain()


def print_split(split_arms, extra):
    print("\nwhere a serial study (--jobs 1, in this process) spends its time [s], wall and then CPU:")
    print(f"{'arm':<11} {'':4} {'total':>6}" + "".join(f" {p:>11}" for p in PARTS))
    for arm in split_arms:
        wall, cpu, status, parts, cpus = split_times(arm, extra)
        for label, total, by_part in (("wall", wall, parts), ("CPU", cpu, cpus)):
            print(f"{arm:<11} {label:4} {total:6.1f}" + "".join(f" {by_part[p]:11.2f}" for p in PARTS)
                  + ("" if status == 0 else f"  (exit {status})"), flush=True)
    print(f"(load average {os.getloadavg()[0]:.1f} now)")


if __name__ == "__main__":
    main()
