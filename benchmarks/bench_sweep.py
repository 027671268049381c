"""Sweep throughput (runs per minute): serially in-process, and on 1 and 2 local Dask workers.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--t-end 1.0] [--payloads 0 0.5 1 2] [--engine native]``.
The sweep is the four controllers x the payload levels on the zigzag, cut at
``--t-end`` (default 1 s simulated per run), each configuration into a fresh
results folder. Printed per configuration: the cluster's start-up time (not
counted in the throughput), the sweep's wall time (the driver's, store writes
and the table included; every worker's first run also builds the trajectory),
runs per minute, and the speed-up over one worker. All measured in this one
invocation.
"""

import argparse
import tempfile
import time

from pdsc.sweep import SweepSpec, run_sweep


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=1.0, help="simulated seconds per run (default 1)")
    ap.add_argument("--payloads", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0])
    ap.add_argument("--engine", default="native", choices=["native", "python"])
    args = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    spec = SweepSpec.from_dict({"name": "bench", "base": {"contour": "zigzag", "t_end": args.t_end,
                                                               "engine": args.engine},
                                "grid": {"controller": ["TDC-PD", "PSC", "PDC-PD", "PDSC"],
                                         "payload_mass": args.payloads}})
    n = len(spec.runs)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out = run_sweep(spec, f"{tmp}/serial", serial=True, figures=False)
        rows.append(("serial (in-process)", 0.0, time.perf_counter() - t0, out))
        for workers in (1, 2):
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None)
            client = Client(cluster)
            startup = time.perf_counter() - t0
            t0 = time.perf_counter()
            out = run_sweep(spec, f"{tmp}/dask{workers}", client=client, figures=False)
            rows.append((f"Dask LocalCluster, {workers} worker(s)", startup, time.perf_counter() - t0, out))
            client.close()
            cluster.close()
    print(f"{n} runs (4 controllers x {len(args.payloads)} payloads, zigzag, {args.t_end:g} s simulated each, "
          f"{args.engine} engine)\n")
    print(f"{'configuration':<32} {'start-up [s]':>12} {'sweep [s]':>10} {'runs/min':>9} {'speed-up vs 1':>14}"
          f" {'sum of run wall times [s]':>26}")
    one = next(r[2] for r in rows if "1 worker" in r[0])
    for label, startup, wall, out in rows:
        failed = f"  ({out.n_failed} not ok)" if out.n_failed else ""
        run_sum = out.frame.drop_duplicates("key")["wall_time"].sum()
        print(f"{label:<32} {startup:12.2f} {wall:10.2f} {60 * n / wall:9.1f} {one / wall:14.2f} {run_sum:26.2f}"
              f"{failed}")


if __name__ == "__main__":
    main()
