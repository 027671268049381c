"""The study end to end: ``pdsc study`` in a subprocess, and its files' contents recomputed here."""

import csv
import gc
import json
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pdsc.control.laws import gain_preset
from pdsc.model.robot import load_robot
from pdsc.experiments.case import prepare
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.outputs import write_outputs
from pdsc.experiments.study import run_study
from pdsc.plotting import COLORS
from independent import ee_plane_points, polyline_distance

CONTOURS = ("zigzag", "diamond", "circle", "epitrochoid")
CONTROLLERS = ("TDC-PD", "PSC", "PDC-PD", "PDSC")
POSITION_DOMAIN = ("PDC-PD", "PDSC")
T_END = 0.5
V_MIN = 0.06
CORNERS = {"zigzag": [(0.50, 0.10), (0.60, 0.40), (0.70, 0.10), (0.80, 0.40), (0.90, 0.10)],
           "diamond": [(0.70, 0.70), (0.90, 0.50), (0.70, 0.30), (0.50, 0.50), (0.70, 0.70)]}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    proc = subprocess.run([sys.executable, "-m", "pdsc", "study", "--out", str(out), "--t-end", str(T_END),
                           "--jobs", "2", "--v-min", str(V_MIN)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.reader(f))
    return out, proc.stdout, rows, proc.stderr


@pytest.fixture(scope="module")
def prepared():
    config = StudyConfig()
    return {c: prepare(config, c) for c in CONTOURS}


def summary(rows):
    """{(contour, controller, quantity, joint): (mean, sd, max)} from the csv rows."""
    return {tuple(r[:4]): tuple(float(x) for x in r[4:]) for r in rows[1:]}


def stats(values):
    a = np.abs(values)
    return a.mean(axis=0), a.std(axis=0), a.max(axis=0)


def first_passage_times(t, th_m, sigma):
    """Times the master's running progress first reaches equidistant values (one segment)."""
    progress = np.maximum.accumulate(sigma * th_m)
    grid = np.linspace(progress[0], progress[-1], len(t))
    out = np.empty(len(grid))
    for k, g in enumerate(grid):
        i = int(np.argmax(progress >= g - 1e-15))
        if i == 0:
            out[k] = t[0]
        else:
            p0, p1 = progress[i - 1], progress[i]
            out[k] = t[i - 1] + (0.0 if p1 == p0 else (g - p0) / (p1 - p0)) * (t[i] - t[i - 1])
    out[0] = t[0]
    return out


def contour_distance(name, contour, pts):
    if name in CORNERS:
        return polyline_distance(pts, CORNERS[name])
    if name == "circle":
        return np.abs(np.linalg.norm(pts, axis=1) - 0.6)
    return contour.distance(pts)


# ------------------------------------------------------------------ summary.csv
@pytest.mark.slow
def test_summary_layout(study):
    _, _, rows, _ = study
    assert rows[0] == ["contour", "controller", "quantity", "joint", "mean", "sd", "max"]
    s = summary(rows)
    assert len(s) == len(rows) - 1  # no duplicate keys
    for c in CONTOURS:
        for k in CONTROLLERS:
            got = sorted((q, j) for (cc, kk, q, j) in s if (cc, kk) == (c, k))
            pd = k in POSITION_DOMAIN
            expected = [("contour_error", "")] + [("tracking_error", str(j)) for j in (1, 2, 3)]
            expected += [("sync_error", str(j)) for j in ((2, 3) if pd else (1, 2, 3))]
            expected += [("slave_error", str(j)) for j in (2, 3)] if pd else []
            assert got == sorted(expected), (c, k)
    values = np.array(list(s.values()))
    assert np.all(np.isfinite(values)) and np.all(values >= 0)
    assert np.all(values[:, 0] <= values[:, 2])  # mean <= max
    # Metres for the contour error: of order 0.01 .. 1 mm here, not mm or um.
    ce = np.array([v[0] for key, v in s.items() if key[2] == "contour_error"])
    assert ce.max() < 1e-3 and ce.min() > 1e-8


@pytest.mark.slow
def test_summary_recomputed_from_the_npz_time_series(study, prepared):
    out, _, rows, _ = study
    s = summary(rows)
    T3 = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 0.0, 1.0]])
    T2 = np.array([[1.0, -1.0], [-1.0, 1.0]])
    for c in CONTOURS:
        robot, contour, traj, ref = prepared[c]
        for k in CONTROLLERS:
            with np.load(out / "runs" / f"{c}_{k}.npz") as f:
                t, theta, theta_d = f["t"], f["theta"], f["theta_d"]
                assert str(f["status"]) == "ok" and str(f["controller"]) == k and str(f["contour"]) == c
            assert len(t) == int(round(T_END * 1000)) + 1 and t[-1] == pytest.approx(T_END)
            np.testing.assert_allclose(theta_d, traj.sample(t)[0], atol=1e-12)
            if k in POSITION_DOMAIN:
                # All of [0, T_END] lies in the first master segment of every contour.
                sigma = np.sign(theta_d[-1, 0] - theta_d[0, 0])
                ts = first_passage_times(t, theta[:, 0], sigma)
                theta = np.column_stack([np.interp(ts, t, theta[:, j]) for j in range(3)])
                e = traj.sample(ts)[0] - theta
                e_s = ref.sample(ts, theta[:, 0])[0] - theta[:, 1:]
                expected = {"tracking_error": e, "sync_error": e_s @ T2.T, "slave_error": e_s}
                joints = {"tracking_error": (1, 2, 3), "sync_error": (2, 3), "slave_error": (2, 3)}
            else:
                e = theta_d - theta
                expected = {"tracking_error": e, "sync_error": e @ T3.T}
                joints = {"tracking_error": (1, 2, 3), "sync_error": (1, 2, 3)}
            expected["contour_error"] = contour_distance(c, contour, ee_plane_points(robot, theta))[:, None]
            joints["contour_error"] = ("",)
            for q, vals in expected.items():
                mean, sd, mx = stats(vals)
                for i, j in enumerate(joints[q]):
                    got = s[c, k, q, str(j)]
                    np.testing.assert_allclose(got, (mean[i], sd[i], mx[i]), rtol=1e-6, err_msg=f"{c} {k} {q} {j}")


# ------------------------------------------------------------------ metadata.json
@pytest.mark.slow
def test_metadata(study):
    out, _, _, _ = study
    meta = json.loads((out / "metadata.json").read_text())
    v = meta["versions"]
    import importlib.metadata as md
    assert v["pin"] == md.version("pin") and v["numpy"] == np.__version__ and v["python"]
    r = meta["readings"]
    assert r["ik"]["elbow_branch"] == "q2 >= 0"
    assert r["friction"]["sign_smoothing"] == "tanh(qd / 0.001)"
    assert (r["friction"]["f_c"], r["friction"]["f_s"], r["friction"]["f_t"], r["friction"]["b"]) == (3, 5, 100, 1.5)
    assert r["master_rate_floor"]["v_min_rad_s"] == V_MIN
    assert r["psc_coupling"] == "proportional"
    assert (r["solver"]["method"], r["solver"]["rtol"], r["solver"]["atol"]) == ("Radau", 1e-6, 1e-8)
    assert (r["solver"]["engine"], r["solver"]["native_integrator"]) == ("native", "radau5")
    assert r["t_end"] == T_END
    for kind in ("linear", "nonlinear"):
        assert meta["gains"][kind] == gain_preset(kind).to_dict()
    runs = {(x["contour"], x["controller"]): x for x in meta["runs"]}
    assert set(runs) == {(c, k) for c in CONTOURS for k in CONTROLLERS}
    for (c, k), run in runs.items():
        assert run["status"] == "ok" and run["error"] is None
        assert run["wall_time_s"] > 0 and run["solver_stats"]["steps"] > 0
        assert (run["solver_stats"]["engine"], run["solver_stats"]["integrator"]) == ("native", "radau5")
        kind = "linear" if c in ("zigzag", "diamond") else "nonlinear"
        desc = run["controller_description"]
        expected_B = [0.0, 0.0, 0.0] if k == "PDC-PD" else list(gain_preset(kind).B)
        assert desc["gains"]["Kp"] == list(gain_preset(kind).Kp) and desc["gains"]["B"] == expected_B
        if k in POSITION_DOMAIN:
            assert desc["master_rate_floor"]["v_min"] == V_MIN and run["metrics_sampling"] == "master"
        else:
            assert run["metrics_sampling"] == "time"
        if k == "PSC":
            assert desc["coupling"] == "proportional"


def test_gravity_off_is_a_plant_without_gravity():
    import pinocchio as pin
    on, off = prepare(StudyConfig(), "zigzag"), prepare(StudyConfig(gravity=False), "zigzag")
    theta = on.trajectory.sample(np.array([0.0]))[0][0]
    q = pin.integrate(on.robot.model, on.robot.q0, theta)
    zero = np.zeros(on.robot.nv)
    # At rest with no torque: falling under gravity, at rest without it.
    assert np.linalg.norm(pin.aba(on.robot.model, on.robot.model.createData(), q, zero, zero)) > 1.0
    assert np.allclose(pin.aba(off.robot.model, off.robot.model.createData(), q, zero, zero), 0.0, atol=1e-12)
    # The default's model is untouched, and the rest of the case is the same.
    assert np.linalg.norm(load_robot().model.gravity.linear) == pytest.approx(9.81)
    assert off.gains == on.gains and off.placement.to_dict() == on.placement.to_dict()
    assert StudyConfig(gravity=False).readings()["gravity"] == "off (diagnostic)"


# ------------------------------------------------------------------ figures
@pytest.mark.slow
def test_figures_are_non_trivial_pngs(study):
    import matplotlib.image as mpimg
    from matplotlib.colors import to_rgb

    out, _, _, _ = study
    names = sorted(p.name for p in (out / "figures").glob("*.png"))
    per_contour = sorted(f"{c}_{k}.png" for c in CONTOURS for k in ("tracking", "sync", "contour_error", "path"))
    # Beside them, the stability section's figure of each PDSC run (tests/test_study_stability.py).
    assert names == sorted(per_contour + [f"{c}_PDSC_stability.png" for c in CONTOURS])
    for name in per_contour:
        path = out / "figures" / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(path)[..., :3]
        assert img.shape[0] > 200 and img.shape[1] > 200
        inked = (img.sum(axis=2) < 2.9).mean()
        assert 0.01 < inked < 0.9, (name, inked)
        # Every controller's line is drawn.
        for k, color in COLORS.items():
            near = (np.abs(img - np.array(to_rgb(color))).max(axis=2) < 0.08).sum()
            assert near > 20, (name, k, near)


# ------------------------------------------------------------------ printed tables
@pytest.mark.slow
def test_printed_tables_one_per_contour(study):
    _, stdout, rows, stderr = study
    s = summary(rows)
    assert re.search(r"16 runs", stdout)
    assert "16/16" in stderr   # the progress bar
    for c in CONTOURS:
        heads = re.findall(rf"^{c} \(contour error in mm, joint errors in mrad\)$", stdout, re.M)
        assert len(heads) == 1, c
        block = stdout.split(heads[0], 1)[1].split("\n\n", 1)[0]
        lines = [ln for ln in block.splitlines() if ln.split() and ln.split()[0] in CONTROLLERS]
        assert [ln.split()[0] for ln in lines] == list(CONTROLLERS)
        for ln in lines:
            k, mean_mm = ln.split()[0], float(ln.split()[1])
            assert mean_mm == pytest.approx(s[c, k, "contour_error", ""][0] * 1e3, abs=6e-5)


# ------------------------------------------------------------------ the Python API, in parallel
def test_parallel_study_gives_the_same_summary(tmp_path):
    config = StudyConfig(contours=("zigzag", "circle"), controllers=("PSC", "PDSC"), t_end=0.25, jobs=1)
    progress = []
    serial = run_study(config, progress=lambda done, total, case: progress.append((done, total, case.controller)))
    assert progress == [(1, 4, "PSC"), (2, 4, "PDSC"), (3, 4, "PSC"), (4, 4, "PDSC")]
    parallel = run_study(StudyConfig(contours=config.contours, controllers=config.controllers, t_end=0.25, jobs=2))
    a = write_outputs(config, serial, tmp_path / "serial", figures=False)
    b = write_outputs(config, parallel, tmp_path / "parallel", figures=False)
    rows_a = list(csv.reader(open(Path(a) / "summary.csv")))
    rows_b = list(csv.reader(open(Path(b) / "summary.csv")))
    assert [r[:4] for r in rows_a] == [r[:4] for r in rows_b] and len(rows_a) == 1 + 2 * (7 + 8)
    # The same computation; the workers run single-threaded BLAS, this process may not, and the
    # round-off difference (bit-identical with OPENBLAS_NUM_THREADS=1 here too) is amplified by
    # the adaptive step control to ~1e-8: far below the solver's own rtol of 1e-6.
    np.testing.assert_allclose(np.array([r[4:] for r in rows_a[1:]], dtype=float),
                               np.array([r[4:] for r in rows_b[1:]], dtype=float), rtol=1e-6)
    assert sorted(p.name for p in (Path(b) / "runs").iterdir()) == sorted(
        f"{c}_{k}.npz" for c in config.contours for k in config.controllers)
    assert not (Path(b) / "figures").exists()
    # The stability section, analysed in the workers, is the serial one.
    assert all(c.stability is not None for c in parallel if c.controller == "PDSC")
    st_a, st_b = (json.loads((Path(d) / "stability.json").read_text())["runs"] for d in (a, b))
    assert [e["contour"] for e in st_a] == [e["contour"] for e in st_b] == list(config.contours)
    for ea, eb in zip(st_a, st_b):
        assert ea["K"] == pytest.approx(eb["K"], rel=1e-9)
        assert ea["along_run"]["samples_evaluated"] == eb["along_run"]["samples_evaluated"]
        assert [c["worst"] for c in ea["conditions_along_desired"]["conditions"]] == pytest.approx(
            [c["worst"] for c in eb["conditions_along_desired"]["conditions"]], rel=1e-9)


def test_cli_rejects_bad_input(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pdsc", "study", "--out", str(tmp_path), "--contour", "spiral"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "spiral" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "pdsc", "study", "--out", str(tmp_path), "--urdf",
                           str(tmp_path / "missing.urdf")], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "missing.urdf" in proc.stdout + proc.stderr


def test_reading_flags_reach_the_config():
    from pdsc.cli import build_parser
    from pdsc.cli.study import config_from_args
    from pdsc.model.friction import NoFriction
    args = build_parser().parse_args(["study", "--lookup-margin", "1e-3", "--no-merge-segments", "--no-gravity",
                                      "--friction-smoothing", "1e-2", "--stribeck-form", "multiplier",
                                      "--reversal-blend", "0.02"])
    c = config_from_args(args)
    assert (c.lookup_margin, c.merge_segments, c.gravity, c.reversal_blend) == (1e-3, False, False, 0.02)
    assert prepare(c, "diamond").reference.reversal_blend == 0.02
    assert (c.friction.v_smooth, c.friction.stribeck_form) == (1e-2, "multiplier")
    assert isinstance(config_from_args(build_parser().parse_args(["study", "--no-friction"])).friction, NoFriction)
    d = config_from_args(build_parser().parse_args(["study"]))
    assert d == StudyConfig(jobs=2)


def test_the_parallel_studys_figures_are_the_serial_ones(tmp_path):
    """The parallel study draws a contour's figures in its drawing thread while the workers run
    the other contours: it writes the serial study's figures byte for byte."""
    config = StudyConfig(contours=("zigzag", "circle", "diamond"), controllers=("PSC", "PDSC"), t_end=0.3, jobs=1)
    run_study(config, figures_dir=tmp_path / "serial")
    run_study(replace(config, jobs=2), figures_dir=tmp_path / "parallel")
    assert gc.get_freeze_count() == 0, "the parallel study left objects frozen out of the garbage collector"
    names = sorted(p.name for p in (tmp_path / "serial").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "parallel").iterdir()) and len(names) == 3 * 5
    for name in names:
        assert (tmp_path / "parallel" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name


def test_a_failing_figure_stops_the_parallel_study(tmp_path, monkeypatch):
    """A figure that raises in the drawing thread ends the parallel study with
    its error; no thread of the study and no frozen object is left behind."""
    import threading

    from pdsc import plotting

    def broken(cases, kind, figures_dir, writer=None):
        raise RuntimeError(f"the {kind} figure of {cases[0].contour} failed")

    monkeypatch.setattr(plotting, "draw_figure", broken)
    threads = threading.active_count()
    config = StudyConfig(contours=("zigzag", "circle"), controllers=("PSC", "PDSC"), t_end=0.1, jobs=2)
    with pytest.raises(RuntimeError, match="figure of (zigzag|circle) failed"):
        run_study(config, figures_dir=tmp_path)
    assert threading.active_count() == threads
    assert gc.get_freeze_count() == 0
