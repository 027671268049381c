"""The driver of a parameter sweep: every run of a spec, in parallel, stored run by run.

:func:`run_sweep` expands a :class:`~pdsc.experiments.sweep.spec.SweepSpec` into its
runs and executes them on worker processes on this machine
(:mod:`pdsc.experiments.workers.local`: forked on Linux, after this process has
prepared what the runs share), on a Dask cluster (the scheduler at a given address,
or a given client: :mod:`pdsc.experiments.workers.cluster`), or serially in this process.

Nothing is lost: the driver writes every finished run to the results store
(:class:`~pdsc.experiments.sweep.store.ResultStore`, one small JSON file per run,
named by a hash of the run's parameters) as soon as it arrives, so an interrupted
sweep (Ctrl-C, a killed worker or driver, a crashed run) resumes without redoing
finished runs. The runs go out in chunks, many runs per task, and arrive, and are
stored, when their chunk is done. A run that diverges or raises is stored with its
status and error; it does not stop the sweep. When a worker dies, its unfinished
runs are run again (by the local pool, made again; on Dask, elsewhere); a run whose
workers keep dying is stored as ``"lost"`` and rerun on resume. Each worker keeps
what its runs share (the prepared case, plants) between runs; runs that share a
plant go out together. The tables and figures are
:mod:`pdsc.experiments.sweep.results`'.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from pdsc.errors import PdscError, keyword
from pdsc.experiments.sweep.execute import execute, execute_chunk, in_cache_order, worker_info
from pdsc.experiments.sweep.results import results_frame, summary_figures, summary_markdown, write_table
from pdsc.experiments.sweep.spec import SweepSpec
from pdsc.experiments.sweep.store import ResultStore
from pdsc.util.files import write_text
from pdsc.util.folder import OutputFolder
from pdsc.util.extras import require_extra
from pdsc.util.validation import check_number

__all__ = ["SweepOutcome", "run_sweep", "changed_inputs"]



@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    spec : SweepSpec
    out : Path
    frame : pandas.DataFrame, the table (also written to ``out``)
    n_runs : int, runs in the spec
    n_skipped : int, already in the store (resume)
    n_executed : int, stored by this call
    n_failed : int, runs of the spec whose stored status is not "ok"
    wall_time : float
    """

    spec: SweepSpec
    out: Path
    frame: object
    n_runs: int
    n_skipped: int
    n_executed: int
    n_failed: int
    wall_time: float

    def to_frame(self):
        return self.frame

    def summary(self) -> str:
        return summary_markdown(self.spec, self.frame)


def run_sweep(spec: SweepSpec, out, *, scheduler=None, workers=None, client=None, serial=False, resume=False,
              progress=None, figures=True, max_in_flight=None, worker_timeout=60.0,
              chunk_size=None) -> SweepOutcome:
    """Run every run of ``spec`` not yet in the store at ``out``, then write the table and summaries.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        The results folder (the store and the outputs).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``); its workers need pdsc installed.
    workers : int, optional
        Worker processes of the local pool (default: the CPU count), used when
        neither ``scheduler`` nor ``client`` is given (:func:`pdsc.experiments.workers.local.run_local`).
    client : dask.distributed.Client, optional
        Run on this client's Dask cluster (not closed here), e.g. one of a
        ``LocalCluster`` for Dask's dashboard.
    serial : bool
        Run in this process, one run after another.
    resume : bool
        Continue a sweep whose store is not empty: skip every stored run with a
        final status; without it a non-empty store is an error (nothing is overwritten).
    progress : callable, optional
        ``progress(done, total, record, elapsed)`` after each stored run.
    max_in_flight : int, optional
        Runs submitted ahead of the results (default 4 chunks per worker thread), so
        a long sweep does not flood the scheduler.
    worker_timeout : float
        Dask: seconds to wait for a first worker, and for it to run a first task; the
        error then says which of the two did not happen (or the workers' own
        error when they cannot import pdsc). Also the seconds to wait, when every
        worker is lost mid-sweep, for one to come back (a nanny restarting its worker,
        ``dask worker`` started again); then the sweep stops with an error naming the
        scheduler and how many runs are stored (the runs stored so far are kept, and
        ``resume=True`` runs the rest).
    chunk_size : int, optional
        Runs per task, stored together when the task returns (default: at most
        :data:`pdsc.experiments.workers.local.MAX_CHUNK`, and small enough for
        :data:`~pdsc.experiments.workers.local.CHUNKS_PER_THREAD` tasks per worker, so that
        the last tasks do not leave workers idle).

    Raises
    ------
    KeyboardInterrupt
        Passed on after outstanding runs are cancelled; what finished is stored.
    pdsc.errors.PdscError
        Bad arguments; on Dask, no worker or workers that cannot run pdsc, or every
        worker lost for ``worker_timeout`` seconds (outstanding runs cancelled, what
        finished stored).
    """
    require_extra("sweep", "pyarrow", *(("dask.distributed",) if scheduler or client is not None else ()), feature="a sweep")
    t0 = time.perf_counter()
    worker_timeout = check_number("worker_timeout", worker_timeout, low=0.0, low_open=True)
    if chunk_size is not None:
        chunk_size = check_number("chunk_size", chunk_size, low=1, integer=True)
    if serial and (scheduler or client or workers):
        raise PdscError("serial=True runs in this process: it does not go with scheduler, client or workers")
    if workers is not None and (scheduler or client):
        raise PdscError("workers sizes the local pool: it does not go with scheduler or client")
    if workers is not None:
        workers = check_number("workers", workers, low=1, integer=True)
    with OutputFolder(out, "pdsc sweep") as folder:
        return _run_sweep(spec, ResultStore(out), folder, t0, resume, serial, scheduler, client, workers, progress,
                          figures, max_in_flight, worker_timeout, chunk_size)


def _run_sweep(spec, store, folder, t0, resume, serial, scheduler, client, workers, progress, figures,
               max_in_flight, worker_timeout, chunk_size):
    """:func:`run_sweep` with the output folder locked (``folder``)."""
    existing = store.keys()
    if existing and not resume:
        raise PdscError(f"{store.root} already holds {len(existing)} stored run(s); pass {keyword('resume', True)} "
                        "to continue that sweep, or choose another output folder")
    done, damaged = store.scan()
    for path, reason in damaged.items():
        warnings.warn(f"{path}: {reason}; the run is run again", stacklevel=3)
    todo = in_cache_order([p for p in spec.runs if p.key not in done])
    for note in changed_inputs(todo, done.values()):
        warnings.warn(note, stacklevel=3)
    n_skipped = len(spec.runs) - len(todo)
    folder.record(store.write_spec(spec))
    n_stored, just_stored = 0, {}

    def stored(records):
        nonlocal n_stored
        store.write_many(records)
        just_stored.update((record["key"], record) for record in records)
        for record in records:
            n_stored += 1
            if progress:
                progress(n_skipped + n_stored, len(spec.runs), record, time.perf_counter() - t0)

    try:
        if serial:
            for params in todo:
                stored([execute(params)])
        elif todo and (scheduler or client):
            from pdsc.experiments.workers.cluster import WorkersLost, run_distributed
            try:
                run_distributed(todo, stored, execute_chunk, worker_info, scheduler=scheduler, client=client,
                                max_in_flight=max_in_flight, worker_timeout=worker_timeout, chunk_size=chunk_size)
            except WorkersLost as exc:
                raise PdscError(f"{exc}; {n_skipped + n_stored} of the {len(spec.runs)} run(s) are stored in "
                                f"{store.root}: start workers and run again with "
                                f"{keyword('resume', True)} for the rest") from None
        elif todo:
            from pdsc.experiments.workers.local import run_local
            from pdsc.experiments.workers.pool import START_METHOD
            if START_METHOD == "fork":
                # The workers, forked, inherit what a run here prepares: the first run of
                # each arm, contour and elbow runs in this process.
                first = {}
                for params in todo:
                    first.setdefault((params.urdf, params.contour, params.elbow), params)
                for params in first.values():
                    stored([execute(params)])
                warm = {params.key for params in first.values()}
                todo = [params for params in todo if params.key not in warm]
            run_local(todo, stored, execute, workers=workers or os.cpu_count() or 1, max_in_flight=max_in_flight,
                      chunk_size=chunk_size)
    finally:
        frame = results_frame(spec, store, just_stored)
        folder.record(*write_table(frame, store.root))
        write_text(folder.path("summary.md"), summary_markdown(spec, frame))
    if figures:
        folder.record(*summary_figures(spec, frame, store.root / "figures"))
    n_failed = int(frame.drop_duplicates("key")["status"].ne("ok").sum())
    return SweepOutcome(spec, store.root, frame, len(spec.runs), n_skipped, n_stored, n_failed,
                        time.perf_counter() - t0)


def changed_inputs(todo, stored) -> list:
    """Notes on the runs of ``todo`` that are stored with the same parameters but other input
    files (an edited URDF): one per file, with how many runs it sends to run again."""
    by_params = {json.dumps(r["params"], sort_keys=True, default=str): r.get("inputs") or {} for r in stored}
    changed = {}
    for params in todo:
        before = by_params.get(json.dumps(params.to_dict(), sort_keys=True, default=str))
        if before is None:
            continue
        for role, now in params.inputs.items():
            old = before.get(role) or {}
            if old.get("sha256") != now["sha256"]:
                entry = changed.setdefault((role, now["path"]), [old.get("sha256"), now["sha256"], 0])
                entry[2] += 1
    return [f"{path} ({role}) changed since its runs were stored (sha256 {str(old)[:12]} -> {new[:12]}): "
            f"{n} run(s) run again" for (role, path), (old, new, n) in changed.items()]
