"""The zero-order-hold caps of pdsc.control.zoh_limits and the sampled search box of pdsc.experiments.tune.search."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import expm

from pdsc.control.laws import Gains, gain_preset
from pdsc.errors import PdscError
from pdsc.experiments.tune.search import ExecutionModel, Objective, SearchSpace, TrialTask, evaluate, tune
from pdsc.experiments.tune.space import gains_from_params, params_from_gains
from pdsc.experiments.config import StudyConfig
from pdsc.control.zoh_limits import ZohLimits, effective_inertias

H = 1e-3


def _spectral_radius(m, Kp, Kd, h=H):
    """m q'' = u with u = -Kp q - Kd q' computed at each sample and held: the exact one-step map from expm."""
    Phi = expm(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / m], [0.0, 0.0, 0.0]]) * h)
    step = Phi[:2, :2] + np.outer(Phi[:2, 2], [-Kp, -Kd])
    return max(abs(np.linalg.eigvals(step)))


@pytest.mark.parametrize("m", [0.037, 0.43, 2.0])
def test_the_caps_are_the_stability_limits_of_a_held_pd_loop(m):
    zoh = ZohLimits(1.0 / H, (m,))
    kd, kp = zoh.kd_limit([0.0])[0], zoh.kp_limit([0.0])[0]
    assert kd == pytest.approx(2 * m / H) and kp == pytest.approx(4 * m / H ** 2)
    small_kp = 1e-3 * kp
    assert _spectral_radius(m, small_kp, 0.98 * kd) < 1 < _spectral_radius(m, small_kp, 1.02 * kd)
    # Kp's bound 2 Kd / h, which reaches 4 m / h**2 at the Kd cap
    for b in (0.3, 1.0, 1.9):
        Kd = b * m / H
        assert _spectral_radius(m, 0.98 * 2 * Kd / H, Kd) < 1 < _spectral_radius(m, 1.02 * 2 * Kd / H, Kd)
    assert _spectral_radius(m, 1.02 * kp, 0.999 * kd) > 1


def test_effective_inertias_match_the_articulated_body_algorithm():
    """1 / (M^-1)_jj from pdsc's mass matrix (CRBA) against Pinocchio's ABA: a joint's acceleration per unit torque."""
    from pdsc.experiments.case import prepared_case as _prepared
    p = _prepared(StudyConfig(), "zigzag")
    model, data = p.robot.model, p.robot.model.createData()
    theta, _, _ = p.trajectory.sample(np.linspace(0.0, p.trajectory.duration, 50))
    zero = np.zeros(model.nv)
    per_sample = []
    for th in theta:
        base = pin.aba(model, data, th, zero, zero).copy()
        per_sample.append([1.0 / (pin.aba(model, data, th, zero, np.eye(model.nv)[j]) - base)[j]
                           for j in range(model.nv)])
    np.testing.assert_allclose(effective_inertias(p.robot, [p.trajectory], 50), np.min(per_sample, axis=0), rtol=1e-9)
    # the paper's arm: joint 3 about 0.037 kg m^2, so 2 m / h = 74 N m s/rad at 1 kHz (1 % of the paper's Kd3)
    assert effective_inertias(p.robot, [p.trajectory])[2] == pytest.approx(0.0372, abs=5e-4)


def test_coupling_and_the_master_rate_floor_scale_the_caps():
    from pdsc.experiments.case import prepared_case as _prepared
    p = _prepared(StudyConfig(), "zigzag")
    m = effective_inertias(p.robot, [p.trajectory])
    B = np.array([0.0, 2.0, 0.5])
    pdsc = ZohLimits.along(1000.0, "PDSC", p.robot, [p.trajectory], v_min=0.05)
    np.testing.assert_allclose(pdsc.kd_limit(B, 0.2), 2 * m / H * np.array([1, 0.2 / 5, 0.2 / 2]))
    np.testing.assert_allclose(pdsc.kd_limit(B), 2 * m / H * np.array([1, 0.05 / 5, 0.05 / 2]))
    np.testing.assert_allclose(pdsc.kp_limit(B), 4 * m / H ** 2 / np.array([1, 5, 2]))
    psc = ZohLimits.along(1000.0, "PSC", p.robot, [p.trajectory], v_min=0.05)
    np.testing.assert_allclose(psc.kd_limit([1.0, 2.0, 0.5], 0.2), 2 * m / H / np.array([3, 5, 2]))
    tdc = ZohLimits.along(1000.0, "TDC-PD", p.robot, [p.trajectory], v_min=0.05)
    np.testing.assert_allclose(tdc.kd_limit(B, 0.2), 2 * m / H)
    with pytest.raises(PdscError, match="unknown sampled box 'box'"):
        SearchSpace(sampled_box="box")
    with pytest.raises(PdscError, match="zoh_decades"):
        SearchSpace(zoh_decades=(3.0, 0.0))


def test_on_the_arm_gains_inside_the_caps_finish_the_1khz_zigzag_and_beyond_them_diverge():
    """The caps are a one-joint bound; on the full arm at 1 kHz they separate completing gains from diverging ones."""
    from pdsc.experiments.case import prepared_case as _prepared
    config = StudyConfig(t_end=1.5)
    p = _prepared(config, "zigzag")
    zoh = ZohLimits.along(1000.0, "TDC-PD", p.robot, [p.trajectory], v_min=0.05)
    kp, kd = zoh.kp_limit([0] * 3), zoh.kd_limit([0] * 3)

    def run(kp_frac, kd_frac):
        gains = Gains(Kp=tuple(kp_frac * kp), Kd=tuple(kd_frac * kd), Ks=(0.0,) * 3, B=(0.0,) * 3)
        return evaluate(TrialTask(0, "TDC-PD", ("zigzag",), config, gains, None, ExecutionModel(1000.0),
                                  Objective()))["runs"]["zigzag"]
    inside = run(0.05, 0.4)
    assert inside["status"] == "ok" and inside["lag_max"] < 10 and inside["contour_error_mean"] < 1
    assert run(0.05, 1.2)["status"] == "diverged"


def test_a_sampled_tuning_searches_fractions_of_the_caps_and_starts_from_the_papers_gains():
    config = StudyConfig(t_end=1.0)
    result = tune("TDC-PD", ("zigzag",), config=config, execution=ExecutionModel(1000.0), n_trials=8, batch_size=4,
                  seed=0)
    start = gain_preset("linear")
    t0 = result.start_trial
    assert t0.number == 0 and not t0.user_attrs["feasible"]  # the paper's gains diverge at 1 kHz
    np.testing.assert_allclose([t0.user_attrs["gains"][k][j] for k in ("Kp", "Kd") for j in range(3)],
                               list(start.Kp) + list(start.Kd), rtol=1e-12)
    assert sorted(t0.params) == [f"{k}{j}_rel" for k in ("Kd", "Kp") for j in (1, 2, 3)]
    assert result.best_trial is not None and result.best_value < 1.0
    zoh = ZohLimits.from_dict(result.settings["zoh_limits"])
    g = result.best_gains
    assert g.to_dict() == result.best_trial.user_attrs["gains"]
    assert np.all(np.asarray(g.Kd) <= zoh.kd_limit(g.B)) and np.all(np.asarray(g.Kp) <= zoh.kp_limit(g.B))
    frame = result.to_frame()
    assert frame.loc[frame.number == result.best_trial.number, "Kd3"].item() == g.Kd[2]
    # The same settings with the box around the start search the gains themselves, as in continuous time.
    dists = SearchSpace(sampled_box="start").distributions("TDC-PD", start, (1, 2))
    assert sorted(dists) == [f"{k}{j}" for k in ("Kd", "Kp") for j in (1, 2, 3)]


def test_params_and_gains_round_trip_through_the_caps():
    zoh = ZohLimits(1000.0, (0.4, 0.16, 0.037), coupled=(1, 2), rate_divided=(1, 2), v_min=0.05)
    start = gain_preset("linear")
    dists = SearchSpace(v_min_range=(0.02, 1.0)).distributions("PDSC", start, (1, 2), zoh)
    params = params_from_gains(start, dists, 0.3, zoh)
    assert params["v_min"] == 0.3 and params["B2"] == start.B[1]
    back = gains_from_params(params, start, zoh)
    for name in ("Kp", "Kd", "B"):
        np.testing.assert_allclose(getattr(back, name), getattr(start, name), rtol=1e-12)
    # a fraction 1 of every cap: the caps for this trial's B and v_min
    ones = {k: (1.0 if k.endswith("_rel") else v) for k, v in params.items()}
    g = gains_from_params(ones, start, zoh)
    np.testing.assert_allclose(g.Kd, 2 * np.array([0.4, 0.16 * 0.3 / (1 + 2 * 6.7), 0.037 * 0.3 / (1 + 2 * 8.5)]) / H)


def test_tune_cli_passes_the_sampled_box_and_its_decades(tmp_path):
    import json

    from pdsc.cli import main
    for box, names in (("start", "Kp1"), ("zoh", "Kp1_rel")):
        out = tmp_path / box
        assert main(["tune", "--controller", "TDC-PD", "--rate", "1000", "--sampled-box", box, "--zoh-decades", "2",
                     "1", "--trials", "1", "--t-end", "0.05", "--out", str(out), "--no-figures", "-q"]) == 1
        folder = out / "1000Hz" / "TDC-PD_zigzag"
        meta = json.loads((folder / "tune.json").read_text())
        assert meta["settings"]["space"]["sampled_box"] == box and meta["settings"]["space"]["zoh_decades"] == [2, 1]
        assert (meta["settings"]["zoh_limits"] is None) == (box == "start")
        assert names in (folder / "trials.csv").read_text().splitlines()[0].split(",")


def test_a_sampled_tuning_resumed_with_a_larger_budget_is_the_uninterrupted_one(tmp_path):
    """The caps are part of the stored settings: a resume rebuilds the same gains from the same fractions."""
    kwargs = dict(config=StudyConfig(t_end=0.3), execution=ExecutionModel(1000.0), batch_size=2, seed=4,
                  space=SearchSpace(v_min_range=(0.02, 1.0)))
    whole = tune("PDSC", ("zigzag",), n_trials=6, **kwargs)
    tune("PDSC", ("zigzag",), n_trials=2, out=tmp_path, **kwargs)
    resumed = tune("PDSC", ("zigzag",), n_trials=6, out=tmp_path, resume=True, **kwargs)

    def signature(r):
        return [(t.number, t.params, t.value, t.user_attrs["gains"])
                for t in sorted(r.study.trials, key=lambda t: t.number)]
    assert signature(resumed) == signature(whole)
    assert resumed.best_gains == whole.best_gains and resumed.settings["zoh_limits"] == whole.settings["zoh_limits"]
