"""A study's local worker processes (:func:`pdsc.experiments.study.run_study` with ``jobs > 1``, and
:mod:`pdsc.paper.reproduce`): how they start, what they import before, what each does first."""

from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor

__all__ = ["worker_pool", "START_METHOD", "one_blas_thread_when_spawned", "one_blas_thread", "start_workers"]


def worker_pool(jobs: int, start_method: str | None = None) -> ProcessPoolExecutor:
    """``jobs`` worker processes for :func:`pdsc.experiments.study.run_study` (close it with ``shutdown()`` or ``with``).

    ``start_method``: multiprocessing's; default :data:`START_METHOD`.
    """
    one_blas_thread_when_spawned()
    context = multiprocessing.get_context(start_method or START_METHOD)
    if context.get_start_method() == "fork":
        # What every worker would import on its first runs (SciPy's KD-tree for the distance to
        # a trochoid, and the stability section), imported once, here, instead.
        import scipy.spatial  # noqa: F401

        from pdsc.control import stability  # noqa: F401
    return ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_worker_init)


#: How :func:`worker_pool` starts its workers. Forked on Linux: a forked worker starts
#: with what this process has imported (NumPy, Pinocchio, pdsc), which a spawned one
#: imports again. A forked worker inherits the parent's BLAS thread pool, which would
#: oversubscribe the cores; _worker_init pins it to one thread. Spawned elsewhere (fork
#: is unsafe on macOS).
START_METHOD = "fork" if sys.platform == "linux" else "spawn"



def one_blas_thread_when_spawned():
    """Spawned workers start with one BLAS thread each (unless the user chose otherwise):
    set in this process's environment, which they inherit, before they start."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def one_blas_thread():
    """In a worker: one BLAS thread. Two workers on two cores, each with a BLAS pool of its
    own on matrices of a few joints, only oversubscribe the cores; and a forked worker
    inherits its parent's pool, whatever the environment says."""
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=1)


def start_workers(pool):
    """Start the worker processes of ``pool`` (a ProcessPoolExecutor) now: it starts them at its
    first task, so one is sent (returns its future)."""
    return pool.submit(int)


def _worker_init():
    one_blas_thread()
    # A forked worker may draw figures with what this process built. matplotlib empties its
    # cache of fonts in a forked child: a FreeType face reads its file through a descriptor
    # whose offset parent and child would move under each other (glyphs then fail to load,
    # "invalid outline"). The math text it has laid out (log-axis tick labels) holds such
    # faces too: emptied here as well.
    mathtext = sys.modules.get("matplotlib.mathtext")
    if mathtext is not None:
        mathtext.MathTextParser._parse_cached.cache_clear()
