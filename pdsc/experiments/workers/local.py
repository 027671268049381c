"""The local side of :func:`pdsc.experiments.sweep.driver.run_sweep`: a pool of worker processes on this machine.

Runs go to the workers in chunks (many runs per task, as on Dask: see
:func:`chunks`), at most a window of chunks out at a time, and each chunk is
stored as soon as it returns. On Linux the workers are forked
(:data:`pdsc.experiments.workers.pool.START_METHOD`): they start with what the driver imported and
prepared (the arm, the contour's trajectory and reference, the packed C++
forms), so no worker prepares anything before its first run; elsewhere they
are spawned.

A worker process that dies (killed, or crashed in compiled code) breaks the
pool (``BrokenProcessPool``); the pool is made again and the unfinished runs
sent out again. Each worker marks in memory shared with the driver which run it
is in: the runs that were running when the pool broke are rerun one at a time,
alone in the pool, so that a run that kills its worker is known for certain; a
run that kills its worker :data:`MAX_DEATHS` times alone is stored as
``"lost"`` (rerun on resume) and the sweep goes on.
"""

from __future__ import annotations

import collections
import gc
import math
import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from pdsc.errors import PdscError, keyword
from pdsc.experiments.workers.pool import START_METHOD, one_blas_thread, one_blas_thread_when_spawned, start_workers

__all__ = [
    "MAX_CHUNK",
    "CHUNKS_PER_THREAD",
    "MAX_DEATHS",
    "MAX_EMPTY_BREAKS",
    "NOT_STARTED",
    "STARTED",
    "DONE",
    "chunks",
    "lost",
    "stop_pool",
    "run_local",
]

#: Largest number of runs per task: short runs on the native engine are sent out many at a
#: time, so that handing them out costs little beside running them.
MAX_CHUNK = 16
#: Tasks per worker that the default chunk size leaves at least (for balance at the end).
CHUNKS_PER_THREAD = 8
#: Times a run may kill its worker process, running alone, before it is stored as "lost".
MAX_DEATHS = 3
#: Pool breaks in a row with no run started (workers that die at start) before the sweep gives up.
MAX_EMPTY_BREAKS = 3

NOT_STARTED, STARTED, DONE = 0, 1, 2


def chunks(items, threads, chunk_size=None) -> list:
    """``items`` cut into tasks of ``chunk_size`` (default: at most :data:`MAX_CHUNK`, and small
    enough for :data:`CHUNKS_PER_THREAD` tasks per worker thread)."""
    size = chunk_size or max(1, min(MAX_CHUNK, len(items) // (CHUNKS_PER_THREAD * max(1, threads))))
    return [items[i:i + size] for i in range(0, len(items), size)]


def lost(params, reason) -> dict:
    """The record of a run that the workers failed (a worker that kept dying): rerun on resume."""
    return {"key": params.key, "params": params.to_dict(), "status": "lost", "error": reason, "rows": [],
            "wall_time": math.nan, "t_simulated": 0.0, "solver": {}, "worker": None, "finished": time.time()}


# ------------------------------------------------------------------------ in the worker
_state = None


def _worker_init(state, driver):
    """Each worker: the shared run states; one BLAS thread; Ctrl-C left to the driver; dies with it."""
    global _state
    _state = state
    one_blas_thread()
    # The driver stops the workers on Ctrl-C (after storing what finished); a worker
    # interrupted itself would only fail its chunk.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform == "linux":
        # A driver killed outright (SIGKILL) takes its workers with it: PR_SET_PDEATHSIG.
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)
        if os.getppid() != driver:  # it died before that
            os._exit(1)


def _run_items(task, items):
    """Run ``[(index, params), ...]`` one after another, marking each run's state for the driver."""
    records = []
    for i, params in items:
        _state[i] = STARTED
        records.append(task(params))
        _state[i] = DONE
    return records


# ------------------------------------------------------------------------ in the driver
def _pool(workers, state, context):
    one_blas_thread_when_spawned()
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_init,
                               initargs=(state, os.getpid()))


def _start(pool):
    """Fork the pool's workers now (they start at the first task) with the collector's
    objects frozen: a forked worker's collections then leave the pages it shares with
    the driver unwritten (copy on write), as Python's ``gc.freeze`` documents."""
    gc.freeze()
    try:
        start_workers(pool).result()
    except BrokenProcessPool:
        pass  # workers that die at start: the first chunk sent out says so
    finally:
        gc.unfreeze()


def stop_pool(pool, join_timeout=5.0):
    """Stop a ProcessPoolExecutor now (an interrupt): cancel what is queued and end the workers
    running tasks; wait up to ``join_timeout`` s for each to exit (None: not at all)."""
    # concurrent.futures has no public way to end running workers before Python 3.14
    # (terminate_workers); waiting would take up to a chunk of runs.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        p.terminate()
    if join_timeout is not None:
        for p in processes:
            p.join(join_timeout)


def _drain(pool, state, batches, stored, task, window):
    """Send out ``batches`` (a deque of ``[(index, params), ...]``), at most ``window`` at a time,
    storing each as it returns; None, or when the pool broke, the batches that were out."""
    in_flight = {}
    while batches or in_flight:
        while batches and len(in_flight) < window:
            batch = batches.popleft()
            for i, _ in batch:
                state[i] = NOT_STARTED
            try:
                in_flight[pool.submit(_run_items, task, batch)] = batch
            except BrokenProcessPool:
                batches.appendleft(batch)
                return list(in_flight.values())
        done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
        broken = False
        for fut in done:
            exc = fut.exception()
            if exc is None:
                stored(fut.result())
                del in_flight[fut]
            elif isinstance(exc, BrokenProcessPool):
                broken = True
            else:
                raise exc
        if broken:
            return list(in_flight.values())
    return None


def run_local(todo, stored, task, *, workers, chunk_size=None, max_in_flight=None, start_method=None):
    """Run ``todo`` (RunParams) on ``workers`` local processes, ``task(params) -> record`` each;
    ``stored(records)`` per finished chunk, in this process.

    ``start_method``: multiprocessing's (default :data:`pdsc.experiments.workers.pool.START_METHOD`);
    the other arguments are :func:`pdsc.experiments.sweep.driver.run_sweep`'s.
    """
    context = multiprocessing.get_context(start_method or START_METHOD)
    items = list(enumerate(todo))
    state = context.RawArray("b", max(1, len(items)))
    queue = collections.deque(chunks(items, workers, chunk_size))
    size = len(queue[0]) if queue else 1
    window = max(workers, max_in_flight // size) if max_in_flight else 4 * workers
    suspects = collections.deque()      # runs that were running when a worker died: rerun alone
    deaths = collections.Counter()      # times each run killed its worker, alone
    empty_breaks = 0
    while queue or suspects:
        alone = bool(suspects)
        batches = collections.deque([[suspects.popleft()]]) if alone else queue
        pool = _pool(workers, state, context)
        try:
            _start(pool)
            unfinished = _drain(pool, state, batches, stored, task, 1 if alone else window)
        except BaseException:
            stop_pool(pool)
            raise
        # After a break: once the workers are gone, the runs' states are final.
        pool.shutdown(wait=True)
        if unfinished is None:
            continue
        if alone:  # a suspect not sent out (the pool broke first) waits for the next pool
            suspects.extendleft(item for batch in reversed(batches) for item in reversed(batch))
        running = [(i, p) for batch in unfinished for i, p in batch if state[i] == STARTED]
        # The runs that had not started (or had finished, unreported) go out again as they were.
        again = [[(i, p) for i, p in batch if state[i] != STARTED] for batch in unfinished]
        empty_breaks = 0 if running else empty_breaks + 1
        if empty_breaks >= MAX_EMPTY_BREAKS:
            raise PdscError(f"the local worker processes died {MAX_EMPTY_BREAKS} times before starting "
                            f"a run ({context.get_start_method()} start); run with {keyword('serial', True)} to see why")
        if not alone:
            suspects.extend(running)
            queue.extendleft(reversed([batch for batch in again if batch]))
            continue
        suspects.extendleft(item for batch in reversed(again) for item in reversed(batch))
        for i, params in running:
            deaths[i] += 1
            if deaths[i] < MAX_DEATHS:
                suspects.appendleft((i, params))
            else:
                stored([lost(params, f"the worker process running this run died {MAX_DEATHS} times, with the "
                                     "run alone in the pool (killed, or crashed in compiled code); it is rerun "
                                     f"on {keyword('resume', True)} (run it with {keyword('serial', True)} to see "
                                     "the crash)")])
