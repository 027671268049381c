"""Pareto tunings (pdsc tune --pareto): the front arithmetic on hand-computed fronts, the front a tuning
writes, its points run again through pdsc study --gains tuned:FILE#..., and a resumed Pareto tuning."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from pdsc.cli import main
from pdsc.errors import GainError, PdscError
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.tune.files import TunedGains, parse_point
from pdsc.experiments.tune.front import FRONT_COLUMNS, ParetoFront, compare_fronts, effort_limits
from pdsc.experiments.tune.pareto import dominated_share, dominates, hypervolume, nondominated, reference_point
from pdsc.experiments.tune.search import Objective, tune

# A: three points; B: two, each dominating one of A's (by hand: see the test).
A = np.array([[1.0, 4.0], [2.0, 2.0], [4.0, 1.0]])
B = np.array([[1.5, 1.5], [3.0, 0.5]])


def test_hypervolume_and_dominance_shares_of_a_small_front_are_the_hand_computed_values():
    # Against (5, 5), A's strips sorted by the first objective: (2-1)(5-4) + (4-2)(5-2) + (5-4)(5-1) = 11.
    assert hypervolume(A, (5, 5)) == pytest.approx(11.0, abs=1e-12)
    # B: (3-1.5)(5-1.5) + (5-3)(5-0.5) = 5.25 + 9 = 14.25.
    assert hypervolume(B, (5, 5)) == pytest.approx(14.25, abs=1e-12)
    # Dominated points and points beyond the reference add nothing.
    assert hypervolume(np.vstack([A, [[3, 3], [6, 0.1], [0.5, 5]]]), (5, 5)) == pytest.approx(11.0, abs=1e-12)
    assert hypervolume(np.zeros((0, 2)), (5, 5)) == 0.0
    # (1.5, 1.5) dominates (2, 2) and (3, 0.5) dominates (4, 1); nothing beats (1, 4); no point of A beats B's.
    assert dominated_share(A, B) == pytest.approx(2 / 3)
    assert dominated_share(B, A) == 0.0
    assert dominated_share(A, A) == 0.0
    assert dominates((1, 2), (1, 3)) and not dominates((1, 3), (1, 3)) and not dominates((0, 4), (1, 3))
    assert nondominated(np.vstack([A, B, [[2, 2]]])).tolist() == [True, False, False, True, True, False]
    assert reference_point([A, B]).tolist() == pytest.approx([4.4, 4.4])


def test_hypervolume_agrees_with_optunas_on_random_fronts():
    from optuna._hypervolume import compute_hypervolume
    rng = np.random.default_rng(3)
    for _ in range(5):
        p = rng.uniform(0, 1, (30, 2))
        assert hypervolume(p, (1.1, 1.2)) == pytest.approx(compute_hypervolume(p, np.array([1.1, 1.2])), rel=1e-12)


def _entry(front):
    return {"controller": "PDSC", "kinds": ["linear"], "execution": {"name": "continuous"},
            "best": front[0], "front": front}


def test_a_point_of_the_front_is_named_by_trial_or_by_the_lowest_error_under_a_torque(tmp_path):
    pts = [{"trial": t, "gains": {"Kp": [k] * 3, "Kd": [1.0] * 3, "Ks": [0.0] * 3, "B": [0.0] * 3}, "v_min": 0.1,
            "contour_error_mean_m": e, "torque_rms_Nm": r} for t, k, e, r in
           ((7, 900.0, 1e-4, 80.0), (3, 300.0, 4e-4, 40.0), (12, 100.0, 9e-4, 10.0))]
    path = tmp_path / "g.json"
    TunedGains([_entry(pts)]).save(path)
    assert parse_point(f"{path}#trial=3") == (str(path), ("trial", 3))
    assert TunedGains.load(path).lookup("PDSC", "linear")[0].Kp[0] == 900.0
    assert TunedGains.load(f"{path}#trial=12").lookup("PDSC", "linear")[0].Kp[0] == 100.0
    # Under 50 N m: trials 3 (0.4 mm) and 12 (0.9 mm) qualify; the lower error is trial 3's.
    gains, _, entry = TunedGains.load(f"{path}#max_torque_rms=50").lookup("PDSC", "linear")
    assert gains.Kp[0] == 300.0 and entry["best"]["trial"] == 3
    assert TunedGains.load(f"{path}#max_torque_rms=80").lookup("PDSC", "linear")[2]["best"]["trial"] == 7
    with pytest.raises(GainError, match="no trial 5 on its front; its front's trials: 7, 3, 12"):
        TunedGains.load(f"{path}#trial=5").lookup("PDSC", "linear")
    with pytest.raises(GainError, match=r"RMS torque <= 5 N m \(the lowest is 10 N m\)"):
        TunedGains.load(f"{path}#max_torque_rms=5").lookup("PDSC", "linear")
    for bad in ("#trial=x", "#trial=-1", "#max_torque_rms=0", "#peak=3", "#trial"):
        with pytest.raises(PdscError, match="g.json#"):
            TunedGains.load(f"{path}{bad}")
    plain = {**_entry(pts)}
    del plain["front"]
    TunedGains([plain]).save(path)
    with pytest.raises(GainError, match="has no Pareto front"):
        TunedGains.load(f"{path}#trial=7").lookup("PDSC", "linear")


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_pareto_cli_writes_a_front_whose_points_the_study_runs_again(tmp_path, capsys):
    out = tmp_path / "tune"
    assert main(["tune", "--controller", "PDSC", "--contour", "zigzag", "--pareto", "--trials", "16", "--t-end", "0.3",
                 "--out", str(out), "-q"]) == 0
    folder = out / "continuous" / "PDSC_zigzag"
    rows = _read_csv(folder / "pareto.csv")
    assert len(rows) >= 2
    assert list(rows[0])[:len(FRONT_COLUMNS)] == list(FRONT_COLUMNS)
    assert {"Kp1", "Kd3", "B2", "v_min"} <= set(rows[0])
    assert {r["controller"] for r in rows} == {"PDSC"} and {r["execution"] for r in rows} == {"continuous"}
    assert {r["contour_kind"] for r in rows} == {"linear"}
    points = np.array([[float(r["contour_error_mean_m"]), float(r["torque_rms_Nm"])] for r in rows])
    assert not any(dominates(p, q) for p in points for q in points)
    assert _read_csv(out / "pareto.csv") == rows
    assert (folder / "figures" / "front.png").stat().st_size > 0
    # Every feasible trial of trials.csv is on the front or dominated by a point of it.
    trials = _read_csv(folder / "trials.csv")
    feasible = np.array([[float(t["value"]) * 1e-3, float(t["torque_rms"])] for t in trials if t["feasible"] == "True"])
    on = {int(r["trial"]) for r in rows}
    for t, p in zip([t for t in trials if t["feasible"] == "True"], feasible):
        assert int(t["number"]) in on or any(dominates(q, p) for q in points)
    # The default torque limit is the URDF's effort limit (1000 N m per joint on the paper's arm).
    settings = json.loads((folder / "tune.json").read_text())["settings"]
    assert settings["objective"]["torque_limit"] == [1000.0] * 3 and settings["sampler"] == "nsga2"
    assert all(float(r["torque_peak_Nm"]) <= 1000.0 for r in rows)
    # The lowest-error point, the highest-error one and one named by torque, run again by pdsc study.
    ordered = sorted(rows, key=lambda r: float(r["contour_error_mean_m"]))
    mid = float(ordered[-1]["torque_rms_Nm"]) * 1.0001
    for name, row in ((f"#trial={ordered[0]['trial']}", ordered[0]), (f"#trial={ordered[-1]['trial']}", ordered[-1]),
                      (f"#max_torque_rms={mid}", ordered[-1]), ("", ordered[0])):
        study = tmp_path / f"study{name.replace('#', '_').replace('=', '_')}"
        capsys.readouterr()
        assert main(["study", "--gains", f"tuned:{out / 'gains.json'}{name}", "--contour", "zigzag", "--controller",
                     "PDSC", "--t-end", "0.3", "--jobs", "1", "--no-figures", "-q", "--out", str(study)]) == 0
        summary = _read_csv(study / "summary.csv")
        error = next(float(r["mean"]) for r in summary if r["quantity"] == "contour_error")
        tau = np.load(study / "runs" / "zigzag_PDSC.npz")["tau"]
        meta = json.loads((study / "metadata.json").read_text())
        assert meta["runs"][0]["gain_derivation"]["trial"] == int(row["trial"])
        assert error == pytest.approx(float(row["contour_error_mean_m"]), rel=5e-3)
        assert np.sqrt(np.mean(tau ** 2)) == pytest.approx(float(row["torque_rms_Nm"]), rel=5e-3)


def test_an_interrupted_pareto_tuning_resumes_to_the_trials_of_an_uninterrupted_one(tmp_path):
    kwargs = dict(config=StudyConfig(t_end=0.1), objective=Objective("pareto"), sampler="nsga2", n_trials=6,
                  batch_size=2, seed=4)
    whole = tune("TDC-PD", ("zigzag",), out=tmp_path / "whole", **kwargs)

    def interrupt(done, total, record):
        if done == 3:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        tune("TDC-PD", ("zigzag",), out=tmp_path / "cut", progress=interrupt, **kwargs)
    resumed = tune("TDC-PD", ("zigzag",), out=tmp_path / "cut", resume=True, **kwargs)

    def signature(result):
        return [(t.number, t.params, t.values) for t in sorted(result.study.trials, key=lambda t: t.number)]
    assert signature(resumed) == signature(whole)
    assert [p["trial"] for p in ParetoFront.from_result(resumed).points] == \
        [p["trial"] for p in ParetoFront.from_result(whole).points]


def test_pareto_settings_that_cannot_work_are_clear_errors(tmp_path, capsys):
    with pytest.raises(PdscError, match="cmaes sampler has one objective"):
        tune("TDC-PD", ("zigzag",), objective=Objective("pareto"), sampler="cmaes", n_trials=1)
    assert main(["tune", "--controller", "PDSC", "--seed", "0", "1", "--out", str(tmp_path)]) == 2
    assert "several --seed values (0 1) go with --pareto" in capsys.readouterr().err
    assert main(["tune", "--controller", "PDSC", "--pareto", "--objective", "max", "--out", str(tmp_path)]) == 2
    assert "--objective max does not go with --pareto" in capsys.readouterr().err


def test_effort_limits_are_the_urdfs_and_unlimited_joints_stay_unlimited():
    from pdsc.model.robot import load_robot
    assert effort_limits(load_robot("ur5")) == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    robot = load_robot()
    robot.model.effortLimit[:] = 0.0
    assert effort_limits(robot) is None


def test_compare_fronts_tables_hypervolume_and_dominance_over_seeds():
    class _Result:
        def __init__(self, controller, execution):
            self.controller = controller
            self.settings = {"execution": {"name": execution}}

        def entry(self):
            return {"kinds": ["linear"]}

    def front(controller, points, execution="continuous"):
        return ParetoFront(_Result(controller, execution),
                           [{"contour_error_mean_m": e, "torque_rms_Nm": r} for e, r in points], np.zeros((0, 2)))
    fronts = [(0, front("PSC", A)), (0, front("PDSC", B)), (1, front("PSC", A)), (1, front("PDSC", A)),
              (0, front("PSC", [], "1000Hz")), (0, front("PDSC", [], "1000Hz"))]
    table = compare_fronts(fronts)
    assert "### linear contours, 1000Hz\n\nNo controller has a feasible trial (seeds 0)." in table
    # Reference: max over all points, x 1.1 = (4.4, 4.4); area 19.36. A: (1)(0.4) + (2)(2.4) + (0.4)(3.4) = 6.56.
    hv_a, hv_b = 6.56 / 19.36, ((3 - 1.5) * (4.4 - 1.5) + (4.4 - 3) * (4.4 - 0.5)) / 19.36
    assert f"| PSC | {hv_a:.3f} ± 0.000 | {hv_a:.3f}, {hv_a:.3f} |" in table
    assert f"| PDSC | {np.mean([hv_b, hv_a]):.3f} ± {np.std([hv_b, hv_a], ddof=1):.3f} |" in table
    # PSC's front dominated by PDSC's: 2/3 with seed 0, 0 with seed 1.
    assert f"| PSC | - | {np.mean([2 / 3, 0]):.3f} ± {np.std([2 / 3, 0], ddof=1):.3f} |" in table
    assert "| PDSC | 0.000 ± 0.000 | - |" in table


def test_a_pareto_tuning_on_two_worker_processes_makes_the_trials_of_one():
    kwargs = dict(config=StudyConfig(t_end=0.1), objective=Objective("pareto"), n_trials=4, batch_size=2, seed=1)
    one, two = (tune("PSC", ("zigzag",), workers=w, **kwargs) for w in (1, 2))
    assert [(t.number, t.params, t.values) for t in two.study.trials] == \
        [(t.number, t.params, t.values) for t in one.study.trials]
