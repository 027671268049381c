"""One run of a sweep, where it executes (a worker, or the driver): :func:`execute` and what it keeps.

Each worker keeps what its runs share (the prepared case of
:func:`pdsc.experiments.case.prepared_case` and, per model error, plants) between
runs; :func:`in_cache_order` sends the runs that share them out together.
"""

from __future__ import annotations

import functools
import os
import platform
import socket
import time
import traceback
from dataclasses import replace

from pdsc.experiments.case import cached, prepared_case, run_case
from pdsc.experiments.workers.pool import one_blas_thread

__all__ = ["worker_info", "execute", "in_cache_order", "execute_chunk"]


@functools.lru_cache(maxsize=1)
def worker_info() -> dict:
    """Where and with what a run executes (also a check that a worker can import pdsc)."""
    import importlib.metadata as md
    versions = {}
    for pkg in ("pdsc", "pin", "numpy", "scipy"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {"worker": f"{socket.gethostname()}:{os.getpid()}", "python": platform.python_version(),
            "versions": versions}


# A forked worker is another worker than its parent.
os.register_at_fork(after_in_child=worker_info.cache_clear)


def execute(params) -> dict:
    """Run one sweep run (a :class:`pdsc.experiments.sweep.spec.RunParams`); never raises for a failing run.

    The run goes through :func:`pdsc.experiments.case.run_case`, as a study's do, on
    the prepared case and perturbed plant this worker keeps for the runs that share them.

    Returns
    -------
    dict
        The store record: ``key``, ``params``, ``inputs`` (the files the run read, with
        their SHA-256), ``status`` ("ok", "diverged",
        "stalled" or "error"), ``error``, ``rows`` ([quantity, joint, mean, sd,
        max], joint None for the contour error), ``wall_time``, ``t_simulated``,
        ``solver`` (the solver's counters), ``description`` (the controller's
        readings and gains, the perturbations, the plant's friction) and
        ``worker``. A diverged run keeps the metrics of what it simulated.
    """
    t0 = time.perf_counter()
    status, error, rows, stats, t_sim, description = "ok", None, [], {}, 0.0, None
    try:
        config = params.study_config()
        prepared = prepared_case(config, params.contour)
        prepared = replace(prepared, gains=params.gains(prepared.gains))
        perturbation = params.perturbation()
        model_error = perturbation.model_error
        plant = cached("plant", (params.urdf, repr(params.inputs), params.contour, params.elbow, model_error),
                       lambda: model_error.plant(prepared.robot), keep=256)
        case = run_case(config, params.contour, params.controller, prepared=prepared, perturbation=perturbation,
                        plant=plant, keep_nearest=False)
        sim, error = case.simulation, case.error
        description = {"controller": case.description, "perturbation": perturbation.describe(),
                       "plant_friction": model_error.plant_friction(config.friction).describe()}
        status, stats = sim.status, sim.stats
        t_sim = float(sim.t[-1]) if len(sim.t) else 0.0
        if case.metrics is not None:
            rows = [[q, None if j == "" else int(j), mean, sd, mx] for _, _, q, j, mean, sd, mx in case.metrics.rows()]
    except Exception as exc:  # a failing run is a result of the sweep, not its end
        status = "error"
        error = f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_exc(limit=-3))
    return {"key": params.key, "params": params.to_dict(), "inputs": params.inputs, "status": status, "error": error, "rows": rows,
            "wall_time": time.perf_counter() - t0, "t_simulated": t_sim, "solver": stats,
            "description": description, "worker": worker_info()["worker"], "finished": time.time()}


def _shared_parts(params):
    """What runs share in a worker's caches: the prepared arm and contour, and the plant."""
    return params.urdf, params.contour, params.elbow, params.perturbation().model_error


def in_cache_order(todo) -> list:
    """``todo`` with the runs that share their prepared arm and plant next to each other
    (in the order each such group first appears), so that a worker's chunk builds each
    plant once and its caches keep what the next chunks need."""
    groups = {}
    for params in todo:
        groups.setdefault(_shared_parts(params), []).append(params)
    return [params for group in groups.values() for params in group]


_blas_pinned = False


def execute_chunk(chunk) -> list:
    """Run a chunk of sweep runs one after another (one Dask task): their records, in order.

    Many runs per task amortise the scheduler's cost of a task, which is of the
    order of a 1 s run on the native engine. The worker's BLAS runs one thread: its
    processes share the machine's cores already.
    """
    global _blas_pinned
    if not _blas_pinned:
        one_blas_thread()
        _blas_pinned = True
    return [execute(params) for params in chunk]
