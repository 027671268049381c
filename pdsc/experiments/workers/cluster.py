"""The Dask side of :func:`pdsc.experiments.sweep.driver.run_sweep`: the client, its checks, and runs sent out in chunks.

A sweep's runs go to the workers many per task (``chunk_size``), so that the
scheduler's cost of a task, which is of the order of a whole 1 s run on the
native engine, is paid once per chunk; at most a window of chunks is out at a
time, so that a long sweep does not flood the scheduler. A chunk comes back, and
is stored, whole. A worker that dies takes its unfinished chunks with it; Dask
runs them again elsewhere, and the runs of a chunk whose workers keep dying are
returned as ``"lost"`` (rerun on resume). A cluster that has lost every worker is
waited for a bounded time (``worker_timeout``: its nannies restart their workers,
or someone starts new ones), looked at once a second; after that the outstanding
chunks are cancelled and :class:`WorkersLost` is raised. Dask itself would wait
forever, and a killed worker can leave a ``LocalCluster`` with none: a nanny
whose worker was removed while the scheduler fetched a result from it does not
always start another.
"""

from __future__ import annotations

import logging
import queue
import time
import uuid

from pdsc.errors import PdscError, keyword
from pdsc.experiments.workers.local import chunks, lost
from pdsc.util.extras import require_extra

__all__ = ["LEAN_CLUSTER", "WorkersLost", "local_cluster", "run_distributed"]


def _connect(scheduler):
    """A dask.distributed Client of the scheduler at ``scheduler``."""
    require_extra("sweep", "dask.distributed", feature=f"a Dask cluster ({keyword('scheduler')})")
    from dask.distributed import Client
    try:
        return Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise PdscError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None


#: Dask settings of :func:`local_cluster`: no statistical profiler for the dashboard, no
#: work stealing (the scheduler hands out chunks as workers free up) and no sub-second
#: monitors, so that an idle cluster takes as little as it can of the cores the runs need.
LEAN_CLUSTER = {"distributed.worker.profile.enabled": False, "distributed.scheduler.work-stealing": False,
                "distributed.admin.system-monitor.interval": "2s",
                "distributed.worker.memory.monitor-interval": "1s",
                "distributed.admin.event-loop-monitor-interval": "1s"}


def local_cluster(workers):
    """A ``LocalCluster`` of ``workers`` processes, one thread each, on loopback, with :data:`LEAN_CLUSTER`
    (for ``run_sweep(..., client=Client(local_cluster(n)))``: a local sweep on Dask, e.g. for its dashboard)."""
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
    answers = client.run(exec, "import pdsc.experiments.sweep.driver", on_error="return")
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


class WorkersLost(PdscError):
    """Every worker of the cluster was lost and none came back within the wait (the runs stored so far are kept).

    Attributes
    ----------
    where : str, the scheduler's address
    waited : float, seconds waited for a worker
    """

    def __init__(self, where, waited):
        super().__init__(f"every Dask worker of the scheduler at {where} was lost and none came back within "
                         f"{waited:g} s")
        self.where, self.waited = where, waited


class _Watch:
    """Raises :class:`WorkersLost` when the scheduler has had no worker for ``timeout`` seconds in a row."""

    def __init__(self, client, where, timeout):
        self.client, self.where, self.timeout = client, where, timeout
        self.since = None

    def __call__(self):
        if self.client.nthreads():
            self.since = None
        elif self.since is None:
            self.since = time.monotonic()
        elif time.monotonic() - self.since >= self.timeout:
            raise WorkersLost(self.where, self.timeout)


def _next_done(done, watch):
    """The next future put in the queue ``done`` (by its done-callback), ``watch`` called each second meanwhile."""
    while True:
        try:
            return done.get(timeout=_POLL)
        except queue.Empty:
            watch()


class _QuietAllExit(logging.Filter):
    """Drops asyncio's report of a ``Client._gather`` helper task that ended in Dask's internal ``AllExit``.

    A chunk's result fetched with a timeout (:func:`_records`) that expires leaves such a
    task behind; it ends, unawaited, when its future is released or cancelled, and asyncio
    would print its traceback on the terminal of a command that has nothing wrong.
    """

    def filter(self, record):
        exc = record.exc_info[1] if record.exc_info else None
        return type(exc).__name__ != "AllExit"


def _quiet_gather_helpers():
    """Install :class:`_QuietAllExit` on the ``asyncio`` logger (once)."""
    log = logging.getLogger("asyncio")
    if not any(isinstance(f, _QuietAllExit) for f in log.filters):
        log.addFilter(_QuietAllExit())


def _records(fut, chunk, watch):
    """The records of a done chunk's future; lost records when the cluster failed its task."""
    while True:
        try:
            # Waits where the chunk had finished on a worker that died before its
            # result was fetched: the scheduler computes it again (its status is
            # then no longer "finished", yet nothing is lost).
            return fut.result(timeout=_POLL)
        except TimeoutError:
            watch()
        except Exception as exc:
            # The runs themselves never raise (execute catches); this is the cluster
            # failing the task, e.g. a worker that kept dying (KilledWorker).
            return [lost(params, f"{type(exc).__name__}: {exc}") for params in chunk]


#: Seconds between two looks at the scheduler's workers while the driver waits on its chunks.
_POLL = 1.0


def run_distributed(todo, stored, task, probe, *, scheduler=None, client=None, max_in_flight=None,
                    worker_timeout=60.0, chunk_size=None):
    """Run ``todo`` (RunParams) on Dask in chunks of ``task(chunk) -> records``; ``stored(records)`` per chunk.

    ``probe`` is a task the workers run first (:func:`pdsc.experiments.sweep.execute.worker_info`); the
    other arguments are :func:`pdsc.experiments.sweep.driver.run_sweep`'s. Chunks are cut as for the
    local pool (:func:`pdsc.experiments.workers.local.chunks`).
    """
    owned = client is None
    if owned:
        client = _connect(scheduler)
    where = scheduler or client.scheduler.address
    _quiet_gather_helpers()
    try:
        _check_workers(client, where, worker_timeout, probe)
        threads = sum(client.nthreads().values()) or 1
        all_chunks = chunks(todo, threads, chunk_size)
        size = len(all_chunks[0]) if all_chunks else 1
        window = max(threads, max_in_flight // size) if max_in_flight else 4 * threads
        remaining = iter(all_chunks)
        by_future = {}
        # A fresh suffix per call: a resumed sweep must not collide with the
        # cancelled keys of an interrupted one still known to the scheduler.
        token = uuid.uuid4().hex[:8]

        def submit_next():
            chunk = next(remaining, None)
            if chunk is not None:
                fut = client.submit(task, chunk, key=f"pdsc-runs-{chunk[0].key}-{len(chunk)}-{token}")
                by_future[fut.key] = chunk
                # Called in a thread of the client's when the task ends (or fails, or is cancelled).
                fut.add_done_callback(done.put)
                return fut
            return None

        watch = _Watch(client, where, worker_timeout)
        done = queue.SimpleQueue()
        pending = {f for f in (submit_next() for _ in range(window)) if f is not None}
        try:
            while pending:
                fut = _next_done(done, watch)
                pending.discard(fut)
                chunk = by_future.pop(fut.key)
                records = _records(fut, chunk, watch)
                fut.release()
                # The next chunk goes out before this one is written: no worker waits on the disk.
                nxt = submit_next()
                if nxt is not None:
                    pending.add(nxt)
                stored(records)
        except BaseException:
            client.cancel(list(pending))
            raise
    finally:
        if owned:
            client.close()
