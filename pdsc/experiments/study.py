"""The paper's simulation study (Sec. 5): contours x controllers on one arm.

:func:`run_study` runs every (contour, controller) pair of a
:class:`~pdsc.experiments.config.StudyConfig` (each through
:func:`pdsc.experiments.case.run_case`), serially or on local worker processes
that also place the contours and draw the figures;
:func:`pdsc.experiments.outputs.write_outputs` then writes the tables, metadata,
figures and time series (see ``pdsc study --help``).
"""

from __future__ import annotations

import collections
import contextlib
import gc
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass

from pdsc import plotting
from pdsc.errors import PlacementError
from pdsc.experiments.case import prepare, run_with_stability
from pdsc.experiments.config import POSITION_DOMAIN, StudyConfig
from pdsc.experiments.workers.pool import START_METHOD, worker_pool
from pdsc.util.files import atomic_write

__all__ = ["StudyResults", "run_study"]


def _prepare_worker(args):
    return _prepare_or_skip(*args)


def _worker(args):
    return run_with_stability(*args)


def _cost_estimate(prepared, controller_name):
    # Longest first, so that no worker is left alone with a long run at the end: the
    # position-domain runs take about twice the steps per simulated second.
    return prepared.trajectory.duration * (2.0 if controller_name in POSITION_DOMAIN else 1.0)


class StudyResults(list):
    """The runs of a study, a list of :class:`CaseResult`, and the contours it skipped.

    Attributes
    ----------
    skipped : dict
        Contour name -> the :class:`~pdsc.errors.PlacementError` of each contour that
        no placement fits (empty with ``StudyConfig(strict=True)``, which raises instead).
    """

    def __init__(self, runs=(), skipped=None):
        super().__init__(runs)
        self.skipped = dict(skipped or {})

    def skipped_table(self, examples=2, width=118) -> str:
        """The skipped contours, a few lines each: the checks that failed most often, an example, what to try."""
        if not self.skipped:
            return ""
        lines = [f"skipped {len(self.skipped)} contour(s) that no placement fits (the full report of each: "
                 "metadata.json, \"skipped\"):"]
        for name, exc in self.skipped.items():
            lines.append(_clip(f"  {name:<12} {exc.candidates} candidates failed; try "
                               f"{'; '.join(exc.suggestions[:2]) or 'another master joint, task or plane'}", width))
            for f in exc.failures[:examples]:
                lines.append(_clip(f"  {'':<12}   {f['reason']} ({f['count']}), e.g. {f['example']}", width))
        return "\n".join(lines)


def _clip(line, width):
    return line if len(line) <= width else line[:width - 3] + "..."


def _prepare_or_skip(config: StudyConfig, contour, robot):
    """:func:`prepare`, or the :class:`~pdsc.errors.PlacementError` of a contour that no
    placement fits (raised instead with ``config.strict``)."""
    try:
        return prepare(config, contour, robot)
    except PlacementError as exc:
        if config.strict:
            raise
        return exc


def run_study(config: StudyConfig, progress=None, observers_for=None, stability=True, figures_dir=None,
              robot=None, executor=None, runs_dir=None) -> "StudyResults":
    """Run every (contour, controller) pair of ``config`` whose contour can be placed.

    Parameters
    ----------
    robot : Robot, optional
        The arm, already loaded (default: loaded from ``config``).
    progress : callable, optional
        Called as ``progress(done, total, case)`` after each run (in the order the
        runs finish).
    observers_for : callable, optional
        ``observers_for(contour, controller) -> observers`` (e.g. a live viewer);
        runs are then serial, in this process.
    stability : bool
        Analyse each PDSC run with the stability theorem where it ran
        (:func:`case_stability`, stored in ``CaseResult.stability`` for
        :func:`write_outputs`).
    figures_dir : path, optional
        Draw each contour's figures (:func:`pdsc.plotting.contour_figures`) into this folder as
        soon as its runs are done (with workers, in this process's drawing thread while they
        run); then pass ``figures=False`` to :func:`write_outputs`.
    runs_dir : path, optional
        Write each run's log (:func:`save_run`) into this folder as soon as it is done,
        in the worker that ran it (so that the compression of the logs is shared out
        rather than done here after the runs); then pass ``runs=False`` to :func:`write_outputs`.
    executor : concurrent.futures.ProcessPoolExecutor, optional
        With ``config.jobs > 1``, a pool to run on instead of a new one (several
        studies in a row then share its worker processes, see :func:`pdsc.experiments.workers.pool.worker_pool`).

    Returns
    -------
    StudyResults
        The runs (a list of CaseResult, in the order of ``config.contours`` x
        ``config.controllers``), and in ``.skipped`` the contours no placement fits
        (unless ``config.strict``, which raises the first).

    Notes
    -----
    With ``config.jobs > 1`` runs go to worker processes (:func:`pdsc.experiments.workers.pool.worker_pool`); where
    they are spawned (not Linux) they re-import the calling script: call this from
    under ``if __name__ == "__main__":``. Each
    contour is placed and prepared once, in a worker, and its runs sent to the workers
    with its trajectory, reference and gains (the arm without its visual geometry).
    With workers, this process draws every figure in a thread of its own
    (``pdsc-figures``) while the workers run; the figures' PNGs are encoded and written in
    another (:class:`pdsc.plotting.PngWriter`), all of them before this returns. While forked
    workers live, the objects that existed before they forked are frozen out of the
    garbage collector (``gc.freeze``; undone before this returns).
    """
    if figures_dir is None:
        return _run_study(config, progress, observers_for, stability, None, robot, executor, runs_dir, None)
    with plotting.PngWriter(opener=atomic_write) as writer:
        return _run_study(config, progress, observers_for, stability, figures_dir, robot, executor, runs_dir, writer)


def _run_study(config, progress, observers_for, stability, figures_dir, robot, executor, runs_dir, writer):
    pairs = [(c, k) for c in config.contours for k in config.controllers]
    robot = robot or config.load_robot()
    skipped = {}

    def skip(contour, exc):
        skipped[contour if isinstance(contour, str) else contour.name] = exc
        return [i for i, (c, _) in enumerate(pairs) if c != contour]

    if config.jobs > 1 and observers_for is None and len(pairs) > 1:
        return _run_parallel(config, pairs, robot, skip, skipped, progress, stability, figures_dir, executor,
                             runs_dir, writer)
    prepared = {}
    for c in config.contours:
        value = _prepare_or_skip(config, c, robot)
        if isinstance(value, PlacementError):
            pairs = [pairs[i] for i in skip(c, value)]
        else:
            prepared[c] = value
    results = StudyResults(skipped=skipped)
    for c, k in pairs:
        obs = observers_for(c, k) if observers_for else ()
        case = run_with_stability(config, c, k, prepared[c], stability, obs, runs_dir)
        results.append(case)
        if progress:
            progress(len(results), len(pairs), case)
        if figures_dir is not None and k == config.controllers[-1]:
            plotting.contour_figures([r for r in results if r.contour == case.contour and r.metrics is not None],
                                     figures_dir, writer)
    return results


def _run_parallel(config, pairs, robot, skip, skipped, progress, stability, figures_dir, executor, runs_dir,
                  writer):
    """:func:`run_study` on worker processes: see its Notes."""
    live, results = _ParallelStudy(config, pairs, robot, skip, progress, stability, figures_dir, executor,
                                   runs_dir, writer).run()
    # In the contours' order, as serially, not in the order the placements finished.
    names = [c if isinstance(c, str) else c.name for c in config.contours]
    return StudyResults([results[i] for i in live], {n: skipped[n] for n in names if n in skipped})


class _ParallelStudy:
    """The study's placements and runs handed out to worker processes, its figures drawn here.

    Each figure of a contour is drawn, once the contour's runs are done, by a thread of this
    process, while the workers place and run the other contours. Drawing them all in one
    process costs less CPU than sharing them out to workers (matplotlib's figures and the
    cases they draw are built or pickled once), and on a busy 2-core machine no more wall time
    either (see docs/performance-figures.md). This thread only hands out work and takes in
    results, so that no worker waits for it while a figure is drawn.
    """

    def __init__(self, config, pairs, robot, skip, progress, stability, figures_dir, executor, runs_dir, writer):
        self.config, self.pairs, self.robot, self.skip, self.progress = config, pairs, robot, skip, progress
        self.stability, self.figures_dir, self.executor = stability, figures_dir, executor
        self.runs_dir, self.writer = runs_dir, writer
        self.results = [None] * len(pairs)
        self.live = list(range(len(pairs)))
        self.done = 0
        self.queue = collections.deque(("prepared", c) for c in config.contours)  # not yet handed to a pool
        self.ready = collections.deque()  # figures (cases, kind) whose runs are done, not yet drawn
        self.pending = {}  # future -> (kind, key, pool)
        self.prepared = {}
        self.pools = []
        self.drawer = None

    def run(self):
        """Run everything; return the indices of the pairs whose contour was placed, and the results."""
        with contextlib.ExitStack() as stack:
            # What exists now is frozen out of the garbage collector while the workers live, as
            # Python's gc.freeze documents for a fork: a collection in a worker would otherwise
            # write to each inherited object, copying the pages it shares with this process. Not
            # if the caller froze objects: theirs to unfreeze.
            frozen = START_METHOD == "fork" and self.executor is None and gc.get_freeze_count() == 0
            if frozen:
                gc.freeze()
                stack.callback(gc.unfreeze)
            jobs = self.config.jobs
            if self.executor is not None:
                self.pools.append(_Pool(self.executor, jobs))
            else:
                self.pools.append(_Pool(stack.enter_context(worker_pool(jobs)), jobs))
            # The workers are forked first, while this process has no other thread.
            self._dispatch()
            if self.figures_dir is not None:
                self.drawer = stack.enter_context(ThreadPoolExecutor(max_workers=1, thread_name_prefix="pdsc-figures"))
                self.pools.append(_Pool(self.drawer, 1, draws=True, runs=False))
            while self.pending or self.ready or self.queue:
                self._dispatch()
                self._collect()
        return self.live, self.results

    def _task(self, kind, key):
        if kind == "prepared":
            return _prepare_worker, (self.config, key, self.robot)
        contour, controller = self.pairs[key]
        return _worker, (self.config, contour, controller, self.prepared[contour], self.stability, (), self.runs_dir)

    def _dispatch(self):
        # Work is handed out as workers free up, not queued inside the pools, where it could
        # wait behind a long task (a placement search) while another worker is free.
        for pool in self.pools:
            while pool.outstanding < pool.size:
                if pool.draws and self.ready:
                    future = self.drawer.submit(plotting.draw_figure, *self.ready.popleft(), self.figures_dir,
                                                self.writer)
                    entry = ("figure", None)
                elif pool.runs and self.queue:
                    entry = self.queue.popleft()
                    future = pool.executor.submit(*self._task(*entry))
                else:
                    break
                pool.outstanding += 1
                self.pending[future] = (*entry, pool)

    def _collect(self):
        finished, _ = wait(self.pending, return_when=FIRST_COMPLETED)
        for future in finished:
            kind, key, pool = self.pending.pop(future)
            pool.outstanding -= 1
            try:
                value = future.result()
            except BaseException:
                # Fail as the serial study does, without running what is still queued.
                for queued in self.pending:
                    queued.cancel()
                raise
            self._take(kind, key, value)

    def _take(self, kind, key, value):
        if kind == "prepared" and isinstance(value, PlacementError):
            self.live = [i for i in self.skip(key, value) if i in self.live]
        elif kind == "prepared":
            self.prepared[key] = value
            runs = sorted((i for i, (c, _) in enumerate(self.pairs) if c == key),
                          key=lambda i: -_cost_estimate(value, self.pairs[i][1]))
            self.queue.extend(("run", i) for i in runs)
        elif kind == "run":
            self.results[key] = value
            self.done += 1
            if self.progress:
                self.progress(self.done, len(self.live), value)
            cases = [self.results[j] for j, (c, _) in enumerate(self.pairs) if c == self.pairs[key][0]]
            if self.figures_dir is not None and all(cases):
                self.ready.extend(plotting.figure_jobs([c for c in cases if c.metrics is not None]))


@dataclass
class _Pool:
    """Where :func:`_run_parallel` sends work: a pool of worker processes (or this process's
    drawing thread), whether it takes placements and runs, whether it draws figures (the
    thread), and the tasks handed to it and not finished."""

    executor: object
    size: int
    runs: bool = True
    draws: bool = False
    outstanding: int = 0
