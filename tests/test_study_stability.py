"""The stability section of the study's output: stability.json and its figure for PDSC runs."""

import json

import numpy as np
import pytest

from pdsc.control.laws import gain_preset
from pdsc.experiments.case import prepare
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.outputs import write_outputs
from pdsc.experiments.study import run_study


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    cfg = StudyConfig(contours=("zigzag",), controllers=("TDC-PD", "PDSC"), jobs=1, t_end=1.2)
    write_outputs(cfg, run_study(cfg), out)
    return cfg, out, json.loads((out / "stability.json").read_text())


def test_one_entry_per_pdsc_run_only(written):
    _, _, doc = written
    assert [(e["contour"], e["controller"]) for e in doc["runs"]] == [("zigzag", "PDSC")]
    assert doc["positive_definiteness"] == "checked on symmetric parts"


def test_condition_1_margin_matches_the_gains_by_hand(written):
    _, _, doc = written
    g = gain_preset("linear")
    T = np.array([[1.0, -1.0], [-1.0, 1.0]])
    IBT = np.eye(2) + np.diag(g.B[1:]) @ T
    sym = lambda X: 0.5 * (X + X.T)
    expected = min(np.linalg.eigvalsh(sym(np.diag(g.Kp[1:]) @ IBT)).min(),
                   np.linalg.eigvalsh(sym(np.diag(g.Kd[1:]) @ IBT)).min())
    c1 = {c["key"]: c for c in doc["runs"][0]["conditions_along_desired"]["conditions"]}["C1"]
    assert c1["holds"] and c1["worst"] == pytest.approx(expected, rel=1e-9)


def test_condition_3_fails_where_the_master_stops(written):
    # lambda_min(Kps_bar) > qd_m^2 lambda_max(M_ss) > 0 cannot hold at qd_m = 0: the
    # zigzag's master rests at t = 0 and at every vertex.
    _, _, doc = written
    c3 = {c["key"]: c for c in doc["runs"][0]["conditions_along_desired"]["conditions"]}["C3"]
    assert not c3["holds"] and c3["first_failure"] == pytest.approx(0.0)


def test_measured_errors_match_the_logged_run(written):
    cfg, out, doc = written
    run = doc["runs"][0]["along_run"]
    npz = np.load(out / "runs" / "zigzag_PDSC.npz")
    prepared = prepare(cfg, "zigzag")
    robot, ref = prepared.robot, prepared.reference
    q_sd = ref.sample(npz["t"], npz["theta"][:, robot.master])[0]
    e_norm = np.linalg.norm(q_sd - npz["theta"][:, robot.slaves], axis=1)
    keep = np.abs(npz["theta_dot"][:, robot.master]) >= run["qd_m_min"]
    assert run["samples_evaluated"] == keep.sum()
    assert run["max_e_norm"] == pytest.approx(e_norm[keep].max(), rel=1e-9)
    assert run["within_bounds"]["e_s"] == bool(e_norm[keep].max() <= run["bound_e_uniform"])


def test_the_figure_is_written(written):
    _, out, _ = written
    png = out / "figures" / "zigzag_PDSC_stability.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
