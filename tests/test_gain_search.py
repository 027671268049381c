"""The gain search (pdsc.experiments.tune.search): it improves on its start, it resumes without repeating, it is reproducible,
and the committed tuned gains run the 1 kHz zigzag where the paper's diverge."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pdsc.cli import main
from pdsc.control.laws import CONTROLLERS, Gains, gain_preset
from pdsc.errors import GainError, PdscError
from pdsc.experiments.tune.search import ExecutionModel, Objective, SearchSpace, tune
from pdsc.model.kinematics import ee_positions
from pdsc.sim.engine import SolverOptions
from pdsc.experiments.case import run_case
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.tune.files import TunedGains

ROOT = Path(__file__).resolve().parents[1]
TUNED_FILE = ROOT / "docs" / "tune" / "gains.json"
SHORT = StudyConfig(t_end=0.5)


def _start(divisor=10.0):
    p = gain_preset("linear")
    return Gains(Kp=tuple(np.asarray(p.Kp) / divisor), Kd=tuple(np.asarray(p.Kd) / divisor), Ks=p.Ks, B=p.B)


def _signature(result):
    """(number, params, value) of every trial, in trial order."""
    return [(t.number, t.params, t.value) for t in sorted(result.study.trials, key=lambda t: t.number)]


def test_tuning_lowers_the_objective_below_the_start_and_reports_the_runs_it_made():
    start = _start()
    result = tune("TDC-PD", ("zigzag",), config=SHORT, start=start, space=SearchSpace(1.0, 1.0),
                  sampler="cmaes", n_trials=8, batch_size=2, seed=3)
    assert result.start_trial.number == 0 and result.start_trial.user_attrs["feasible"]
    assert result.start_trial.params == {f"{k}{j + 1}": getattr(start, k)[j] for k in ("Kp", "Kd") for j in range(3)}
    assert result.n_trials == 8
    assert result.best_value < result.start_value
    # The reported value is the mean contour error of an independent re-run with the best gains.
    case = run_case(SHORT, "zigzag", "TDC-PD", prepared=replace(_prepared(), gains=result.best_gains))
    assert case.error is None
    assert case.metrics.contour_error.mean[0] * 1e3 == pytest.approx(result.best_value, rel=1e-9)
    case0 = run_case(SHORT, "zigzag", "TDC-PD", prepared=replace(_prepared(), gains=start))
    assert case0.metrics.contour_error.mean[0] * 1e3 == pytest.approx(result.start_value, rel=1e-9)


def _prepared_for(config, contour="zigzag"):
    from pdsc.experiments.case import prepared_case as cached
    return cached(config, contour)


def _prepared():
    return _prepared_for(SHORT)


def test_an_interrupted_tuning_resumes_without_repeating_a_finished_trial_and_ends_as_an_uninterrupted_one(tmp_path):
    kwargs = dict(config=SHORT, start=_start(), space=SearchSpace(1.0, 1.0), n_trials=6, batch_size=2, seed=5)
    whole = tune("TDC-PD", ("zigzag",), out=tmp_path / "whole", **kwargs)

    evaluated = []

    def interrupt_after_three(done, total, record):
        evaluated.append(record["number"])
        if done == 3:  # trial 2 of the batch [2, 3] has finished, trial 3 is still running
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        tune("TDC-PD", ("zigzag",), out=tmp_path / "cut", progress=interrupt_after_three, **kwargs)
    assert evaluated == [0, 1, 2]
    with pytest.raises(PdscError, match="pass resume=True"):
        tune("TDC-PD", ("zigzag",), out=tmp_path / "cut", **kwargs)
    resumed_numbers = []
    resumed = tune("TDC-PD", ("zigzag",), out=tmp_path / "cut", resume=True,
                   progress=lambda d, n, r: resumed_numbers.append(r["number"]), **kwargs)
    assert sorted(resumed_numbers) == [3, 4, 5]
    assert _signature(resumed) == _signature(whole)
    # Resuming a finished tuning runs nothing.
    again = []
    tune("TDC-PD", ("zigzag",), out=tmp_path / "cut", resume=True, progress=lambda *a: again.append(a), **kwargs)
    assert again == []


def test_resume_with_other_settings_is_refused_naming_the_setting(tmp_path):
    kwargs = dict(config=SHORT, start=_start(), n_trials=1, out=tmp_path)
    tune("TDC-PD", ("zigzag",), **kwargs)
    with pytest.raises(PdscError, match=r"settings differ \(seed: stored 0, now 1\)"):
        tune("TDC-PD", ("zigzag",), resume=True, seed=1, **kwargs)


def test_constraints_make_a_trial_infeasible_with_the_reason():
    from pdsc.experiments.tune.search import PENALTY, TrialTask, evaluate
    start = _start()
    rec = evaluate(TrialTask(0, "TDC-PD", ("zigzag",), SHORT, start, None, ExecutionModel(),
                             Objective(torque_limit=1.0)))
    assert not rec["feasible"] and rec["value"] > PENALTY
    assert any("above its limit 1 N m" in r for r in rec["reasons"])
    # The same gains without the limit are feasible; their largest torque is what the limit was checked on.
    free = evaluate(TrialTask(0, "TDC-PD", ("zigzag",), SHORT, start, None, ExecutionModel(), Objective()))
    assert free["feasible"] and max(free["runs"]["zigzag"]["tau_max"]) > 1.0
    # Gains so low that the arm falls behind: a contour error near zero, but it does not keep pace.
    slow = evaluate(TrialTask(0, "TDC-PD", ("zigzag",), SHORT, _start(1e4), None, ExecutionModel(), Objective()))
    assert not slow["feasible"] and any("lags" in r for r in slow["reasons"])


def test_bad_settings_are_clear_errors():
    with pytest.raises(PdscError, match="unknown objective 'median'"):
        Objective("median")
    with pytest.raises(PdscError, match="unknown stability condition 'C9'"):
        Objective(stability=("C9",))
    with pytest.raises(PdscError, match="unknown controller 'PID'"):
        tune("PID")
    with pytest.raises(PdscError, match="sample rate -1"):
        ExecutionModel(rate=-1)


def test_tuned_gains_file_lookup_and_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"entries": []}))
    with pytest.raises(PdscError, match="not a tuned-gains file"):
        TunedGains.load(bad)
    with pytest.raises(PdscError, match="tuned-gains file not found"):
        TunedGains.load(tmp_path / "none.json")
    g = gain_preset("linear").to_dict()
    tg = TunedGains([{"controller": "PDSC", "kinds": ["linear"], "execution": {"name": "1000Hz"},
                      "best": {"gains": g, "v_min": 0.2, "trial": 7}}], "f.json")
    gains, v_min, _ = tg.lookup("PDSC", "linear", "1000Hz")
    assert gains == gain_preset("linear") and v_min == 0.2
    with pytest.raises(GainError, match="f.json has no tuned gains for PSC on linear contours \\(1000Hz\\); "
                                        "it has: PDSC/linear/1000Hz"):
        tg.lookup("PSC", "linear", "1000Hz")


def test_study_cli_reports_a_missing_tuned_file_or_entry_before_running(tmp_path, capsys):
    assert main(["study", "--gains", f"tuned:{tmp_path / 'x.json'}", "--out", str(tmp_path / "o")]) == 2
    assert "tuned-gains file not found" in capsys.readouterr().err
    f = tmp_path / "g.json"
    TunedGains([{"controller": "PDSC", "kinds": ["linear"], "execution": {"name": "continuous"},
                 "best": {"gains": gain_preset("linear").to_dict(), "v_min": 0.05}}]).save(f)
    assert main(["study", "--gains", f"tuned:{f}", "--rate", "1000", "--contour", "zigzag", "--controller", "PDSC",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "has no tuned gains for PDSC on linear contours (1000Hz); it has: PDSC/linear/continuous" in err
    assert not (tmp_path / "o").exists()


def test_the_papers_gains_diverge_on_the_1khz_zigzag_within_milliseconds():
    zoh = StudyConfig(solver=SolverOptions(zoh_rate=1000.0))
    for controller in CONTROLLERS:
        paper = run_case(zoh, "zigzag", controller)
        assert paper.error is not None and "rad/s at t = 0.00" in paper.error, (controller, paper.error)


@pytest.mark.slow
def test_tuned_gains_complete_the_1khz_zigzag_where_the_papers_diverge():
    """docs/tune/gains.json comes from `pdsc tune --all ... --out docs/tune` (docs/guide-experiments.md); the runs are re-made here,
    with the gains and v_min the file holds, and must finish the whole zigzag with the error the tuning stored."""
    tuned = TunedGains.load(TUNED_FILE)
    zoh = StudyConfig(solver=SolverOptions(zoh_rate=1000.0))
    for controller in CONTROLLERS:
        gains, v_min, entry = tuned.lookup(controller, "linear", "1000Hz")
        assert entry["start"]["runs"]["zigzag"]["status"] == "diverged"  # the paper's gains, trial 0
        case = run_case(replace(zoh, tuned=tuned), "zigzag", controller)
        assert case.error is None, (controller, case.error)
        assert case.gain_info["source"] == "tuned" and case.gain_info["gains"] == gains.to_dict()
        assert case.simulation.t[-1] == pytest.approx(4.0)
        assert case.metrics.contour_error.mean[0] * 1e3 == pytest.approx(
            entry["best"]["runs"]["zigzag"]["contour_error_mean"], rel=5e-3)
        # It kept pace, within the tuning's lag limit (10 mm), at every logged sample.
        prepared, sim = _prepared_for(zoh), case.simulation
        plane = prepared.trajectory.task.placement.to_plane
        lag = np.linalg.norm(plane(ee_positions(prepared.robot, sim.theta))
                             - plane(ee_positions(prepared.robot, sim.theta_d)), axis=1)
        assert lag.max() <= entry["objective"]["max_lag"] == 0.01


@pytest.mark.slow
def test_two_worker_processes_give_the_trials_of_one():
    kwargs = dict(config=StudyConfig(t_end=0.3), n_trials=6, batch_size=3, seed=2)
    one = tune("PDSC", ("zigzag",), workers=1, **kwargs)
    two = tune("PDSC", ("zigzag",), workers=2, **kwargs)
    assert _signature(two) == _signature(one)


def test_tune_all_cli_writes_gains_trials_and_table_that_the_study_reads(tmp_path, capsys):
    import pandas as pd
    out = tmp_path / "tune"
    assert main(["tune", "--all", "--contour", "zigzag", "--executions", "continuous", "--trials", "2",
                 "--batch", "2", "--t-end", "0.2", "--out", str(out), "--no-figures", "-q"]) == 0
    entries = TunedGains.load(out / "gains.json").entries
    assert sorted(e["controller"] for e in entries) == sorted(CONTROLLERS)
    for e in entries:
        folder = out / "continuous" / f"{e['controller']}_zigzag"
        trials = pd.read_csv(folder / "trials.csv")
        assert len(trials) == 2 and trials["start"].iloc[0] and (folder / "optuna.db").is_file()
        assert pd.read_parquet(folder / "trials.parquet")["value"].tolist() == trials["value"].tolist()
        assert e["best"]["value"] == trials.loc[trials["feasible"], "value"].min()
    table = (out / "table.md").read_text()
    assert all(f"| zigzag | {k} |" in table for k in CONTROLLERS)
    capsys.readouterr()
    assert main(["study", "--gains", f"tuned:{out / 'gains.json'}", "--contour", "zigzag", "--controller", "PDSC",
                 "--t-end", "0.2", "--jobs", "1", "--no-figures", "-q", "--out", str(tmp_path / "study")]) == 0
    meta = json.loads((tmp_path / "study" / "metadata.json").read_text())
    pdsc_entry = next(e for e in entries if e["controller"] == "PDSC")
    assert meta["runs"][0]["gain_derivation"]["source"] == "tuned"
    assert meta["runs"][0]["gain_derivation"]["gains"] == pdsc_entry["best"]["gains"]


@pytest.mark.slow
def test_a_dask_cluster_gives_the_trials_of_this_process():
    from dask.distributed import LocalCluster
    kwargs = dict(config=StudyConfig(t_end=0.2), n_trials=4, batch_size=2, seed=1)
    here = tune("TDC-PD", ("zigzag",), **kwargs)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        there = tune("TDC-PD", ("zigzag",), scheduler=cluster.scheduler_address, **kwargs)
    assert _signature(there) == _signature(here)
