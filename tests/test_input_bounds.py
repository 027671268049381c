"""Bounded inputs (issue 30, rules 6-8): run spans and holds, step budgets in both engines,
Ctrl-C in the compiled loop, spec sizes, arms and contours the method cannot run, and
API arguments of the wrong type, each refused by name before any work starts."""

import json
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import pdsc
from pdsc.cli import main
from pdsc.control.laws import Gains, gain_preset, make_controller
from pdsc.errors import ContourError, GainError, PdscError, PdscTypeError, RobotModelError
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.sweep.spec import MAX_SPEC_BYTES, SweepSpec
from pdsc.experiments.tune.files import TUNED_FORMAT, TunedGains
from pdsc.model.robot import Robot
from pdsc.motion.contours import Contour, LineSegment, paper_contour
from pdsc.motion.trajectory import JointTrajectory
from pdsc.sim.engine import MAX_LOG_BYTES, SolverOptions, simulate
from pdsc.util.validation import MAX_MAGNITUDE, check_document_size, check_number

ENGINES = ("native", "python")


@pytest.fixture(scope="module")
def short(robot):
    """A 0.1 s stretch of the zigzag's first segment, at the zigzag's own speed."""
    seg = paper_contour("zigzag").segments[0]
    a, b = np.asarray(seg.start), np.asarray(seg.end)
    end = a + (b - a) * (0.1 / seg.duration)
    return JointTrajectory(robot, Contour.polyline([a, end], 0.1, name="short"))


def tdc(traj):
    return make_controller("TDC-PD", gain_preset("linear"), traj)


# ---------------------------------------------------------------- rule 6: run span and hold
@pytest.mark.parametrize("engine", ENGINES)
def test_t_end_past_the_contour_is_refused_unless_a_hold_is_asked_for(robot, short, engine):
    opts = SolverOptions(engine=engine)
    with pytest.raises(PdscError, match=r"t_end = 0.15 s is past the contour's end \(0.1 s\).*hold = 0.05 s"):
        simulate(robot, tdc(short), short, options=opts, t_end=0.15)
    held = simulate(robot, tdc(short), short, options=opts, hold=0.05)
    assert held.t[-1] == pytest.approx(0.15, abs=1e-12) and len(held.t) == 151
    # During the hold the desired motion stays at the contour's end (the trajectory's own end).
    end = short.at(short.duration)[0]
    after = held.t > short.duration + 1e-9
    assert after.sum() == 50
    np.testing.assert_allclose(held.theta_d[after], np.broadcast_to(end, (50, robot.nv)), atol=1e-12)
    # t_end within the contour plus its hold is accepted; past it, refused again.
    assert simulate(robot, tdc(short), short, options=opts, hold=0.05, t_end=0.12).t[-1] == pytest.approx(0.12)
    with pytest.raises(PdscError, match=r"past its end plus the hold \(0.15 s\)"):
        simulate(robot, tdc(short), short, options=opts, hold=0.05, t_end=0.2)


def test_the_cli_refuses_t_end_past_the_zigzag_and_runs_it_with_hold(tmp_path, capsys):
    # The example: --t-end 8 on the 4 s zigzag silently added a hold.
    code = main(["study", "--contour", "zigzag", "--controller", "TDC-PD", "--t-end", "8", "--no-figures",
                 "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "a" / "summary.csv").exists()
    assert len(err.strip().splitlines()) == 1 and "--t-end 8 s is past the contour's end (4 s)" in err
    assert "--hold 4 s" in err


@pytest.mark.parametrize("kw, words", [
    ({"t_end": 1e9}, r"t_end must be .*<= 1e\+06"),
    ({"hold": 1e9}, r"hold must be .*<= 1e\+06"),
    ({"hold": 1e5}, r"needs .* GiB \(more than 2 GiB\)"),
    ({"t_end": 1e-4}, r"shorter than one log step"),
    ({"hold": -1.0}, r"hold must be a finite number >= 0"),
])
def test_absurd_spans_are_refused_before_anything_is_allocated(robot, short, kw, words):
    t0 = time.process_time()
    with pytest.raises(PdscError, match=words):
        simulate(robot, tdc(short), short, **kw)
    # Refused at once: no 7 TiB log was asked for (that would raise MemoryError instead).
    assert MAX_LOG_BYTES == 2 * 2**30 and time.process_time() - t0 < 60


def test_the_cli_refuses_t_end_1e9(tmp_path, capsys):
    assert main(["study", "--contour", "zigzag", "--controller", "PDSC", "--t-end", "1e9", "--no-figures",
                 "--out", str(tmp_path / "o")]) == 2
    assert "--t-end must be" in capsys.readouterr().err


def test_a_sweep_run_past_its_contour_is_refused_when_the_spec_is_read():
    with pytest.raises(PdscError, match=r"<dict>: run with t_end=8: t_end = 8 s is past the contour's end \(4 s\)"):
        SweepSpec.from_dict({"base": {"contour": "zigzag"}, "grid": {"t_end": [1.0, 8]}})
    assert len(SweepSpec.from_dict({"base": {"contour": "zigzag"}, "grid": {"t_end": [1.0, 4.0]}}).runs) == 2


# ---------------------------------------------------------------- rule 6: step budgets
@pytest.mark.parametrize("engine", ENGINES)
def test_a_sample_rate_past_the_step_budget_is_refused_before_the_run(robot, short, engine):
    with pytest.raises(PdscError, match=r"zoh_rate = 1e\+09 Hz over 0.1 s is 1e\+08 samples, more than "
                                        r"max_steps = 2000000"):
        simulate(robot, tdc(short), short, options=SolverOptions(engine=engine, zoh_rate=1e9))


def test_the_cli_refuses_rate_1e9(tmp_path, capsys):
    assert main(["study", "--contour", "zigzag", "--controller", "TDC-PD", "--rate", "1e9", "--no-figures",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "max_steps" in err


@pytest.mark.parametrize("engine", ENGINES)
def test_a_sample_rate_below_one_sample_per_run_is_refused_before_the_run(robot, short, engine):
    # The 0.1 s run is also its contour's only segment: the run is named first.
    with pytest.raises(PdscError, match=r"^zoh_rate = 9\.9 Hz holds each torque 0\.10101 s, longer than the run "
                                        r"\(0\.1 s\): the controller would not act on its motion; use at least 10 Hz$"):
        simulate(robot, tdc(short), short, options=SolverOptions(engine=engine, zoh_rate=9.9))


def test_the_lowest_sample_rate_is_one_sample_per_segment_and_per_run():
    # The zigzag's segments last 1 s each: 1 Hz holds each torque for one segment.
    StudyConfig(contours=("zigzag",), solver=SolverOptions(zoh_rate=1.0))
    with pytest.raises(PdscError, match=r"^zoh_rate = 0\.99 Hz holds each torque 1\.0101 s, longer than the "
                                        r"contour's shortest segment \(segment 1\) \(1 s\): .* use at least 1 Hz$"):
        StudyConfig(contours=("circle", "zigzag"), solver=SolverOptions(zoh_rate=0.99))
    # The circle is one 8 s segment; cut at 2 s, the run is the shorter span.
    StudyConfig(contours=("circle",), solver=SolverOptions(zoh_rate=0.5), t_end=2.0)
    with pytest.raises(PdscError, match=r"longer than the run \(2 s\): .* use at least 0\.5 Hz$"):
        StudyConfig(contours=("circle",), solver=SolverOptions(zoh_rate=0.49), t_end=2.0)
    with pytest.raises(PdscError, match=r"^zoh_rate = 0\.1 Hz .* longer than the run \(8 s\)"):
        pdsc.run(contour="circle", controller="TDC-PD", solver={"zoh_rate": 0.1})


@pytest.mark.parametrize("argv", [
    ["study", "--contour", "zigzag", "--controller", "TDC-PD", "--no-figures"],
    ["tune", "--controller", "PDSC", "--contour", "zigzag", "--n-trials", "2", "--no-figures"]])
def test_the_cli_refuses_a_rate_below_one_sample_per_segment_naming_the_option(tmp_path, capsys, argv):
    assert main([*argv, "--rate", "0.5", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == (f"pdsc {argv[0]}: error: --rate = 0.5 Hz holds each torque 2 s, longer than the contour's shortest "
                   "segment (segment 1) (1 s): the controller would not act on its motion; use at least 1 Hz")
    assert not list((tmp_path / "o").rglob("optuna.db"))  # refused before the first trial


@pytest.mark.parametrize("engine", ENGINES)
def test_the_zero_order_hold_loop_stops_at_its_step_budget(robot, short, engine):
    # 100 samples of 1 ms (soft gains, stable at 1 kHz); the whole run takes more solver
    # steps than that, and a budget between the two lets the run start (each sample
    # takes at least one step) but must stop it at exactly max_steps, in both engines.
    soft = Gains(Kp=(400.0,) * 3, Kd=(40.0,) * 3, Ks=(0.0,) * 3, B=(0.0,) * 3)

    def tdc(traj):
        return make_controller("TDC-PD", soft, traj)
    free = simulate(robot, tdc(short), short, options=SolverOptions(engine=engine, zoh_rate=1000.0))
    assert free.status == "ok" and free.stats["engine"] == engine
    budget = 100 + (free.stats["steps"] - 100) // 2
    assert 100 < budget < free.stats["steps"]
    cut = simulate(robot, tdc(short), short, options=SolverOptions(engine=engine, zoh_rate=1000.0, max_steps=budget),
                   raise_on_failure=False)
    assert cut.status == "stalled" and "(max_steps)" in cut.message
    assert cut.stats["steps"] == budget and cut.stats["t_end"] < short.duration
    # What was logged before the stop is the free run's (the same steps were taken).
    n = len(cut.t)
    np.testing.assert_array_equal(cut.theta, free.theta[:n])


def test_ctrl_c_stops_the_compiled_loop_promptly(tmp_path):
    # A zero-order-hold run at 1 MHz over the zigzag (4e6 samples, each at least one
    # solver step) takes minutes; SIGINT sent once the compiled loop runs must end it
    # within seconds with a KeyboardInterrupt (the run polls for signals every few
    # hundred steps).
    code = textwrap.dedent("""
        import sys, time
        from pdsc.control.laws import gain_preset, make_controller
        from pdsc.model.robot import load_robot
        from pdsc.motion.contours import paper_contour
        from pdsc.motion.trajectory import JointTrajectory
        from pdsc.sim.engine import SolverOptions, simulate

        class Ready:
            def on_start(self, *a):
                print("running", flush=True)
            def on_log(self, *a):
                pass
            def on_finish(self, *a):
                pass

        robot = load_robot()
        traj = JointTrajectory(robot, paper_contour("zigzag"))
        try:
            simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj,
                     options=SolverOptions(zoh_rate=1e6, max_steps=10**9), observers=[Ready()])
        except KeyboardInterrupt:
            print("interrupted", flush=True)
            sys.exit(130)
        print("finished", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline() == "running\n"
        time.sleep(2.0)          # well inside the compiled run (its log is handed over only at its end)
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        rest, err = proc.communicate(timeout=60)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130 and rest == "interrupted\n", err
    assert waited < 10.0


def test_ctrl_c_stops_pdsc_study_at_a_high_rate(tmp_path):
    # The case through the command: a zero-order hold at 200 kHz over the zigzag
    # (8e5 samples: within max_steps, minutes of compiled work). SIGINT a few seconds
    # after the study started must end it within seconds: "interrupted", status 130,
    # and no summary written.
    import threading
    proc = subprocess.Popen([sys.executable, "-m", "pdsc", "study", "--contour", "zigzag", "--controller", "TDC-PD",
                             "--rate", "2e5", "--no-figures", "--out", str(tmp_path / "o")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err, started = [], threading.Event()

    def read():
        for chunk in iter(lambda: proc.stderr.read(1), ""):
            err.append(chunk)
            if "0/1" in "".join(err[-40:]):
                started.set()
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(600), "".join(err)      # the study's progress bar: its run has begun
        time.sleep(3.0)
        assert proc.poll() is None, "".join(err)
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        proc.wait(timeout=120)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(10)
    text = "".join(err)
    assert proc.returncode == 130 and "pdsc study: interrupted" in text, text
    assert waited < 10.0
    assert not (tmp_path / "o" / "summary.csv").exists()


# ---------------------------------------------------------------- rule 6: finite values, spec size
def test_numbers_whose_square_overflows_are_refused():
    assert MAX_MAGNITUDE ** 2 < np.finfo(float).max
    check_number("x", -MAX_MAGNITUDE)
    with pytest.raises(PdscError, match=r"x must be .*magnitude at most 1e\+150"):
        check_number("x", 1e200)
    with pytest.raises(PdscError, match="solver option max_velocity"):
        SolverOptions(max_velocity=1e200)
    with pytest.raises(GainError, match="gain Kp"):
        Gains(Kp=(1e200, 1.0, 1.0), Kd=(1, 1, 1), Ks=(0, 0, 0), B=(0, 0, 0))


def _bomb(levels=9, width=9):
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return lines


def test_a_yaml_alias_bomb_in_a_free_form_field_is_refused(tmp_path, capsys):
    # ~1 KB of YAML that stands for 9**9 (387 million) strings, in the free-form description.
    lines = _bomb()
    text = "description:\n" + "\n".join("  " + line for line in lines) + "\nbase:\n  contour: zigzag\n"
    path = tmp_path / "bomb.yaml"
    path.write_text(text)
    assert len(text) < 1200
    with pytest.raises(PdscError, match=r"bomb.yaml: the document expands to more than 100000 values"):
        SweepSpec.from_file(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "expands to more than" in err
    assert not (tmp_path / "out" / "spec.json").exists()


def test_document_size_counts_shared_and_self_referencing_values():
    shared = ["x"] * 10
    assert check_document_size("d", {"a": [shared] * 10}) is not None      # 1 + 2 + 10 + 100 values
    with pytest.raises(PdscError):
        check_document_size("d", {"a": [shared] * 10}, max_items=100)
    loop = []
    loop.append(loop)
    with pytest.raises(PdscError, match="expands"):
        check_document_size("d", loop)


def test_a_sweep_spec_file_past_the_size_limit_is_refused(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text("base:\n  contour: zigzag\n" + "#" * MAX_SPEC_BYTES + "\n")
    with pytest.raises(PdscError, match=r"big.yaml: a sweep spec may be at most 1024 KiB"):
        SweepSpec.from_file(path)


# ---------------------------------------------------------------- rule 7: arms and contours
ONE_JOINT = """<robot name="one">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0.25 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="10"/></joint>
</robot>"""


def test_a_one_joint_arm_is_refused_at_load_with_the_reason(tmp_path, capsys):
    with pytest.raises(RobotModelError, match=r"one joint \('j1'\).*a master and at least one slave"):
        Robot.from_xml(ONE_JOINT)
    path = tmp_path / "one.urdf"
    path.write_text(ONE_JOINT)
    assert main(["study", "--urdf", str(path), "--contour", "zigzag", "--controller", "PDSC", "--no-figures",
                 "--out", str(tmp_path / "o")]) == 2
    assert "at least two" in capsys.readouterr().err


def test_a_repeated_point_is_refused_naming_the_segment():
    poses = [[0.5, 0.0, 0.0], [0.6, 0.1, 0.0], [0.6, 0.1, 0.0], [0.7, 0.0, 0.0]]
    with pytest.raises(ContourError, match=r"'rep': segment 2 has zero length .*\(0.6, 0.1, 0.0\)"):
        Contour.polyline(poses, 1.0, name="rep")
    with pytest.raises(ContourError, match=r"segment 1 has zero length"):
        Contour("z", (LineSegment((0.5, 0.0, 0.1), (0.5, 0.0, 0.1), 1.0),))
    with pytest.raises(ContourError, match=r"segment 1 must run between two finite poses"):
        Contour.polyline([[0.5, 0.0, 0.0], [np.nan, 0.1, 0.0]], 1.0)
    # A turn in place (phi only) still moves the pose, and the paper's contours pass.
    Contour.polyline([[0.5, 0.0, 0.0], [0.5, 0.0, 0.3]], 1.0)
    for name in ("zigzag", "diamond", "circle", "epitrochoid"):
        paper_contour(name)


# ---------------------------------------------------------------- rule 8: API argument types
def test_a_gain_that_is_not_a_number_is_named_before_any_work():
    t0 = time.perf_counter()
    with pytest.raises(GainError, match=r"gain B must be a number or a list of one number per joint, got 'x'"):
        pdsc.run("planar_3r", "zigzag", "PDSC", gains={"B": "x"})
    with pytest.raises(GainError, match=r"gain Kp\[1\] must be one number"):
        StudyConfig(gain_overrides={"Kp": {1: [1.0, 2.0]}})
    with pytest.raises(GainError, match=r"gain Kd\[0\] must be a number"):
        StudyConfig(gain_overrides={"Kd": {0: "fast"}})
    assert isinstance(GainError("x"), ValueError)
    assert time.perf_counter() - t0 < 120


def test_solver_as_a_dict_is_read_and_a_wrong_one_is_named():
    assert StudyConfig(solver={"rtol": 1e-3}).solver == SolverOptions(rtol=1e-3)
    with pytest.raises(PdscError, match=r"solver: unknown field\(s\) rtl; SolverOptions has method, rtol"):
        StudyConfig(solver={"rtl": 1e-3})
    with pytest.raises(PdscTypeError, match=r"solver must be a pdsc.sim.engine.SolverOptions or a dict") as exc:
        StudyConfig(solver="fast")
    assert isinstance(exc.value, TypeError) and isinstance(exc.value, ValueError)
    with pytest.raises(PdscTypeError, match=r"floor must be a pdsc.control.laws.MasterRateFloor"):
        StudyConfig(floor=0.1)
    with pytest.raises(PdscTypeError, match=r"gravity must be True or False, got 'no'"):
        StudyConfig(gravity="no")


def test_run_with_a_solver_dict_runs_with_it():
    r = pdsc.run("planar_3r", "zigzag", "TDC-PD", t_end=0.05, solver={"rtol": 1e-4})
    assert r.simulation.stats["rtol"] == 1e-4 and r.simulation.status == "ok"


def _tuned_file(path, best):
    path.write_text(json.dumps({"format": TUNED_FORMAT, "version": 1, "entries": [
        {"controller": "PDSC", "kinds": ["linear"], "execution": {"name": "continuous"}, "best": best}]}))
    return path


@pytest.mark.parametrize("best, words", [
    ({"gains": {"Kp": [[1, 2, 3]], "Kd": [1, 1, 1], "Ks": [0, 0, 0], "B": [0, 0, 0]}}, "gain Kp must be a number"),
    ({"gains": {"Kp": [1, 1, 1], "Kd": [1, 1, 1], "Ks": [0, 0, 0]}}, "missing 1 required"),
    ({"gains": [1, 2]}, "best must be null or an object"),
    ({"gains": {"Kp": [1, 1, 1], "Kd": [1, 1, 1], "Ks": [0, 0, 0], "B": [0, 0, 0]}, "v_min": "low"}, "best.v_min"),
])
def test_a_tuned_gains_file_of_the_wrong_shape_is_one_line(tmp_path, capsys, best, words):
    path = _tuned_file(tmp_path / "tuned.json", best)
    with pytest.raises(PdscError, match=words):
        TunedGains.load(path)
    assert main(["study", "--gains", f"tuned:{path}", "--contour", "zigzag", "--controller", "PDSC",
                 "--no-figures", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "tuned.json: entries[0]" in err


def test_a_tuned_gains_entry_that_is_not_an_object_is_named(tmp_path):
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"format": TUNED_FORMAT, "version": 1, "entries": [5]}))
    with pytest.raises(PdscError, match=r"t.json: entries\[0\] must be an object, got int"):
        TunedGains.load(path)
