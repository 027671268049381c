"""Sweeps: spec expansion, the run record, the store, resuming, the local pool and Dask execution.

Independent checks: a nominal sweep run gives exactly the metrics of the study runner
(:func:`pdsc.experiments.case.run_case`, a separate code path); the tables of a run on the local
process pool and on a real local Dask cluster (scheduler and two worker processes on
loopback) equal the serial table; after a worker is killed mid-sweep, the driver is
interrupted (Ctrl-C) or killed (SIGKILL), a resumed sweep completes, and the store's
execution log shows every run stored exactly once; a run that kills its worker every
time is stored as lost and the others as they run serially.
"""

import json
import multiprocessing
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pdsc.cli import main
from pdsc.errors import PdscError
from pdsc.experiments.case import run_case
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.sweep.driver import run_sweep
from pdsc.experiments.sweep.execute import execute, in_cache_order
from pdsc.experiments.sweep.results import results_frame
from pdsc.experiments.sweep.spec import RunParams, SweepSpec
from pdsc.experiments.sweep.store import ResultStore
from pdsc.experiments.workers.local import MAX_DEATHS, run_local

CONTROLLERS = ["TDC-PD", "PSC", "PDC-PD", "PDSC"]
SPEC = {"name": "payload", "base": {"contour": "zigzag", "t_end": 0.3},
        "grid": {"controller": CONTROLLERS, "payload_mass": [0.0, 1.0]}}
VOLATILE = ["wall_time", "worker"]


def stable(frame):
    """The table without what depends on where and how fast a run went."""
    return frame.drop(columns=VOLATILE).reset_index(drop=True)


def final_executions(store):
    return [e["key"] for e in store.executions() if e["status"] != "lost"]


@pytest.fixture(scope="module")
def spec():
    return SweepSpec.from_dict(SPEC)


@pytest.fixture(scope="module")
def serial(spec, tmp_path_factory):
    return run_sweep(spec, tmp_path_factory.mktemp("serial"), serial=True, figures=False)


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                       dashboard_address=None)
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


# ------------------------------------------------------------------ spec
def test_grid_expands_to_the_product_and_groups_share_runs():
    spec = SweepSpec.from_dict({"base": {"t_end": 0.2}, "sweeps": [
        {"name": "noise", "grid": {"controller": ["PDSC", "PSC"], "noise_sigma": [0.0, 1e-4, 1e-3]}},
        {"name": "payload", "grid": {"controller": ["PDSC", "PSC"], "payload_mass": [0.0, 2]}}]})
    # The nominal runs (noise 0, payload 0) belong to both groups and run once.
    assert len(spec.runs) == 6 + 4 - 2
    assert len(spec.groups["noise"][1]) == 6 and len(spec.groups["payload"][1]) == 4
    assert set(spec.groups["noise"][1]) & set(spec.groups["payload"][1]) == {
        RunParams(controller=c, t_end=0.2).key for c in ("PDSC", "PSC")}
    assert spec.varied() == ["controller", "noise_sigma", "payload_mass"]
    assert all(r.t_end == 0.2 for r in spec.runs)


def test_key_depends_on_values_not_on_spelling():
    a = RunParams.from_dict({"payload_mass": 1, "controller": "PSC", "B": [1, 2, 3]})
    b = RunParams.from_dict({"B": (1.0, 2.0, 3.0), "controller": "PSC", "payload_mass": 1.0})
    assert a.key == b.key
    assert a.key != RunParams.from_dict({"payload_mass": 1.0 + 1e-12, "controller": "PSC", "B": [1, 2, 3]}).key


def test_yaml_and_python_specs_give_the_same_runs(tmp_path):
    import yaml
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(SPEC))
    (tmp_path / "s.py").write_text(f"SPEC = {SPEC!r}\n")
    runs = [SweepSpec.from_file(tmp_path / name).runs for name in ("s.yaml", "s.py")]
    assert runs[0] == runs[1] == SweepSpec.from_dict(SPEC).runs


@pytest.mark.parametrize("spec, message", [
    ({"grid": {"noise_sgima": [0.0]}}, "x.yaml: grid: unknown sweep parameter 'noise_sgima'"),
    ({"grid": {"noise_sigma": 0.1}}, "x.yaml: grid: levels of 'noise_sigma' must be a non-empty list, got 0.1"),
    # Out of range, named by file, sweep and key (issue 16), before any run.
    ({"grid": {"noise_sigma": [0.0, -1e-4]}}, "x.yaml: grid: parameter noise_sigma must be a finite number >= 0, "
                                              "got -0.0001"),
    ({"sweeps": [{"name": "payload", "grid": {"payload_mass": [0.5, -1]}}]},
     "x.yaml: sweep 'payload': grid: parameter payload_mass must be a finite number >= 0, got -1.0"),
    ({"sweeps": [{"name": "gains", "base": {"gain_scale": 0}}]},
     "x.yaml: sweep 'gains': base: parameter gain_scale must be a finite number > 0, got 0.0"),
    ({"base": {"noise_bandwidth": -50}}, "x.yaml: base: parameter noise_bandwidth must be a finite number > 0"),
    ({"base": {"mass_scale": [1.0, float("nan"), 1.0]}}, "x.yaml: base: parameter mass_scale[1] must be a finite"),
    ({"base": {"rtol": "1e-6"}}, "x.yaml: base: parameter rtol = '1e-6' must be a number"),
    ({"base": {"quantizer_smoothing": 1.0}}, "parameter quantizer_smoothing must be a finite number > 0 and < 1"),
    ({"base": {"urdf": "ur7"}}, "x.yaml: parameter urdf = 'ur7' is neither a URDF file nor an arm's name (double_"),
    ({"grid": {"noise_sigma": [1e-3], "noise_components": [0]}},
     "x.yaml: grid: parameter noise_components must be an integer >= 1, got 0"),
    ({"grid": {"noise_sigma": ["a"]}}, "parameter noise_sigma = 'a' must be a number or a list of numbers"),
    ({"base": {"controller": "PDCS"}}, "parameter controller = 'PDCS' is not one of TDC-PD, PSC, PDC-PD, PDSC"),
    ({"base": {"encoder_bits": 12.5}}, "parameter encoder_bits = 12.5 must be an integer"),
    ({"gird": {}}, "x.yaml: unknown spec key 'gird'"),
    ({"sweeps": [{"name": "a", "levels": {}}]}, "x.yaml: sweep 'a': unknown key 'levels'"),
])
def test_bad_specs_are_named(tmp_path, spec, message):
    import yaml
    path = tmp_path / "x.yaml"
    path.write_text(yaml.safe_dump(spec))
    with pytest.raises(PdscError) as info:
        SweepSpec.from_file(path)
    assert message in str(info.value).replace(str(tmp_path) + os.sep, "")


def test_spec_file_errors(tmp_path):
    with pytest.raises(PdscError, match="sweep spec not found: .*nope.yaml"):
        SweepSpec.from_file(tmp_path / "nope.yaml")
    (tmp_path / "s.json").write_text("{}")
    with pytest.raises(PdscError, match="is a .yaml, .yml or .py file"):
        SweepSpec.from_file(tmp_path / "s.json")
    (tmp_path / "s.py").write_text("X = 1\n")
    with pytest.raises(PdscError, match="must define SPEC"):
        SweepSpec.from_file(tmp_path / "s.py")


# ------------------------------------------------------------------ one run
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_nominal_run_has_the_study_runners_metrics(controller):
    record = execute(RunParams(contour="zigzag", controller=controller, t_end=0.3))
    case = run_case(StudyConfig(t_end=0.3), "zigzag", controller)
    expected = [[q, None if j == "" else j, mean, sd, mx] for _, _, q, j, mean, sd, mx in case.metrics.rows()]
    assert record["status"] == "ok" and record["error"] is None
    assert record["rows"] == expected


def test_failing_runs_are_recorded_and_do_not_stop_the_sweep(tmp_path):
    # A B of 2 entries passes the spec's checks (which know no arm) and fails on the 3-joint arm.
    spec = SweepSpec.from_dict({"base": {"controller": "PDSC", "t_end": 0.2}, "sweeps": [
        {"name": "sync", "grid": {"B": [[1.0, 2.0], 1.0]}},
        {"name": "noise", "grid": {"noise_sigma": [0.3]}}]})
    out = run_sweep(spec, tmp_path, serial=True, figures=False)
    runs = out.frame.drop_duplicates("key").set_index("key")
    key = {name: RunParams(controller="PDSC", t_end=0.2, **kw).key for name, kw in
           (("raises", dict(B=(1.0, 2.0))), ("ok", dict(B=1.0)), ("diverges", dict(noise_sigma=0.3)))}
    assert [runs.loc[key[n], "status"] for n in ("raises", "ok", "diverges")] == ["error", "ok", "diverged"]
    assert "ValueError: operands could not be broadcast" in runs.loc[key["raises"], "error"]
    assert "PDSC on zigzag: joint" in runs.loc[key["diverges"], "error"]
    assert out.n_failed == 2 and out.n_executed == 3
    pd.testing.assert_frame_equal(results_frame(spec, ResultStore(tmp_path)), out.frame)
    failed_row = out.frame[out.frame["status"] == "error"]
    assert len(failed_row) == 1 and failed_row["quantity"].isna().all()
    assert "failed" not in out.summary().split("## noise")[0]  # the error run has no metrics, so no table row
    assert "2 run(s) did not finish ok" in out.summary()


def test_a_run_sharing_a_plant_with_an_earlier_one_has_the_study_runners_metrics():
    # The second run finds the payload plant the first one built in this worker.
    from pdsc.sim.perturbations import ModelError, Perturbation
    execute(RunParams(contour="zigzag", controller="PSC", t_end=0.3, payload_mass=1.5))
    record = execute(RunParams(contour="zigzag", controller="PDSC", t_end=0.3, payload_mass=1.5))
    case = run_case(StudyConfig(t_end=0.3), "zigzag", "PDSC",
                    perturbation=Perturbation(model_error=ModelError(payload_mass=1.5)))
    assert record["status"] == "ok"
    assert record["rows"] == [[q, None if j == "" else j, mean, sd, mx]
                              for _, _, q, j, mean, sd, mx in case.metrics.rows()]
    nominal = execute(RunParams(contour="zigzag", controller="PDSC", t_end=0.3))
    assert nominal["rows"] != record["rows"]


# ------------------------------------------------------------------ store and resume
def test_table_files_and_store(serial, spec):
    frame = serial.frame
    assert len(frame.drop_duplicates("key")) == len(spec.runs) == 8
    # Per run: 1 contour error, 3 tracking and 3 (PSC, TDC-PD) or 2 (position domain) sync errors,
    # plus 2 slave errors for the position-domain controllers.
    counts = frame.groupby("controller")["quantity"].size() // 2
    assert counts.to_dict() == {"TDC-PD": 7, "PSC": 7, "PDC-PD": 8, "PDSC": 8}
    assert (frame["status"] == "ok").all()
    on_disk = pd.read_csv(serial.out / "results.csv")
    np.testing.assert_allclose(on_disk["mean"], frame["mean"], rtol=1e-12)
    if (serial.out / "results.parquet").exists():
        pd.testing.assert_frame_equal(pd.read_parquet(serial.out / "results.parquet"), frame)
    store = ResultStore(serial.out)
    # The table made from the records in hand is the one read back from the store.
    pd.testing.assert_frame_equal(results_frame(spec, store), frame)
    assert store.keys() == {r.key for r in spec.runs}
    assert sorted(final_executions(store)) == sorted(r.key for r in spec.runs)
    assert json.loads((serial.out / "sweep.json").read_text())["runs"] == 8


def test_a_full_store_needs_resume_and_resume_runs_only_what_is_missing(tmp_path):
    spec = SweepSpec.from_dict({"base": {"t_end": 0.2}, "grid": {"controller": ["PSC", "TDC-PD"]}})
    small = SweepSpec.from_dict({"base": {"t_end": 0.2}, "grid": {"controller": ["PSC"]}})
    run_sweep(small, tmp_path, serial=True, figures=False)
    with pytest.raises(PdscError, match="already holds 1 stored run"):
        run_sweep(spec, tmp_path, serial=True, figures=False)
    # A run the cluster lost is rerun; a finished one is not.
    store = ResultStore(tmp_path)
    lost = spec.runs[1]
    store.write({"key": lost.key, "params": lost.to_dict(), "status": "lost", "error": "KilledWorker: ...",
                 "rows": [], "wall_time": float("nan"), "t_simulated": 0.0, "solver": {}, "worker": None,
                 "finished": time.time()})
    out = run_sweep(spec, tmp_path, serial=True, resume=True, figures=False)
    assert (out.n_skipped, out.n_executed, out.n_failed) == (1, 1, 0)
    assert final_executions(store) == [spec.runs[0].key, lost.key]


# ------------------------------------------------------------------ the local pool
def _pool_pids():
    # The pool's workers, not the nannies of the Dask cluster below (named by Dask).
    return {p.pid for p in multiprocessing.active_children() if p.name.startswith(("ForkProcess", "SpawnProcess"))}


def test_local_pool_gives_the_serial_table(spec, serial, tmp_path):
    out = run_sweep(spec, tmp_path, workers=2, figures=False, chunk_size=2)
    pd.testing.assert_frame_equal(stable(out.frame), stable(serial.frame))
    # The first run prepared the arm and contour in this process; the others ran in the pool
    # (on both workers, or, when one started late on a busy machine, on one).
    workers = out.frame.drop_duplicates("key")["worker"].value_counts()
    assert len(workers) in (2, 3) and workers[serial.frame["worker"].iloc[0]] == 1
    assert not _pool_pids()  # the pool is gone


def test_runs_sharing_a_plant_go_out_together():
    runs = SweepSpec.from_dict({"grid": {"controller": CONTROLLERS, "payload_mass": [0.0, 1.0, 2.0]}}).runs
    ordered = in_cache_order(list(runs))
    assert sorted(ordered, key=runs.index) == list(runs)
    assert [r.payload_mass for r in ordered] == [0.0] * 4 + [1.0] * 4 + [2.0] * 4
    assert [r.controller for r in ordered[:4]] == CONTROLLERS


def _kill_a_pool_worker_then_interrupt(kill_at, interrupt_at, killed):
    """A progress callback: SIGKILL a worker of the local pool at the ``kill_at``-th report, Ctrl-C at ``interrupt_at``."""
    def progress(done, total, record, elapsed):
        if done == kill_at:
            killed["pid"] = min(_pool_pids())
            os.kill(killed["pid"], signal.SIGKILL)
        if done == interrupt_at:
            raise KeyboardInterrupt
    return progress


@pytest.mark.parametrize("chunk_size, kill_at, interrupt_at", [(1, 2, 5), (3, 2, 4), (2, 2, None)])
def test_local_pool_survives_a_killed_worker_and_an_interrupt_without_loss_or_repeats(
        spec, serial, tmp_path, chunk_size, kill_at, interrupt_at):
    killed = {}
    progress = _kill_a_pool_worker_then_interrupt(kill_at, interrupt_at, killed)
    store = ResultStore(tmp_path)
    if interrupt_at is None:
        # The pool is made again and the killed worker's runs rerun: one call stores every run.
        out = run_sweep(spec, tmp_path, workers=2, progress=progress, figures=False, chunk_size=chunk_size)
        assert out.n_executed == 8
    else:
        with pytest.raises(KeyboardInterrupt):
            run_sweep(spec, tmp_path, workers=2, progress=progress, figures=False, chunk_size=chunk_size)
        assert not _pool_pids()  # the interrupt ended the workers
        first = len(final_executions(store))
        # Interrupted at a report: everything reported before it and the rest of its chunk are stored.
        assert interrupt_at <= first < interrupt_at + chunk_size
        out = run_sweep(spec, tmp_path, workers=2, resume=True, figures=False, chunk_size=chunk_size)
        assert (out.n_skipped, out.n_executed) == (first, 8 - first)
    assert sorted(final_executions(store)) == sorted(r.key for r in spec.runs)  # nothing lost, nothing twice
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)  # the worker was killed (and reaped)
    pd.testing.assert_frame_equal(stable(out.frame), stable(serial.frame))


def _dies_on_psc_with_1_kg(params):
    """A sweep task whose worker process dies on one run (as a crash in compiled code would)."""
    if params.controller == "PSC" and params.payload_mass == 1.0:
        os._exit(3)
    return execute(params)


def test_a_run_that_kills_its_worker_every_time_is_stored_as_lost_and_the_others_run(spec, serial):
    records = []
    run_local(list(spec.runs), records.extend, _dies_on_psc_with_1_kg, workers=2, chunk_size=3)
    assert sorted(r["key"] for r in records) == sorted(r.key for r in spec.runs)  # each once
    by_key = {r["key"]: r for r in records}
    poison = RunParams(contour="zigzag", controller="PSC", t_end=0.3, payload_mass=1.0).key
    assert by_key[poison]["status"] == "lost"
    assert f"died {MAX_DEATHS} times, with the run alone in the pool" in by_key[poison]["error"]
    serial_store = ResultStore(serial.out)
    for record in records:
        if record["key"] != poison:
            assert record["status"] == "ok" and record["rows"] == serial_store.load(record["key"])["rows"]


def _blas_threads(params):
    from threadpoolctl import threadpool_info
    return {"key": params.key, "threads": [p["num_threads"] for p in threadpool_info()]}


def test_local_workers_run_one_blas_thread_each(spec):
    records = []
    run_local(list(spec.runs[:2]), records.extend, _blas_threads, workers=2)
    assert len(records) == 2 and all(r["threads"] and set(r["threads"]) == {1} for r in records)


def test_workers_that_die_before_any_run_are_an_error(spec, monkeypatch):
    import pdsc.experiments.workers.local
    monkeypatch.setattr(pdsc.experiments.workers.local, "_worker_init", lambda state, driver: os._exit(1))
    with pytest.raises(PdscError, match=r"the local worker processes died 3 times before starting a run \((fork|spawn) "
                                        r"start\); run with serial=True to see why"):
        run_local(list(spec.runs), lambda records: None, execute, workers=2)


# ------------------------------------------------------------------ Dask
def test_local_dask_cluster_gives_the_serial_table(client, spec, serial, tmp_path):
    # Through the scheduler's address, as `pdsc sweep --scheduler ADDRESS` connects to any cluster.
    out = run_sweep(spec, tmp_path, scheduler=client.scheduler.address, figures=False)
    pd.testing.assert_frame_equal(stable(out.frame), stable(serial.frame))
    workers = set(out.frame["worker"])
    assert len(workers) == 2 and not workers & set(serial.frame["worker"])


def _kill_a_worker_then_interrupt(client, kill_at, interrupt_at, killed):
    """A progress callback: SIGKILL a worker at the ``kill_at``-th report, Ctrl-C at ``interrupt_at``."""
    def progress(done, total, record, elapsed):
        if done == kill_at:
            pid = next(iter(client.run(os.getpid).values()))
            os.kill(pid, signal.SIGKILL)
            killed["pid"] = pid
        if done == interrupt_at:
            raise KeyboardInterrupt
    return progress


def test_killed_worker_and_interrupted_driver_resume_without_loss_or_repeats(client, spec, serial, tmp_path):
    # Both workers up (the one an earlier test killed restarted by its nanny), so that the
    # kill leaves one: on a busy machine a restart takes seconds.
    client.wait_for_workers(2, timeout=600)
    killed = {}
    progress = _kill_a_worker_then_interrupt(client, 2, 5, killed)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, client=client, progress=progress, figures=False, max_in_flight=8)
    store = ResultStore(tmp_path)
    first = final_executions(store)
    assert len(first) == 5
    out = run_sweep(spec, tmp_path, client=client, resume=True, figures=False)
    assert (out.n_skipped, out.n_executed) == (5, 3)
    runs = final_executions(store)
    assert sorted(runs) == sorted(r.key for r in spec.runs)  # nothing lost, nothing twice
    assert killed["pid"] not in client.run(os.getpid).values()
    pd.testing.assert_frame_equal(stable(out.frame), stable(serial.frame))


def test_chunked_runs_survive_a_killed_worker_and_an_interrupt_without_loss_or_repeats(client, spec, serial,
                                                                                       tmp_path):
    # Three runs per task: a killed worker's chunk is rerun whole elsewhere, and
    # runs are stored when their chunk returns.
    client.wait_for_workers(2, timeout=600)
    killed = {}
    progress = _kill_a_worker_then_interrupt(client, 3, 4, killed)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, client=client, progress=progress, figures=False, chunk_size=3)
    store = ResultStore(tmp_path)
    # Interrupted at the 4th run's report: the first chunk and all of the next one to
    # arrive (3 runs, or the last chunk's 2) are stored, nothing else.
    first = len(final_executions(store))
    assert first in (5, 6)
    out = run_sweep(spec, tmp_path, client=client, resume=True, figures=False, chunk_size=3)
    assert (out.n_skipped, out.n_executed) == (first, 8 - first)
    assert sorted(final_executions(store)) == sorted(r.key for r in spec.runs)
    assert killed["pid"] not in client.run(os.getpid).values()
    pd.testing.assert_frame_equal(stable(out.frame), stable(serial.frame))
    with pytest.raises(PdscError, match="chunk_size must be an integer >= 1"):
        run_sweep(spec, tmp_path, client=client, resume=True, figures=False, chunk_size=0)


def _dask_worker(address):
    """A ``dask worker`` process without a nanny (nothing restarts it) on the scheduler at ``address``."""
    return subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                             "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


@pytest.fixture
def bare_scheduler():
    """A scheduler without workers, a client of it and a list of worker processes (ended afterwards)."""
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None)
    client = distributed.Client(cluster)
    procs = []
    try:
        yield cluster.scheduler_address, client, procs
    finally:
        for proc in procs:
            proc.kill()
            proc.wait(timeout=60)
        client.close()
        cluster.close()


def _kill_every_worker_at(done_at, procs, then=None):
    """A progress callback: at the ``done_at``-th report, SIGKILL every worker of ``procs`` (and wait
    until they are gone), then call ``then()``."""
    def progress(done, total, record, elapsed):
        if done == done_at:
            for proc in procs:
                proc.kill()
                proc.wait(timeout=60)
            if then is not None:
                then()
    return progress


def test_a_cluster_that_loses_every_worker_stops_with_what_is_stored_and_resume_runs_the_rest(
        bare_scheduler, spec, serial, tmp_path):
    address, client, procs = bare_scheduler
    procs += [_dask_worker(address), _dask_worker(address)]
    client.wait_for_workers(2, timeout=600)
    progress = _kill_every_worker_at(1, list(procs))
    t0 = time.monotonic()
    with pytest.raises(PdscError) as info:
        run_sweep(spec, tmp_path, scheduler=address, progress=progress, figures=False, chunk_size=1,
                  worker_timeout=10.0)
    waited = time.monotonic() - t0
    store = ResultStore(tmp_path)
    stored = final_executions(store)
    assert 1 <= len(stored) < 8
    assert str(info.value) == (f"every Dask worker of the scheduler at {address} was lost and none came back within "
                               f"10 s; {len(stored)} of the 8 run(s) are stored in {tmp_path}: start workers and run "
                               "again with resume=True for the rest")
    assert waited >= 10.0  # it waited for a worker to come back before it gave up
    assert not client.processing() or not any(client.processing().values())
    # The table of what is stored is written; the stored runs are kept and resume runs the rest.
    assert len(set(pd.read_csv(tmp_path / "results.csv")["key"])) == len(stored)
    procs.append(_dask_worker(address))
    client.wait_for_workers(1, timeout=600)
    out = run_sweep(spec, tmp_path, scheduler=address, resume=True, figures=False)
    assert (out.n_skipped, out.n_executed) == (len(stored), 8 - len(stored))
    assert sorted(final_executions(store)) == sorted(r.key for r in spec.runs)  # nothing lost, nothing twice
    pd.testing.assert_frame_equal(stable(out.frame), stable(serial.frame))


def test_a_worker_that_comes_back_within_the_wait_finishes_the_sweep(bare_scheduler, spec, serial, tmp_path):
    address, client, procs = bare_scheduler
    procs += [_dask_worker(address), _dask_worker(address)]
    client.wait_for_workers(2, timeout=600)
    # Every worker killed at the first report, a new one started: the sweep waits for it (up
    # to worker_timeout, here long enough for a worker to start on a busy machine).
    progress = _kill_every_worker_at(1, list(procs), then=lambda: procs.append(_dask_worker(address)))
    out = run_sweep(spec, tmp_path, scheduler=address, progress=progress, figures=False, chunk_size=1,
                    worker_timeout=600.0)
    assert out.n_executed == 8
    assert sorted(final_executions(ResultStore(tmp_path))) == sorted(r.key for r in spec.runs)
    pd.testing.assert_frame_equal(stable(out.frame), stable(serial.frame))


def test_cli_sweep_says_which_scheduler_lost_its_workers(bare_scheduler, tmp_path, capsys, monkeypatch):
    import yaml
    import pdsc.experiments.sweep.driver as driver
    address, client, procs = bare_scheduler
    procs.append(_dask_worker(address))
    client.wait_for_workers(1, timeout=600)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(SPEC))
    real = driver.run_sweep

    def run_sweep_killing(*args, **kwargs):
        # The command's sweep, its worker killed at the first stored run and waited for 5 s.
        return real(*args, **{**kwargs, "worker_timeout": 5.0, "chunk_size": 1,
                              "progress": _kill_every_worker_at(1, list(procs))})
    monkeypatch.setattr(driver, "run_sweep", run_sweep_killing)
    status = main(["sweep", str(path), "--out", str(tmp_path / "out"), "--scheduler", address, "--no-figures",
                   "--quiet"])
    err = capsys.readouterr().err
    assert status == 2
    assert re.search(rf"every Dask worker of the scheduler at {re.escape(address)} was lost and none came back "
                     rf"within 5 s; [1-7] of the 8 run\(s\) are stored in {re.escape(str(tmp_path / 'out'))}: start "
                     r"workers and run again with --resume for the rest", err), err
    assert "Traceback" not in err


# ------------------------------------------------------------------ command line
def test_cli_sweep_serial_resume_and_params(tmp_path, capsys):
    import yaml
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"name": "cli", "base": {"t_end": 0.2},
                                    "grid": {"controller": ["PSC", "PDSC"], "payload_mass": [0.0, 0.5]}}))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "4 runs varying controller, payload_mass, serially" in text and "4 run(s) executed" in text
    assert "4/4" in captured.err   # the progress bar
    assert "| payload_mass | PSC | PDSC |" in text
    for name in ("results.csv", "summary.md", "sweep.json", "figures/grid_zigzag_payload_mass.png"):
        assert (out / name).is_file(), name
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 2
    assert "already holds 4 stored run(s); pass --resume" in capsys.readouterr().err
    assert main(["sweep", str(path), "--out", str(out), "--serial", "--resume", "--no-figures", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "0 run(s) executed, 4 already stored" in captured.out and "/4" not in captured.err
    assert main(["sweep", "--params"]) == 0
    assert "noise_sigma" in capsys.readouterr().out
    assert main(["sweep", str(tmp_path / "missing.yaml")]) == 2
    assert "sweep spec not found" in capsys.readouterr().err


def test_cli_sweep_on_local_workers_shows_progress_and_gives_the_serial_table(tmp_path, capsys, spec, serial):
    import yaml
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(SPEC))
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "2", "--no-figures"]) == 0
    captured = capsys.readouterr()
    assert "8 runs varying controller, payload_mass, on 2 local worker process(es)" in captured.out
    assert "8/8" in captured.err and "8 run(s) executed" in captured.out
    pd.testing.assert_frame_equal(stable(results_frame(spec, ResultStore(tmp_path / "out"))), stable(serial.frame))


@pytest.mark.parametrize("where", [["--serial"], ["--workers", "2"]])
def test_killed_driver_resumes_without_redoing_stored_runs(tmp_path, where):
    import psutil
    import yaml
    path = tmp_path / "s.yaml"
    # Enough runs that the sweep is still running, its pool up, when the test kills it: with
    # SPEC's 8 runs of a few ms each, the pool had sometimes finished and begun to shut down
    # between two looks at the run files (one worker left, about one run in twenty).
    path.write_text(yaml.safe_dump({**SPEC, "grid": {**SPEC["grid"], "payload_mass": [0.1 * i for i in range(16)]}}))
    n = len(CONTROLLERS) * 16
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "pdsc", "sweep", str(path), "--out", str(out), *where,
                             "--no-figures"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = out / "runs"
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and len(list(runs.glob("*.json")) if runs.is_dir() else []) < 2:
        time.sleep(0.02)
    workers = psutil.Process(proc.pid).children()
    assert len(workers) == (2 if "--workers" in where else 0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # The local pool's workers die with their driver.
    gone, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive
    before = {p.name: p.read_bytes() for p in runs.glob("*.json")}
    assert 2 <= len(before) < n
    store = ResultStore(out)
    logged = len(store.executions())
    spec = SweepSpec.from_file(path)
    result = run_sweep(spec, out, serial=True, resume=True, figures=False)
    assert result.n_executed == n - len(before)
    assert all((runs / name).read_bytes() == data for name, data in before.items())
    resumed = [e["key"] for e in store.executions()[logged:]]
    assert sorted(resumed) == sorted({r.key for r in spec.runs} - {Path(n).stem for n in before})


# ------------------------------------------------------------------ what the scheduler's failures say
def test_a_scheduler_without_workers_says_so(spec, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None)
    try:
        with pytest.raises(PdscError, match=rf"no Dask worker connected to the scheduler at "
                                            rf"{re.escape(cluster.scheduler_address)} within 1 s \(start some with "
                                            rf"`dask worker"):
            run_sweep(spec, tmp_path, scheduler=cluster.scheduler_address, worker_timeout=1.0, figures=False)
    finally:
        cluster.close()


def test_workers_that_cannot_import_pdsc_report_their_error(spec, tmp_path):
    """A worker whose pdsc is broken (a shadowing package on its PYTHONPATH) is reported with its own error."""
    distributed = pytest.importorskip("dask.distributed")
    shadow = tmp_path / "shadow" / "pdsc"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('this pdsc is broken')\n")
    # The editable install's import hook (scikit-build-core's redirect finder) would find
    # the checkout before PYTHONPATH: put the plain path search first, as without it.
    (shadow.parent / "sitecustomize.py").write_text(
        "import importlib.machinery, sys\nsys.meta_path.insert(0, importlib.machinery.PathFinder)\n")
    cluster = distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
                               "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                              env={**os.environ, "PYTHONPATH": str(shadow.parent)}, cwd=tmp_path,  # not the checkout
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with pytest.raises(PdscError, match=r"1 of the 1 Dask worker\(s\) connected to .* cannot import pdsc; "
                                            r"tcp://127\.0\.0\.1:\d+ says ImportError: this pdsc is broken"):
            run_sweep(spec, tmp_path / "out", scheduler=cluster.scheduler_address, worker_timeout=60.0,
                      figures=False)
    finally:
        worker.terminate()
        worker.wait(timeout=30)
        cluster.close()
