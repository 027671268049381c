"""The Dask side of :func:`pdsc.sweep.run_sweep`: the cluster, its checks, and runs sent out in chunks.

A sweep's runs go to the workers many per task (``chunk_size``), so that the
scheduler's cost of a task, which is of the order of a whole 1 s run on the
native engine, is paid once per chunk; at most a window of chunks is out at a
time, so that a long sweep does not flood the scheduler. A chunk comes back, and
is stored, whole. A worker that dies takes its unfinished chunks with it; Dask
runs them again elsewhere, and the runs of a chunk whose workers keep dying are
returned as ``"lost"`` (rerun on resume).
"""

from __future__ import annotations

import math
import os
import time
import uuid

from .errors import PdscError


def _connect(scheduler, workers):
    """A dask.distributed Client (and the LocalCluster it owns, if any)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise PdscError("parallel sweeps need dask.distributed: pip install 'dask[distributed]' "
                        "(or run serially with --serial)") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise PdscError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None
    cluster = local_cluster(workers or os.cpu_count() or 1)
    return Client(cluster), cluster


#: Dask settings of the local cluster a sweep starts: without the dashboard's statistical
#: profiler, work stealing (the scheduler hands out chunks as workers free up) and
#: sub-second monitors, an idle cluster of 2 workers took 12 % of a core instead of 20 %,
#: taken from the runs on a 2-core machine.
LEAN_CLUSTER = {"distributed.worker.profile.enabled": False, "distributed.scheduler.work-stealing": False,
                "distributed.admin.system-monitor.interval": "2s",
                "distributed.worker.memory.monitor-interval": "1s",
                "distributed.admin.event-loop-monitor-interval": "1s"}


def local_cluster(workers):
    """A ``LocalCluster`` of ``workers`` processes, one thread each, on loopback, with :data:`LEAN_CLUSTER`."""
    import dask
    from dask.distributed import LocalCluster
    with dask.config.set(LEAN_CLUSTER):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address=None)


def _check_workers(client, where, timeout, probe):
    """Say what was observed when the cluster cannot run pdsc: no worker, or workers that cannot import it.

    ``exec`` of an import is sent rather than a pdsc function, which a worker without
    pdsc could not even unpickle; each worker's own error is reported.
    """
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        hint = f" (start some with `dask worker {where}`)" if "://" in where else ""
        raise PdscError(f"no Dask worker connected to the scheduler at {where} within {timeout:g} s{hint}") from None
    answers = client.run(exec, "import pdsc.sweep", on_error="return")
    failed = {w: r for w, r in answers.items() if isinstance(r, BaseException)}
    if failed:
        worker, exc = next(iter(failed.items()))
        raise PdscError(f"{len(failed)} of the {len(answers)} Dask worker(s) connected to {where} cannot import "
                        f"pdsc; {worker} says {type(exc).__name__}: {exc} (install pdsc in the workers' "
                        "environment)")
    try:
        client.submit(probe, pure=False).result(timeout=timeout)
    except TimeoutError:
        raise PdscError(f"the Dask workers at {where} import pdsc but ran no task within {timeout:g} s") from None
    except Exception as exc:
        raise PdscError(f"the Dask workers at {where} import pdsc but cannot run its tasks: "
                        f"{type(exc).__name__}: {exc}") from None


#: Largest number of runs per Dask task (a 1 s run takes about 10 ms on the native engine).
MAX_CHUNK = 16
#: Tasks per worker thread that the default chunk size leaves at least (for balance at the end).
CHUNKS_PER_THREAD = 8


def _lost(params, exc) -> dict:
    """The record of a run that the cluster failed (e.g. a worker that kept dying): rerun on resume."""
    return {"key": params.key, "params": params.to_dict(), "status": "lost", "error": f"{type(exc).__name__}: {exc}",
            "rows": [], "wall_time": math.nan, "t_simulated": 0.0, "solver": {}, "worker": None,
            "finished": time.time()}


def run_distributed(todo, stored, task, probe, *, scheduler=None, workers=None, client=None, max_in_flight=None,
                    worker_timeout=60.0, chunk_size=None):
    """Run ``todo`` (RunParams) on Dask in chunks of ``task(chunk) -> records``; ``stored(records)`` per chunk.

    ``probe`` is a task the workers run first (:func:`pdsc.sweep.worker_info`); the
    other arguments are :func:`pdsc.sweep.run_sweep`'s.
    """
    from dask.distributed import as_completed
    owned = client is None
    if owned:
        client, cluster = _connect(scheduler, workers)
    try:
        _check_workers(client, scheduler or "the local cluster", worker_timeout, probe)
        threads = sum(client.nthreads().values()) or 1
        size = chunk_size or max(1, min(MAX_CHUNK, len(todo) // (CHUNKS_PER_THREAD * threads)))
        window = max(threads, max_in_flight // size) if max_in_flight else 4 * threads
        pending = (todo[i:i + size] for i in range(0, len(todo), size))
        by_future = {}
        # A fresh suffix per call: a resumed sweep must not collide with the
        # cancelled keys of an interrupted one still known to the scheduler.
        token = uuid.uuid4().hex[:8]

        def submit_next():
            chunk = next(pending, None)
            if chunk is not None:
                fut = client.submit(task, chunk, key=f"pdsc-runs-{chunk[0].key}-{len(chunk)}-{token}")
                by_future[fut.key] = chunk
                return fut
            return None

        futures = as_completed([f for f in (submit_next() for _ in range(window)) if f is not None], loop=client.loop)
        try:
            for fut in futures:
                chunk = by_future.pop(fut.key)
                try:
                    # Waits where the chunk had finished on a worker that died before its
                    # result was fetched: the scheduler computes it again (its status is
                    # then no longer "finished", yet nothing is lost).
                    records = fut.result()
                except Exception as exc:
                    # The runs themselves never raise (execute catches); this is the cluster
                    # failing the task, e.g. a worker that kept dying (KilledWorker).
                    records = [_lost(params, exc) for params in chunk]
                fut.release()
                # The next chunk goes out before this one is written: no worker waits on the disk.
                nxt = submit_next()
                if nxt is not None:
                    futures.add(nxt)
                stored(records)
        except BaseException:
            client.cancel(list(futures.futures))
            raise
    finally:
        if owned:
            client.close()
            if cluster is not None:
                cluster.close()
