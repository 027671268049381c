"""Sweep throughput (runs per minute): serially, on the local process pool, and on local Dask workers.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--t-end 1.0] [--levels 100] [--engine native]``.
The sweep is the four controllers x ``--levels`` payload masses from 0 to 2 kg on
the zigzag, cut at ``--t-end`` (default 1 s simulated per run), each
configuration into a fresh results folder, all in this one invocation:

- serially in this process;
- on the local pool of 1 and of 2 worker processes (``pdsc sweep --workers N``,
  :mod:`pdsc.experiments.workers.local`: forked on Linux after this process prepared the arm
  and contour), runs chunked into tasks; and on 2 with one run per task
  (``chunk_size=1``): what the chunking buys;
- on a Dask ``LocalCluster`` of 1 and of 2 worker processes (one thread each, as
  :func:`pdsc.experiments.workers.cluster.local_cluster` starts one; ``run_sweep(..., client=...)``),
  runs chunked into tasks as for the pool.

Before each configuration this process forgets what earlier ones prepared (the
arm, contour, trajectory, reference and plants it keeps), so that each pays its
preparation as a fresh ``pdsc sweep`` does; pandas and pyarrow are imported by
the first configuration's table, as Pinocchio and pdsc are by this process.

Printed per configuration: the Dask cluster's start-up (not counted in the
throughput; the pool starts inside the sweep, and its start-up is counted), the
sweep's wall time (the driver's: store writes, the table and summary included,
and the preparation: by the driver before the pool forks, or by every Dask
worker before its first run), runs per minute, and the CPU time the sweep took
(driver, with Dask's in-process scheduler, plus the workers), per run. The load
average is printed beside: on a machine that other work keeps busy, the wall
time of 2 workers says little, and the CPU per run says what 2 free cores give.

Last, where one run's CPU time goes (serially, in the order a sweep runs them,
the arm and trajectory already prepared), stage by stage of :func:`pdsc.experiments.sweep.execute.execute`.
"""

import argparse
import collections
import os
import resource
import tempfile
import time

import numpy as np
import psutil

import pdsc.sim.native
import pdsc.experiments.sweep.execute as sweep
from pdsc.experiments.sweep.driver import run_sweep
from pdsc.experiments.sweep.spec import SweepSpec
from pdsc.experiments.sweep.store import ResultStore
from pdsc.experiments.workers.cluster import local_cluster
from results import save, table


def cpu_seconds(pids):
    total = 0.0
    for pid in pids:
        try:
            t = psutil.Process(pid).cpu_times()
        except psutil.NoSuchProcess:
            continue
        total += t.user + t.system
    return total


def children_cpu_seconds():
    """CPU time of this process's children that have ended and been waited for (the pool's workers)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_configuration(spec, out, kind, workers=None, chunk_size=None):
    """(start-up, wall, CPU seconds, outcome) of one configuration; kind "serial", "pool" or "dask"."""
    sweep._local.__dict__.clear()  # what an earlier configuration prepared in this process
    me = os.getpid()
    if kind != "dask":
        c0, t0 = cpu_seconds([me]) + children_cpu_seconds(), time.perf_counter()
        outcome = run_sweep(spec, out, serial=kind == "serial", workers=workers, figures=False,
                            chunk_size=chunk_size)
        return 0.0, time.perf_counter() - t0, cpu_seconds([me]) + children_cpu_seconds() - c0, outcome
    from dask.distributed import Client
    t0 = time.perf_counter()
    cluster = local_cluster(workers)
    client = Client(cluster)
    client.wait_for_workers(workers)
    startup = time.perf_counter() - t0
    # Workers and their nannies, and this process (the client, the scheduler and the store).
    pids = [me] + [p.pid for p in psutil.Process(me).children(recursive=True)]
    try:
        c0, t0 = cpu_seconds(pids), time.perf_counter()
        outcome = run_sweep(spec, out, client=client, figures=False, chunk_size=chunk_size)
        return startup, time.perf_counter() - t0, cpu_seconds(pids) - c0, outcome
    finally:
        client.close()
        cluster.close()


def breakdown(spec, repeat):
    """CPU milliseconds per run of each stage of execute (serially, after a first pass that prepares)."""
    stages = collections.defaultdict(float)
    patched = [(pdsc.sim.native, "run", "closed loop (compiled, pdsc._native.simulate)"),
               (pdsc.sim.native, "pack", "packing the run for C++"), (sweep, "simulate", "simulate"),
               (sweep, "compute_metrics", "metrics"), (sweep, "make_controller", "controller")]
    originals = [(mod, name, getattr(mod, name)) for mod, name, _ in patched]

    def timed(fn, label):
        def wrapper(*args, **kwargs):
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                stages[label] += time.thread_time() - t0
        return wrapper

    runs = sweep.in_cache_order(list(spec.runs))  # the order run_sweep runs them in
    for params in runs:
        sweep.execute(params)
    try:
        for mod, name, label in patched:
            setattr(mod, name, timed(getattr(mod, name), label))
        t0 = time.thread_time()
        for _ in range(repeat):
            records = [sweep.execute(params) for params in runs]
        total = time.thread_time() - t0
    finally:
        for mod, name, fn in originals:
            setattr(mod, name, fn)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.thread_time()
        ResultStore(tmp).write_many(records)
        store = time.thread_time() - t0
    n = repeat * len(spec.runs)
    inner = stages.pop("simulate")
    closed_loop, packing = stages["closed loop (compiled, pdsc._native.simulate)"], stages["packing the run for C++"]
    stages["simulate, besides the two above (log, desired motion)"] = inner - closed_loop - packing
    stages["the rest (parameters, perturbation, plant, record)"] = total - inner - stages["metrics"] \
        - stages["controller"]
    rows = [(label, 1e3 * v / n) for label, v in stages.items()]
    rows.append(("total per run", 1e3 * total / n))
    rows.append(("storing a run (driver: its JSON file and log line)", 1e3 * store / len(records)))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=1.0, help="simulated seconds per run (default 1)")
    ap.add_argument("--levels", type=int, default=100, help="payload levels from 0 to 2 kg (default 100)")
    ap.add_argument("--engine", default="native", choices=["native", "python"])
    ap.add_argument("--repeat", type=int, default=2, help="passes over the sweep for the per-run breakdown")
    args = ap.parse_args()
    spec = SweepSpec.from_dict({"name": "bench", "base": {"contour": "zigzag", "t_end": args.t_end,
                                                          "engine": args.engine},
                                "grid": {"controller": ["TDC-PD", "PSC", "PDC-PD", "PDSC"],
                                         "payload_mass": [float(m) for m in np.linspace(0.0, 2.0, args.levels)]}})
    n = len(spec.runs)
    configurations = [("serial (in-process)", "serial", None, None), ("pool, 1 worker", "pool", 1, None),
                      ("pool, 2 workers", "pool", 2, None), ("pool, 2 workers, 1 run per task", "pool", 2, 1),
                      ("Dask, 1 worker", "dask", 1, None), ("Dask, 2 workers", "dask", 2, None)]
    rows, results = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, kind, workers, chunk) in enumerate(configurations):
            load = os.getloadavg()[0]
            startup, wall, cpu, outcome = run_configuration(spec, f"{tmp}/{i}", kind, workers, chunk)
            rows.append((label, startup, wall, cpu, load, outcome))
            results.append(outcome.frame.drop(columns=["wall_time", "worker"]).reset_index(drop=True))
    same = all(r.equals(results[0]) for r in results[1:])
    print(f"{n} runs (4 controllers x {args.levels} payloads from 0 to 2 kg, zigzag, {args.t_end:g} s simulated "
          f"each, {args.engine} engine); every configuration's table identical to the serial one: {same}\n")
    print(f"{'configuration':<34} {'start-up [s]':>12} {'sweep [s]':>10} {'runs/min':>9} {'CPU [s]':>8}"
          f" {'CPU/run [ms]':>13} {'load before':>11}")
    for label, startup, wall, cpu, load, outcome in rows:
        failed = f"  ({outcome.n_failed} not ok)" if outcome.n_failed else ""
        print(f"{label:<34} {startup:12.2f} {wall:10.2f} {60 * n / wall:9.0f} {cpu:8.2f} {1e3 * cpu / n:13.2f}"
              f" {load:11.2f}{failed}")
    print(f"\nOne run's CPU time, serially, by stage (ms, mean over {args.repeat} x {n} runs):")
    stages = breakdown(spec, args.repeat)
    for label, ms in stages:
        print(f"  {label:<70} {ms:7.3f}")
    save("bench_sweep", "Sweep throughput", [
        table(["configuration", "start-up [s]", "sweep [s]", "runs/min", "CPU [s]", "CPU/run [ms]", "load before"],
              [(label, startup, wall, 60 * n / wall, cpu, 1e3 * cpu / n, load)
               for label, startup, wall, cpu, load, _ in rows],
              f"{n} runs (4 controllers x {args.levels} payloads, zigzag, {args.t_end:g} s simulated each, "
              f"{args.engine} engine); tables identical to the serial one: {same}"),
        table(["stage", "CPU per run [ms]"], stages, f"one run by stage, serially (mean over {args.repeat} x {n} runs)")])


if __name__ == "__main__":
    main()
