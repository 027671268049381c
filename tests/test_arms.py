"""Every arm of the registry: a consistent start, no early divergence, the master-inertia check; the registry table."""

import json
import re
import threading
from concurrent.futures import Future
from dataclasses import replace

import numpy as np
import pytest

from pdsc.experiments.registry_table import summarize
from pdsc.cli import main
from pdsc.motion.contours import paper_contour
from pdsc.control.laws import CONTROLLERS, MasterRateFloor, make_controller
from pdsc.model.dynamics import mass_matrix
from pdsc.motion.placement.search import PlacementSearch, default_task_kind, place_contour
from pdsc.motion.placement.checks import servo_margin
from pdsc.model.robot import REGISTRY, load_robot
from pdsc.sim.engine import simulate
from pdsc.experiments.case import prepare, run_case
from pdsc.experiments.config import POSITION_DOMAIN, StudyConfig
from pdsc.experiments.study import run_study
from pdsc.motion.trajectory import IKOptions

# 201 IK nodes a segment keep the 6- and 7-joint trajectories quick to build (as in test_ndof).
IK = IKOptions(nodes_per_segment=201)
EARLY = StudyConfig(ik=IK, t_end=0.1)


@pytest.fixture(scope="module")
def early_runs():
    """Each registry arm x each paper contour that places x the four controllers, for the first 0.1 s."""
    return {arm: run_study(replace(EARLY, urdf=arm), stability=False) for arm in REGISTRY}


# About 2 minutes of CPU for the 11 arms; the timeout is for a machine shared with other work.
@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_no_run_diverges_in_its_first_tenth_of_a_second(early_runs):
    bad = [f"{arm} {c.contour} {c.controller}: {c.error}" for arm, runs in early_runs.items() for c in runs
           if c.error]
    assert not bad, "\n".join(bad)
    for arm, runs in early_runs.items():
        assert all(c.simulation.t[-1] == pytest.approx(0.1) for c in runs), arm
        placed = {c.contour for c in runs}
        # Every contour either ran with the four controllers or was skipped with its report.
        assert placed | set(runs.skipped) == set(EARLY.contours) and not placed & set(runs.skipped), arm
        assert len(runs) == len(placed) * len(CONTROLLERS), arm
    # The arms the issue names place every contour; UR10's epitrochoid diverged in 40 us before.
    for arm in ("ur5", "ur10", "planar_3r"):
        assert not early_runs[arm].skipped, arm


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_the_position_domain_runs_start_consistently(early_runs):
    """At t = 0 the lookup at the measured master angle gives the slaves' actual start, e_s = e_s' = 0."""
    checked = 0
    for arm, runs in early_runs.items():
        prepared_by_contour = {}
        for case in runs:
            if case.controller not in POSITION_DOMAIN:
                continue
            if case.contour not in prepared_by_contour:
                prepared_by_contour[case.contour] = prepare(replace(EARLY, urdf=arm), case.geometry,
                                                            placement=case.placement)
            prepared = prepared_by_contour[case.contour]
            ctrl = make_controller(case.controller, case.gains, prepared.trajectory, prepared.reference)
            theta0, vel0, _ = prepared.trajectory.at(0.0)
            np.testing.assert_array_equal(case.simulation.theta[0], theta0)
            assert np.all(vel0 == 0) and np.all(case.simulation.theta_dot[0] == 0)
            e_s, de_s, _ = ctrl.slave_errors(0.0, theta0, np.zeros_like(theta0))
            assert np.abs(e_s).max() <= 1e-12 and np.abs(de_s).max() <= 1e-12, (arm, case.contour)
            # ... and no torque kick at the start, though the floor makes the derivative gain Kds / v_min.
            assert np.abs(ctrl.torque(0.0, theta0, np.zeros_like(theta0), np.zeros(0))).max() <= 1e-6
            checked += 1
    assert checked >= 2 * 30


# About 11 s (measured: --durations) beyond the placements of early_runs, most of it the Python engine's runs.
@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_so100s_diamond_runs_to_its_end_with_every_controller_on_both_engines(early_runs):
    """SO-100's master reaches the diamond's turn at t = 3 s 0.6 mrad short (friction); PDSC stalled
    there, its solver run evaluating its closing instant in the next segment (pdsc.motion.reference)."""
    case = next(c for c in early_runs["so100"] if c.contour == "diamond")
    config = replace(EARLY, urdf="so100", t_end=None)
    prepared = prepare(config, case.geometry, placement=case.placement)
    ref = prepared.reference
    assert [s.direction for s in ref.segments] == [-1, 1, -1] and ref.segments[1].t_start == 3.0
    means = {}
    for engine, controllers in (("native", CONTROLLERS), ("python", POSITION_DOMAIN)):
        run_config = replace(config, solver=replace(config.solver, engine=engine))
        for name in controllers:
            run = run_case(run_config, case.geometry, name, prepared=prepared)
            assert run.error is None, run.error
            assert run.simulation.t[-1] == pytest.approx(6.0) and run.simulation.stats["engine"] == engine
            means[engine, name] = run.metrics.contour_error.mean[0]
        if engine == "native":
            # the master did reach the turn short of it (what made the segments' tables differ there)
            sim = run.simulation
            lag = ref.segments[0].direction * (ref.segments[0].q_min - sim.theta[sim.t == 3.0, prepared.robot.master][0])
            assert 1e-4 < lag < 2e-3
    for name in POSITION_DOMAIN:
        assert means["native", name] == pytest.approx(means["python", name], rel=5e-3)


# ------------------------------------------------------------------ why UR10's epitrochoid diverged
def test_the_servo_margin_decides_the_stability_of_a_fast_velocity_servo():
    """tau_s = -k diag(M_ss) (qd_s - r qd_m), tau_m = -d qd_m: unstable iff servo_margin < 0, and if M_mm + M_ms r < 0."""
    robot = load_robot("planar_5r")
    rng = np.random.default_rng(3)
    s = robot.slaves
    seen = set()
    for _ in range(200):
        theta = robot.random_angles(rng)
        d1 = np.r_[1.0, rng.normal(scale=5.0, size=robot.nv - 1)]
        margin = servo_margin(robot, theta, d1)[0]
        M = mass_matrix(robot, theta)
        r = d1[s]
        m_eff = M[0, 0] + M[0, s] @ r
        W = np.linalg.inv(M)
        # Jacobi's identity of the docstring.
        assert np.linalg.det(W[np.ix_(s, s)] - np.outer(r, W[0, s])) == pytest.approx(np.linalg.det(W) * m_eff,
                                                                                       rel=1e-8)
        if abs(margin) < 1e-3:
            continue
        k = 1e6
        D = np.zeros((robot.nv, robot.nv))
        D[0, 0] = 50.0
        D[np.ix_(s, s)] = k * np.diag(np.diag(M)[s])
        D[s, 0] = -k * np.diag(M)[s] * r
        growth = np.linalg.eigvals(-np.linalg.solve(M, D)).real.max()
        assert (growth > 0) == (margin < 0), (growth, margin)
        if m_eff < 0:
            assert margin < 0
        seen.add((margin < 0, m_eff < 0))
    # Both outcomes, and unstable servos that leave the master a positive inertia.
    assert {(False, False), (True, True), (True, False)} <= seen


def test_the_servo_margin_of_many_rows_is_each_row_alone():
    """Stacked over rows (one LAPACK call for all) it is the docstring's formula row by row;
    a row whose master does not move is +inf."""
    robot = load_robot("ur5")
    rng = np.random.default_rng(4)
    theta = np.array([robot.random_angles(rng) for _ in range(40)])
    d1 = rng.normal(size=theta.shape)
    d1[[3, 17], robot.master] = 0.0
    rows = servo_margin(robot, theta, d1)
    m, sl = robot.master, robot.slaves
    for i in np.flatnonzero(d1[:, m] != 0):
        M = mass_matrix(robot, theta[i])
        W = np.linalg.inv(M)
        P = W[np.ix_(sl, sl)] - np.outer(d1[i, sl] / d1[i, m], W[m, sl])
        assert rows[i] == pytest.approx(np.linalg.eigvals(P @ np.diag(np.diag(M)[sl])).real.min(), rel=1e-9)
    assert np.isinf(rows[[3, 17]]).all() and np.isfinite(np.delete(rows, [3, 17])).all()


@pytest.mark.slow
def test_ur10s_epitrochoid_is_placed_where_the_slaves_leave_the_master_its_inertia():
    robot, contour = load_robot("ur10"), paper_contour("epitrochoid")
    config = replace(EARLY, urdf="ur10", contours=("epitrochoid",))

    def ratio_along(placed):
        """(M_mm + M_ms q_sd'(q_m)) / M_mm at 1 kHz along the desired motion, from M and the lookup."""
        prepared = prepare(config, contour, robot, placed)
        t = np.arange(0.0, prepared.trajectory.duration, 1e-3)
        theta = prepared.trajectory.sample(t)[0]
        _, r, _, _ = prepared.reference.sample(t, theta[:, robot.master])
        M = np.array([mass_matrix(robot, th) for th in theta])
        return (M[:, 0, 0] + np.einsum("ij,ij->i", M[:, 0, 1:], r)) / M[:, 0, 0], prepared

    # Without the check the search keeps the placement of before, where the slaves push the master back ...
    unchecked = place_contour(robot, contour, search=PlacementSearch(min_servo_margin=-np.inf), ik=IK)
    ratio, prepared = ratio_along(unchecked)
    assert ratio.min() < -0.5
    ctrl = make_controller("PDC-PD", prepared.gains, prepared.trajectory, prepared.reference, MasterRateFloor())
    sim = simulate(robot, ctrl, prepared.trajectory, t_end=2e-3, raise_on_failure=False)
    assert sim.status == "diverged" and sim.stats["t_end"] < 1e-3  # the 40 us divergence of the issue
    _, th, d1, _ = unchecked.trajectory.nodes[0]
    assert servo_margin(robot, th, d1).min() < 0
    # The placement chosen now leaves the master its inertia, and its servo a margin, all along.
    checked = place_contour(robot, contour, ik=IK)
    ratio, _ = ratio_along(checked)
    assert ratio.min() > 0
    _, th, d1, _ = checked.trajectory.nodes[0]
    assert servo_margin(robot, th, d1).min() >= PlacementSearch().min_servo_margin
    for name in POSITION_DOMAIN:
        assert run_case(config, contour.name, name, placement=checked).error is None


# ------------------------------------------------------------------ the registry table
def test_pdsc_arms_prints_the_table_of_the_underlying_objects(tmp_path, capsys):
    arms, contours = ("planar_3r", "twodofs"), ("zigzag", "epitrochoid")
    code = main(["arms", "--arm", *arms, "--contour", *contours, "--t-end", "0.05", "--quiet", "--json",
                 str(tmp_path / "t.json")])
    text = capsys.readouterr().out
    assert code == 0
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")] if line.startswith("| ") else None
        if cells and cells[0] in arms:
            rows.setdefault(cells[0], []).append(cells)
    config = StudyConfig(contours=contours, t_end=0.05)
    for arm in arms:
        robot = load_robot(arm)
        head, *errors = rows[arm]
        assert head[1:4] == [str(robot.nv), f"`{robot.joint_names[robot.master]}`", default_task_kind(robot)]
        runs = run_study(replace(config, urdf=arm), stability=False)
        row = summarize(replace(config, urdf=arm), runs)
        for i, c in enumerate(contours):
            placed = [case for case in runs if case.contour == c]
            assert head[4 + i] == (f"{placed[0].placement.scale:.3g}" if placed else "no")
        kp = np.concatenate([case.gains.Kp for case in runs])
        assert head[-1] == f"{kp.min():.3g} .. {kp.max():.3g} ({runs[0].gain_info['source']})"
        for cells in errors:
            for k, value in zip(CONTROLLERS, cells[3:]):
                case = next(x for x in runs if x.contour == cells[1] and x.controller == k)
                assert float(value) == pytest.approx(case.metrics.contour_error.mean[0] * 1e3, abs=1e-4)
        assert len(errors) == len({case.contour for case in runs})
        for c, exc in runs.skipped.items():
            assert f"- {arm} {c}: {row.skipped[c]}" in text and row.skipped[c] == exc.closest[0]["reason"]
    assert rows["planar_3r"][0][4:6] == ["1", "1"]  # the paper's contours at the paper's size
    assert "- twodofs epitrochoid: " in text
    records = json.loads((tmp_path / "t.json").read_text())
    assert len(records) == len(arms) * len(contours)
    assert re.search(r"the first 0\.05 s of each run", text)


# ------------------------------------------------------------------ a study that finishes
def test_a_study_runs_the_contours_that_place_and_reports_the_others(tmp_path, capsys):
    out = tmp_path / "study"
    args = ["study", "--urdf", "twodofs", "--controller", "PDSC", "--t-end", "0.05", "--no-figures", "--quiet"]
    # Two workers: the contours are placed in them, and the placement's report comes back.
    assert main(args + ["--contour", "zigzag", "epitrochoid", "--jobs", "2", "--out", str(out)]) == 3
    text = capsys.readouterr().out
    report = text[text.index("skipped 1 contour(s)"):].split("\n\n")[0].splitlines()
    assert 2 <= len(report) <= 15 and all(len(line) <= 118 for line in report)
    assert report[1].startswith("  epitrochoid  ") and "candidates failed; try " in report[1]
    meta = json.loads((out / "metadata.json").read_text())
    assert [r["contour"] for r in meta["runs"]] == ["zigzag"]
    (skip,) = meta["skipped"]
    assert skip["contour"] == "epitrochoid" and skip["robot"] == "twodofs"
    assert sum(f["count"] for f in skip["failures"]) == skip["candidates"]
    # The terminal shows the checks that failed most often, an example each, and what to try.
    for f in skip["failures"][:2]:
        assert any(line.strip().startswith(f"{f['reason']} ({f['count']}), e.g. ") for line in report[2:])
    assert skip["suggestions"][0] in report[1]
    assert skip["closest"] and skip["message"].startswith("no placement of contour 'epitrochoid' on twodofs")
    # --strict stops at the first contour that cannot be placed: exit 2, the full report, nothing written.
    strict = tmp_path / "strict"
    assert main(args + ["--contour", "epitrochoid", "zigzag", "--strict", "--jobs", "1", "--out", str(strict)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pdsc study: error: no placement of contour 'epitrochoid' on twodofs")
    assert 5 <= len(err.splitlines()) <= 15 and not (strict / "summary.csv").exists()


def test_study_help_documents_the_exit_codes(capsys):
    try:
        code = main(["study", "--help"])
    except SystemExit as exc:
        code = exc.code
    assert code == 0
    text = capsys.readouterr().out
    for code in ("0  every contour placed", "1  a run diverged", "2  an error", "3  some contours were skipped"):
        assert code in text
    assert "--strict" in text



class _LastSubmittedFinishesFirst:
    """An executor that computes each task at once and completes its futures in reverse order."""

    def __init__(self):
        self.timers = []

    def submit(self, fn, *args):
        future = Future()
        try:
            setter, value = future.set_result, fn(*args)
        except Exception as exc:  # handed to the study through the future, as a pool does
            setter, value = future.set_exception, exc
        timer = threading.Timer(1.0 - 0.2 * len(self.timers), setter, (value,))
        self.timers.append(timer)
        timer.start()
        return future


def test_a_parallel_study_reports_its_skipped_contours_in_the_contours_order():
    """Placements finish in any order in the workers; the report (and `pdsc arms`) keeps the config's."""
    config = replace(EARLY, urdf="double_pendulum", contours=("epitrochoid", "circle", "zigzag"), jobs=2)
    executor = _LastSubmittedFinishesFirst()
    results = run_study(config, stability=False, executor=executor)
    assert len(executor.timers) == len(config.contours)  # the placements went through the executor
    assert not results and list(results.skipped) == list(config.contours)
