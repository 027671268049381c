"""Who is busy when: the CPU time of a command's process and of each process it starts,
sampled over its run. For a parallel ``pdsc study``: when each worker starts, how long the
parent works alone, when a worker runs out of work.

Run: ``.venv/bin/python benchmarks/cpu_timeline.py [--interval S] [--every N] -- COMMAND ...``,
for example ``-- .venv/bin/pdsc study --out /tmp/study --quiet``.

Every ``--interval`` seconds (default 0.1) the command's process and its descendants are
read (``psutil``: user plus system CPU time of each). Printed, one line per ``--every``
samples (default 5): the time since the start, and each process's CPU time so far in its own
column ("-" before it starts and after it ends), parent first, then the others in the order
they appeared; then each process's first and last time seen and its CPU time at the last
reading (a process that ends between two samples loses what it did after the last one), and
the wall time. The command's output is discarded; its exit status is this script's.
"""

import argparse
import shlex
import subprocess
import sys
import time

import psutil


def sample(command, interval):
    """Run ``command``; return its exit status, its wall time and the samples
    ``[(t, {pid: cpu_seconds}), ...]``, the command's process first in each."""
    start = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    root = psutil.Process(proc.pid)
    samples = []
    while proc.poll() is None:
        now = time.perf_counter() - start
        try:
            procs = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            break
        cpu = {}
        for p in procs:
            try:
                t = p.cpu_times()
            except psutil.NoSuchProcess:
                continue
            cpu[p.pid] = t.user + t.system
        samples.append((now, cpu))
        time.sleep(interval)
    status = proc.wait()
    return status, time.perf_counter() - start, samples


def table(samples, every):
    """The samples as text lines (see the module's docstring)."""
    pids = list(dict.fromkeys(pid for _, cpu in samples for pid in cpu))
    lines = ["   t [s]  " + "".join(f"{'pid ' + str(pid):>11}" for pid in pids)]
    for now, cpu in samples[::max(1, every)]:
        lines.append(f"{now:8.2f}  " + "".join(f"{cpu[pid]:11.2f}" if pid in cpu else f"{'-':>11}" for pid in pids))
    lines.append("")
    for pid in pids:
        seen = [(now, cpu[pid]) for now, cpu in samples if pid in cpu]
        lines.append(f"pid {pid}: seen from {seen[0][0]:.2f} s to {seen[-1][0]:.2f} s, "
                     f"{seen[-1][1]:.2f} s of CPU at the last reading")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--interval", type=float, default=0.1, help="seconds between samples (default 0.1)")
    parser.add_argument("--every", type=int, default=5, help="print one line per this many samples (default 5)")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="the command to run, after --")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command given: put it after --")
    if not args.interval > 0:
        parser.error(f"--interval must be > 0; got {args.interval}")
    status, wall, samples = sample(command, args.interval)
    print("\n".join(table(samples, args.every)))
    print(f"wall {wall:.2f} s, exit status {status}: {shlex.join(command)}")
    return status


if __name__ == "__main__":
    sys.exit(main())
