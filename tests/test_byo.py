"""Bring your own (issue 26), through the public face only (``import pdsc``): a Pinocchio model,
locked joints, a contour, a controller; figures that show; results that save and load; types,
units and names; one spelling of the arm; advice in the caller's language; provenance; a quiet exit.

Each result is checked against something independent: the same run from the registry, the
built-in law the user's reimplements, closed forms, the file's own bytes.
"""

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import pdsc
from pdsc.errors import ContourError, PdscError, PlacementError, RobotModelError

ROOT = Path(__file__).resolve().parent.parent
URDF = ROOT / "pdsc" / "model" / "urdf" / "planar_3r.urdf"


class MyPD(pdsc.Controller):
    """A user's TDC-PD, tau = Kp e + Kd ed, written as a factory of the prepared case, without partials."""

    name = "my TDC-PD"

    def __init__(self, case):
        self.trajectory = case.trajectory
        self.Kp = np.asarray(case.gains.Kp)
        self.Kd = np.asarray(case.gains.Kd)

    def torque(self, t, theta, theta_dot, z):
        qd, vd, _ = self.trajectory.at(t)
        return self.Kp * (qd - theta) + self.Kd * (vd - theta_dot)


def damped_pd(case):
    """A function factory: half the damping of the case's gains."""
    ctrl = MyPD(case)
    ctrl.Kd = ctrl.Kd / 2
    return ctrl


# ---------------------------------------------------------------- 1. models
def test_a_pinocchio_model_runs_as_its_registry_arm():
    model = pin.buildModelFromUrdf(str(URDF))
    mine = pdsc.run(model, "zigzag", "TDC-PD")
    ref = pdsc.run("planar_3r", "zigzag", "TDC-PD")
    assert mine.robot.model is model                      # the model the user gave, not a copy
    assert mine.simulation.stats["engine"] == "native"
    assert abs(mine.metrics.contour_error.mean - ref.metrics.contour_error.mean) < 1e-6
    assert abs(mine.metrics.contour_error.max - ref.metrics.contour_error.max) < 1e-6


def test_a_robot_wrapper_and_a_model_with_geometry_bring_their_geometry():
    from pinocchio.robot_wrapper import RobotWrapper
    wrapper = RobotWrapper.BuildFromURDF(str(URDF), str(URDF.parent))
    arm = pdsc.load_robot(wrapper)
    assert arm.model is wrapper.model and arm.visual_model is wrapper.visual_model
    pair = pdsc.load_robot((wrapper.model, wrapper.visual_model))
    assert pair.visual_model is wrapper.visual_model and pair.nv == 3


def test_locked_joints_reduce_the_model():
    by_path = pdsc.load_robot(URDF, locked_joints=["joint3"])
    assert by_path.nv == 2 and by_path.joint_names == ["joint1", "joint2"]
    by_model = pdsc.load_robot(pin.buildModelFromUrdf(str(URDF)), locked_joints=["joint3"])
    by_name = pdsc.load_robot("planar_3r", locked_joints=["joint3"])
    for other in (by_model, by_name):
        assert other.nv == 2
        for j in range(1, 3):
            np.testing.assert_allclose(other.model.inertias[j].toDynamicParameters(),
                                       by_path.model.inertias[j].toDynamicParameters(), atol=1e-12)
    # The locked link's mass rides on link 2: its inertia grew by link 3's mass.
    full = pin.buildModelFromUrdf(str(URDF))
    assert by_path.model.inertias[2].mass == pytest.approx(full.inertias[2].mass + full.inertias[3].mass)
    r = pdsc.run(URDF, "zigzag", "PDSC", locked_joints=["joint3"], t_end=0.3)
    assert r.robot.nv == 2 and r.ok and list(r.metrics.tracking_error) == ["joint1", "joint2"]
    with pytest.raises(RobotModelError, match="joints to lock not found: wrist"):
        pdsc.load_robot(URDF, locked_joints=["wrist"])


# ---------------------------------------------------------------- 2. contours
def test_a_contour_of_ones_own_runs_and_reads_from_csv(tmp_path):
    poses = [(0.6, 0.1, 1.047), (0.7, 0.3, 1.047), (0.8, 0.1, 1.047)]
    line = pdsc.Contour.polyline(poses, [1.0, 1.5], name="vee")
    r = pdsc.run("planar_3r", line, "PDSC", t_end=0.5)
    assert r.ok and r.contour.name == "vee"
    csv = tmp_path / "vee.csv"
    csv.write_text("x,y,duration\n0.6,0.1,\n0.7,0.3,1.0\n0.8,0.1,1.5\n")
    read = pdsc.read_contour_csv(csv)
    assert read.name == "vee" and read == line           # same segments, poses and durations
    bad = tmp_path / "bad.csv"
    bad.write_text("0.6,0.1\n0.7,oops\n")
    with pytest.raises(ContourError, match=r"bad.csv: line 2: .*not numbers"):
        pdsc.read_contour_csv(bad)


def test_an_arc_is_its_circle_with_analytic_derivatives():
    arc = pdsc.Contour.arc((0.6, 0.2), 0.1, 0.0, np.pi / 2, 2.0, phi=0.5)
    u = np.linspace(0, 1, 7)
    seg = arc.segments[0]
    p = seg.path(u)
    np.testing.assert_allclose(np.hypot(p.p[:, 0] - 0.6, p.p[:, 1] - 0.2), 0.1, atol=1e-15)
    np.testing.assert_allclose(p.p[:, 2], 0.5)
    h = 1e-6
    fd = (seg.path(u + h).p - seg.path(u - h).p) / (2 * h)
    np.testing.assert_allclose(p.dp, fd, atol=1e-8)
    fdd = (seg.path(u + h).dp - seg.path(u - h).dp) / (2 * h)
    np.testing.assert_allclose(p.ddp, fdd, atol=1e-6)


# ---------------------------------------------------------------- 3. controllers
def test_a_users_controller_without_partials_matches_the_built_in_law():
    mine = pdsc.run("planar_3r", "zigzag", MyPD, t_end=1.0)
    ref = pdsc.run("planar_3r", "zigzag", "TDC-PD", t_end=1.0)
    stats = mine.simulation.stats
    assert stats["engine"] == "python" and "finite differences" in stats["controller_jacobian"]
    assert mine.controller == "my TDC-PD"
    assert mine.metrics.contour_error.mean == pytest.approx(ref.metrics.contour_error.mean, rel=5e-3)
    study = pdsc.compare("planar_3r", "zigzag", ["TDC-PD", MyPD, damped_pd], t_end=1.0, progress=False)
    assert [r.controller for r in study] == ["TDC-PD", "my TDC-PD", "damped_pd"]
    a, b = study["zigzag", "TDC-PD"], study["zigzag", "my TDC-PD"]
    assert b.metrics.contour_error.mean == pytest.approx(a.metrics.contour_error.mean, rel=5e-3)
    table = study.table()
    assert set(table.index.get_level_values("controller")) == {"TDC-PD", "my TDC-PD", "damped_pd"}
    assert "my TDC-PD" in repr(study)


def test_the_default_partials_are_the_laws_own():
    # Central differences of the user's torque equal the analytic partials of the same law.
    from pdsc.control.laws import TimeDomainPD
    case = _case()
    mine, ref = MyPD(case), TimeDomainPD(case.gains, case.trajectory)
    th, thd = np.array([0.3, 0.5, -0.2]), np.array([0.1, -0.4, 0.2])
    assert not mine.analytic_partials and ref.analytic_partials
    for got, want in zip(mine.partials(0.3, th, thd, np.zeros(0)), ref.partials(0.3, th, thd, np.zeros(0))):
        assert got.shape == want.shape
        if want.size:
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def _case():
    captured = {}

    def grab(case):
        captured["case"] = case
        return MyPD(case)
    pdsc.run("planar_3r", "zigzag", grab, t_end=0.01)
    return captured["case"]


def test_a_factory_that_returns_no_controller_is_named():
    def bad(case):
        return {}
    with pytest.raises(PdscError, match="factory 'bad' returned dict, not a pdsc.Controller"):
        pdsc.run("planar_3r", "zigzag", bad, t_end=0.1)


# ---------------------------------------------------------------- 4. figures
def test_figures_are_pyplots():
    import matplotlib.pyplot as plt
    plt.close("all")
    r = pdsc.run("planar_3r", "zigzag", "PDSC", t_end=0.3)
    s = pdsc.compare("planar_3r", "zigzag", ["TDC-PD", "PDSC"], t_end=0.3, progress=False)
    figs = [r.plot(), r.plot("tracking_error"), s.plot("contour_error"), s.plot("sync_error")]
    assert all(f.number in plt.get_fignums() for f in figs)   # managed: plt.show() shows them
    # Joints by their URDF names, SI units.
    assert [ax.get_ylabel() for ax in figs[1].axes] == ["joint1 [rad]", "joint2 [rad]", "joint3 [rad]"]
    assert figs[2].axes[0].get_ylabel() == "contour error [m]"
    plt.close("all")


# ---------------------------------------------------------------- 5. round trip
def test_a_study_saves_and_loads_every_field(tmp_path):
    s = pdsc.compare("planar_3r", "zigzag", ["TDC-PD", MyPD, "PDSC"], t_end=0.3, progress=False)
    out = s.save(tmp_path / "study", figures=False)
    loaded = pdsc.Study.load(out)
    assert len(loaded) == len(s)
    for a, b in zip(s.runs, loaded.runs):
        _same_run(a, b)
    one = s.runs[0].save(tmp_path / "one.npz")
    _same_run(s.runs[0], pdsc.Run.load(one))
    assert loaded.robot.joint_names == s.robot.joint_names    # the arm came back from the provenance
    with np.load(out / "runs" / "zigzag_PDSC.npz") as f:
        assert {"ee_plane", "contour_error", "tracking_error", "sync_error", "metrics_t"} <= set(f.files)


def _same_run(a, b):
    assert (a.controller, a.contour, a.error, a.gains, a.gain_info) == (b.controller, b.contour, b.error, b.gains,
                                                                       json.loads(json.dumps(b.gain_info)))
    for k in ("t", "theta", "theta_dot", "tau", "z", "theta_d", "theta_dot_d"):
        np.testing.assert_array_equal(getattr(a.simulation, k), getattr(b.simulation, k))
    assert (a.simulation.status, a.simulation.message) == (b.simulation.status, b.simulation.message)
    assert json.loads(json.dumps(a.simulation.stats, default=str)) == b.simulation.stats
    ma, mb = a.metrics.series, b.metrics.series
    for q in ("contour_error", "tracking_error", "sync_error", "slave_error"):
        sa, sb = getattr(ma, q), getattr(mb, q)
        assert (sa is None) == (sb is None)
        if sa is not None:
            np.testing.assert_array_equal(sa.values, sb.values)
            assert sa.joints == sb.joints
    for k in ("t", "ee_plane", "ee_nearest"):
        np.testing.assert_array_equal(getattr(ma, k), getattr(mb, k))
    assert (ma.sampling, ma.contour, ma.controller) == (mb.sampling, mb.contour, mb.controller)
    assert a.metrics.contour_error == b.metrics.contour_error
    assert a._case.description == b._case.description


def test_saving_over_an_earlier_study_replaces_only_its_own_files(tmp_path):
    out = tmp_path / "study"
    pdsc.compare("planar_3r", "diamond", "TDC-PD", t_end=0.2, progress=False).save(out, figures=False)
    (out / "notes.txt").write_text("mine")
    (out / "runs" / "keep.npz").write_bytes(b"mine too")
    assert (out / "runs" / "diamond_TDC-PD.npz").is_file()
    pdsc.compare("planar_3r", "zigzag", "PDSC", t_end=0.2, progress=False).save(out, figures=False)
    assert not (out / "runs" / "diamond_TDC-PD.npz").exists()
    assert (out / "runs" / "zigzag_PDSC.npz").is_file()
    assert (out / "notes.txt").read_text() == "mine" and (out / "runs" / "keep.npz").read_bytes() == b"mine too"
    assert [r.controller for r in pdsc.Study.load(out)] == ["PDSC"]
    listed = json.loads((out / ".pdsc-manifest.json").read_text())["files"]
    assert "notes.txt" not in listed and "runs/keep.npz" not in listed and "runs/zigzag_PDSC.npz" in listed


# ---------------------------------------------------------------- 6. types, units, names
def test_metrics_are_floats_and_frames_have_one_dtype_per_column(tmp_path):
    r = pdsc.run("planar_3r", "zigzag", "PDSC", t_end=0.3)
    assert type(r.metrics.contour_error.mean) is float
    assert all(type(s.mean) is float for s in r.metrics.tracking_error.values())
    assert list(r.metrics.tracking_error) == ["joint1", "joint2", "joint3"]
    # The float is the samples' own mean.
    assert r.metrics.contour_error.mean == float(np.abs(r.metrics.series.contour_error.values).mean())
    frame = r.to_frame()
    for column in ("contour", "controller", "quantity", "joint"):
        assert {type(v) for v in frame[column]} == {str}
    assert {str(frame[c].dtype) for c in ("mean", "sd", "max")} == {"float64"}
    assert set(frame["joint"]) == {"", "joint1", "joint2", "joint3"}
    pytest.importorskip("pyarrow")
    frame.to_parquet(tmp_path / "r.parquet")
    s = pdsc.compare("planar_3r", "zigzag", ["PDSC"], t_end=0.2, progress=False)
    s.to_frame().to_parquet(tmp_path / "s.parquet")
    assert [r.contour.name for r in s] == ["zigzag"]           # one contour, not six letters
    assert "|e| joint2 mean [mrad]" in s.table().columns
    assert "|joint2| mean" in repr(s)


def test_the_viewer_draws_each_run_in_its_figures_colour():
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_hex

    from pdsc.viz import MeshcatScene
    with MeshcatScene() as scene:
        s = pdsc.compare("planar_3r", "zigzag", ["TDC-PD", MyPD, "PDSC"], t_end=0.2, progress=False, viewer=scene)
        legend = scene.legend()
    fig = s.plot("contour_error")
    lines = {line.get_label(): to_hex(line.get_color()) for line in fig.axes[0].lines}
    plt.close(fig)
    assert legend == lines and len(set(legend.values())) == 3


# ---------------------------------------------------------------- 7, 8. one spelling, the caller's language
def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pdsc", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("spelling", ["--arm", "--urdf"])
def test_the_arm_is_one_option_everywhere(tmp_path, spelling):
    from pdsc.cli import build_parser
    parser = build_parser()
    for command in (["study"], ["view"], ["check"], ["stability"]):
        args = parser.parse_args(command + [spelling, str(URDF), "--lock", "joint3"])
        assert args.arm == str(URDF) and args.locked_joints == ["joint3"]
    assert parser.parse_args(["tune", "--controller", "PDSC", spelling, "ur5"]).arm == "ur5"
    out = _cli("check", spelling, str(URDF), "--lock", "joint3", "--samples", "5")
    assert out.returncode == 0, out.stderr
    assert "planar_3r" in out.stdout


def test_advice_names_python_keywords_from_python_and_options_from_the_command_line(tmp_path):
    from pdsc.motion.placement.search import PlacementSearch
    with pytest.raises(PlacementError) as exc:
        pdsc.run("planar_3r", "circle", "PDSC", placement_search=PlacementSearch(scale=3.0), t_end=0.1)
    text = str(exc.value)
    assert "scale=..." in text and "--" not in text.split("try ")[-1]
    assert "max_scale" not in text                           # a fixed scale: a smaller scale, not max_scale
    out = _cli("study", "--arm", "planar_3r", "--contour", "circle", "--controller", "PDSC", "--scale", "3",
               "--strict", "--jobs", "1", "--out", str(tmp_path / "o"), "--no-figures", "--quiet")
    assert out.returncode == 2
    advice = out.stderr.split("try ")[-1]
    assert "--scale" in advice and "--max-scale" not in advice and "PlacementSearch" not in advice


def test_advice_without_a_given_scale_names_the_largest_scale_in_the_callers_spelling(tmp_path):
    # The search's own scales fail on a contour too large for the arm: the advice is max_scale.
    big = pdsc.Contour.polyline([(0.0, 0.0, 0.0), (4.0, 0.0, 0.0)], [1.0], name="long")
    with pytest.raises(PlacementError) as exc:
        pdsc.run("planar_3r", big, "PDSC", min_scale=0.9, t_end=0.1)
    advice = str(exc.value).split("try ")[-1]
    assert "max_scale=..." in advice and "--" not in advice, advice
    csv = tmp_path / "long.csv"
    csv.write_text("x,y\n0,0\n4,0\n")
    out = _cli("study", "--contour-file", str(csv), "--controllers", "PDSC", "--min-scale", "0.9", "--strict",
               "--jobs", "1", "--out", str(tmp_path / "o"), "--no-figures", "--quiet")
    assert out.returncode == 2, out.stderr
    advice = out.stderr.split("try ")[-1]
    assert "--max-scale S" in advice and "max_scale=" not in advice, advice


def test_other_errors_speak_the_callers_language(tmp_path):
    from pdsc.cli import main
    from pdsc.errors import GainError
    # A run past the contour's end: t_end and hold as keywords, or as options.
    with pytest.raises(PdscError, match=r"t_end = 8 s is past .*ask for hold = 4 s$"):
        pdsc.run("planar_3r", "zigzag", "TDC-PD", t_end=8)
    out = _cli("study", "--contours", "zigzag", "--controllers", "TDC-PD", "--t-end", "8", "--out",
               str(tmp_path / "a"), "--no-figures", "--quiet")
    assert out.returncode == 2 and "--t-end 8 s is past" in out.stderr and "--hold 4 s" in out.stderr
    assert "t_end =" not in out.stderr and "hold =" not in out.stderr
    with pytest.raises(PdscError, match=r"^t_end must be a finite number > 0 and <= 1e\+06"):
        pdsc.run("planar_3r", "zigzag", "TDC-PD", t_end=1e9)
    # A sweep spec's settings are its keys, the keywords: pdsc sweep names them as the spec does.
    spec = tmp_path / "past.yaml"
    spec.write_text("base:\n  contour: zigzag\ngrid:\n  t_end: [1.0, 8]\n")
    out = _cli("sweep", str(spec), "--out", str(tmp_path / "sw"), "--quiet")
    assert out.returncode == 2 and "run with t_end=8: t_end = 8 s is past" in out.stderr, out.stderr
    assert "ask for hold = 4 s" in out.stderr and "--t-end" not in out.stderr and "--hold" not in out.stderr
    # The paper's gains on an arm that is not the paper's: gain_source= or --gain-source.
    with pytest.raises(GainError, match=r"gain_source='rule'\) or give gains \(gains=Gains"):
        pdsc.run("planar_3r", "zigzag", "PDSC", locked_joints=["joint3"], gain_source="paper", t_end=0.1)
    out = _cli("study", "--lock", "joint3", "--gain-source", "paper", "--contours", "zigzag", "--controllers",
               "PDSC", "--t-end", "0.1", "--out", str(tmp_path / "b"), "--no-figures", "--quiet", "--strict")
    assert out.returncode == 2 and "(--gain-source rule) or give gains (--kp ... --kd ...)" in out.stderr, out.stderr
    # The plane given by half: plane_x= without plane_y=, --plane-x without --plane-y.
    with pytest.raises(PdscError, match=r"^give both plane_x and plane_y \(or neither\)$"):
        pdsc.run("planar_3r", "zigzag", "PDSC", plane_x=(1, 0, 0))
    assert main(["study", "--plane-x", "1", "0", "0", "--out", str(tmp_path / "c")]) == 2
    # A stored tuning: resume=True, or --resume.
    from pdsc.experiments.config import StudyConfig
    kwargs = dict(config=StudyConfig(t_end=0.1), n_trials=1, batch_size=1, out=tmp_path / "t")
    pdsc.tune("TDC-PD", ("zigzag",), **kwargs)
    with pytest.raises(PdscError, match=r"pass resume=True to continue it"):
        pdsc.tune("TDC-PD", ("zigzag",), **kwargs)
    argv = ["tune", "--controller", "TDC-PD", "--n-trials", "1", "--batch-size", "1", "--t-end", "0.1",
            "--out", str(tmp_path / "u"), "--no-figures", "-q"]
    assert _cli(*argv).returncode == 0
    out = _cli(*argv)
    assert out.returncode == 2 and "pass --resume to continue it" in out.stderr and "resume=" not in out.stderr


def test_plane_advice_from_the_cli_is_one_line_naming_the_options(tmp_path, capsys):
    from pdsc.cli import main
    assert main(["study", "--plane-x", "1", "0", "0", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err == "pdsc study: error: give both --plane-x and --plane-y (or neither)\n"


# ---------------------------------------------------------------- tune with locked joints, a loaded run's viewer
def test_tune_locks_joints_as_the_study_does(tmp_path):
    import pandas as pd
    from pdsc.cli import main
    from pdsc.experiments.tune.files import TunedGains
    out = tmp_path / "t"
    assert main(["tune", "--controller", "TDC-PD", "--arm", "planar_3r", "--lock", "joint3", "--n-trials", "2",
                 "--batch-size", "2", "--t-end", "0.2", "--out", str(out), "--no-figures", "-q"]) == 0
    (entry,) = TunedGains.load(out / "gains.json").entries
    assert len(entry["best"]["gains"]["Kp"]) == 2                 # nv == 2: joint 3 is locked
    trials = pd.read_csv(next(out.rglob("trials.csv")))
    start = trials[trials["start"]].iloc[0]
    # The starting trial is the study's run on the reduced arm, with the gains the study gives it.
    run = pdsc.run("planar_3r", "zigzag", "TDC-PD", locked_joints=["joint3"], t_end=0.2)
    assert run.robot.nv == 2 and len(run.gains.Kp) == 2
    assert start["value"] == pytest.approx(run.metrics.contour_error.mean * 1e3, rel=1e-9)


def _scene_data(run):
    """What the viewer draws of ``run``: the desired contour, the arm's states and the decoded commands
    of the static scene, without the ids Meshcat makes up for each object."""
    import base64

    import umsgpack

    uuid = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")

    def strip(value):
        if isinstance(value, str) and uuid.fullmatch(value):
            return "<uuid>"
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items()}
        if isinstance(value, list):
            return [strip(v) for v in value]
        if isinstance(value, umsgpack.Ext):
            return (value.type, value.data)
        return value
    with run.scene(magnify=1.0) as scene:
        (key,) = scene.runs
        html = scene.static_html()
        desired = np.array(scene.runs[key].desired)
    commands = [strip(umsgpack.unpackb(base64.b64decode(b)))
                for b in re.findall(r'data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', html)]
    return key, desired, commands


@pytest.mark.usefixtures("no_leftover_processes")
def test_a_loaded_run_shows_the_scene_of_the_run_it_was(tmp_path):
    s = pdsc.compare("planar_3r", "circle", ["TDC-PD", "PDSC"], t_end=0.2, progress=False)
    loaded = pdsc.Study.load(s.save(tmp_path / "s", figures=False))
    for a, b in zip(s.runs, loaded.runs):
        assert b.placement.to_dict() == json.loads(json.dumps(a.placement.to_dict()))
        key_a, desired_a, commands_a = _scene_data(a)
        key_b, desired_b, commands_b = _scene_data(b)
        assert key_a == key_b
        np.testing.assert_array_equal(desired_a, desired_b)
        assert len(commands_a) > 3 and commands_a == commands_b
    cell = loaded.runs[0].show(magnify=1.0)
    assert "<iframe srcdoc=" in cell.data
    # Run.load needs the arm to draw it, and says so.
    alone = pdsc.Run.load(tmp_path / "s" / "runs" / "circle_PDSC.npz")
    with pytest.raises(PdscError, match=r"without its arm cannot be drawn; load it with its arm"):
        alone.show()
    _, desired, _ = _scene_data(pdsc.Run.load(tmp_path / "s" / "runs" / "circle_PDSC.npz", robot=s.robot))
    np.testing.assert_array_equal(desired, desired_a)


# ---------------------------------------------------------------- 9, 10. provenance, a quiet exit
def test_metadata_records_where_the_results_came_from(tmp_path):
    out = pdsc.compare(URDF, "zigzag", "TDC-PD", t_end=0.2, progress=False).save(tmp_path / "s", figures=False)
    prov = json.loads((out / "metadata.json").read_text())["provenance"]
    assert prov["arm"]["urdf"] == str(URDF.resolve())
    assert prov["arm"]["urdf_sha256"] == hashlib.sha256(URDF.read_bytes()).hexdigest()
    assert prov["call"]["api_call"].startswith("pdsc.compare(")
    assert prov["code"]["pdsc_version"] == pdsc.__version__
    if (ROOT / ".git").exists():
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
        assert prov["code"]["git_commit"] == head.strip()


@pytest.mark.parametrize("extra", [["--no-figures", "--jobs", "1"], ["--jobs", "2"]], ids=["serial", "figures+workers"])
def test_a_study_of_a_generated_urdf_exits_quietly(tmp_path, extra):
    from pdsc.model.urdf_gen import PlanarArmParameters, write_planar_arm_urdf
    urdf = write_planar_arm_urdf(PlanarArmParameters.paper(4), tmp_path / "my4r.urdf")
    (tmp_path / "vee.csv").write_text("x,y\n0.6,0.1\n0.7,0.3\n0.8,0.1\n")
    out = _cli("study", "--arm", str(urdf), "--contour", "zigzag", "--contour-file", "vee.csv",
               "--controller", "TDC-PD", "PDSC", "--t-end", "0.3", "--out", str(tmp_path / "o"), *extra,
               "--quiet", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stderr == "", out.stderr
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert [(r["contour"], r["controller"]) for r in meta["runs"]] == [
        ("zigzag", "TDC-PD"), ("zigzag", "PDSC"), ("vee", "TDC-PD"), ("vee", "PDSC")]
    assert meta["provenance"]["arm"]["urdf"] == str(urdf.resolve())
    assert meta["provenance"]["call"]["command_line"][1:3] == ["study", "--arm"]


def test_a_command_ending_with_compiled_objects_in_reference_cycles_exits_quietly(tmp_path):
    # The pdsc command ends frozen (gc.freeze): garbage in reference cycles that only a full
    # collection would free is never freed, and nanobind reported the compiled objects in it as
    # "leaked ... likely caused by a reference counting issue". A cycle that became garbage in the
    # oldest generation before the command runs stands for any the command leaves (a traceback's
    # frames, a figure's callbacks).
    script = tmp_path / "cycle.py"
    script.write_text(f"""
import gc
import sys
import pdsc
from pdsc.model.dynamics import joint_space_dynamics
loop = [joint_space_dynamics(pdsc.load_robot({str(URDF)!r}))]
loop.append(loop)
gc.collect()          # the cycle, still in use, moves to the oldest generation
del loop              # garbage there now: only a full collection would free it
from pdsc.cli import entry_point
sys.argv = ["pdsc", "check", "--n-samples", "3"]
raise SystemExit(entry_point())
""")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
    assert out.returncode == 0 and "all properties hold" in out.stdout, out.stderr
    assert out.stderr == "", out.stderr


def test_a_script_on_ones_own_urdf_exits_quietly(tmp_path):
    heavy = tmp_path / "heavy3r.urdf"
    heavy.write_text(re.sub(r'<mass value="([0-9.]+)"', lambda m: f'<mass value="{1.2 * float(m.group(1))}"',
                            URDF.read_text()))
    script = tmp_path / "mine.py"
    script.write_text(f"""
import pdsc
r = pdsc.run({str(heavy)!r}, "zigzag", "PDSC", t_end=0.2)
s = pdsc.compare({str(heavy)!r}, "zigzag", ["TDC-PD", "PDSC"], t_end=0.2, progress=False)
s.save({str(tmp_path / "s")!r})
assert r.ok and r.robot.model.inertias[1].mass != pdsc.load_robot("planar_3r").model.inertias[1].mass
print(r)
""")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stderr == "", out.stderr


# ---------------------------------------------------------------- the documentation's workflow
def test_the_your_own_page_runs_as_it_stands(monkeypatch, tmp_path):
    text = (ROOT / "docs" / "your-own.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 4
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "your_own"}
    exec(compile("\n".join(blocks), "docs/your-own.md", "exec"), namespace)
    study = namespace["study"]
    assert [r.controller for r in study] == ["PDSC", "my PD"] and study.robot.nv == 2
    assert [r.controller for r in namespace["again"]] == ["PDSC", "my PD"]
