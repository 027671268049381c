"""The placement search screened on the compiled IK: results, starts and trajectories those of the Python IK."""

from dataclasses import replace

import numpy as np
import pytest

from pdsc.motion.contours import paper_contour
from pdsc.motion.placement.search import PlacementSearch, place_contour
from pdsc.model.robot import load_robot
from pdsc.motion.trajectory import IKOptions


@pytest.mark.parametrize("name,contour", [("ur5", "epitrochoid"), ("planar_4r", "circle")])
def test_screening_on_the_compiled_ik_keeps_the_python_result_bit_for_bit(name, contour):
    # The search rejects on the compiled engine; what passes is redone on the study's
    # (Python) engine, so the result, its start and its trajectory are that engine's alone.
    robot = load_robot(name)
    screened = place_contour(robot, paper_contour(contour), search=PlacementSearch(screen_engine="native"))
    python = place_contour(robot, paper_contour(contour), search=PlacementSearch(screen_engine="python"))
    assert screened == python and screened.candidates == python.candidates
    assert screened.to_dict() == python.to_dict()
    for a, b in zip(screened.trajectory.nodes, python.trajectory.nodes):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    native = place_contour(robot, paper_contour(contour), ik=IKOptions(engine="native"))
    assert native.scale == python.scale and native.task.placement.origin == python.task.placement.origin
    np.testing.assert_allclose(native.theta0, python.theta0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("arm,contour", [("ur5", "circle"), ("panda", "zigzag"), ("planar_10r", "epitrochoid")])
def test_ik_engine_option_reaches_the_study_and_its_trajectory_matches_the_python_one(arm, contour):
    from pdsc.cli import build_parser
    from pdsc.cli.study import config_from_args
    from pdsc.experiments.case import prepare

    native = config_from_args(build_parser().parse_args(["study", "--urdf", arm, "--ik-engine", "native"]))
    python = config_from_args(build_parser().parse_args(["study", "--urdf", arm]))
    assert (native.ik.engine, python.ik.engine) == ("native", "python")
    a, b = prepare(native, contour), prepare(python, contour)
    pa, pb = a.placement.task.placement, b.placement.task.placement
    assert a.placement.scale == b.placement.scale and (pa.origin, pa.rotation) == (pb.origin, pb.rotation)
    # The tool is the start's orientation: equal to the IK's precision, not bit for bit.
    np.testing.assert_allclose(pa.tool, pb.tool, rtol=0, atol=1e-12)
    # Angles and their derivatives (the compiled node derivatives included), to rounding.
    for x, y in zip(a.trajectory.nodes, b.trajectory.nodes):
        for p, q in zip(x[1:], y[1:]):
            np.testing.assert_allclose(p, q, rtol=0, atol=1e-11 * max(1.0, np.abs(q).max()))
    for x, y in zip(a.trajectory.singular_values, b.trajectory.singular_values):
        np.testing.assert_allclose(x, y, rtol=1e-12)
    with pytest.raises(Exception, match="unknown IK engine 'gpu'"):
        IKOptions(engine="gpu")


@pytest.mark.parametrize("arm,at_least", [("twodofs", 50), ("panda", 500)])
def test_a_search_that_fails_reports_the_same_on_either_screen(arm, at_least):
    # A contour no candidate fits: the search screened on the compiled checks (the panda's
    # guesses in one call per candidate) gives the report the Python checks give (message,
    # tallies, closest candidates, suggestions), having checked them all, under the budget.
    from pdsc.errors import PlacementError

    robot = load_robot(arm)
    reports = []
    for engine in ("native", "python"):
        with pytest.raises(PlacementError) as info:
            place_contour(robot, paper_contour("epitrochoid"), search=PlacementSearch(screen_engine=engine))
        e = info.value
        reports.append((str(e), e.candidates, e.failures, e.closest, e.suggestions))
    assert reports[0] == reports[1]
    assert f"no placement of contour 'epitrochoid' on {arm}" in reports[0][0] and reports[0][1] > at_least
    assert "budget" not in reports[0][0]


# ------------------------------------------------------------------ the compiled coarse check
def _candidates(robot, contour, scales):
    """The search's first candidates (every height and centre) at ``scales``: (attempts, candidates)."""
    from pdsc.motion.placement import search as S
    from pdsc.motion.placement.candidates import Option, centre_rules
    from pdsc.motion.placement.checks import Failure

    kind = S.default_task_kind(robot)
    ctx = S._context(robot, paper_contour(contour), kind, PlacementSearch(), IKOptions(), 1e-3)
    attempts = S._Attempts(ctx)
    options = [Option(h, name, rule) for h in ctx.heights
               for name, rule in centre_rules(ctx.c, ctx.search, ctx.r_max, h, ctx.n, ctx.origin, ctx.base_point)]
    out = []
    for s in scales:
        scaled, path, start = attempts.at_scale(s)
        for opt in options:
            try:
                out.append(S._candidate(ctx, opt, s, 1, opt.label(s), scaled, path, start))
            except Failure:
                pass  # beyond the reach: no IK to compare
    return ctx, out


def _python_decisions(cand, ctx, monkeypatch):
    """Guess by guess, what the Python twin decides: 'seen', 'passed' or the failure (reason, message, progress)."""
    from pdsc.motion.placement import checks
    from pdsc.motion.placement import search as S

    out, starts = [], []
    with monkeypatch.context() as m:
        m.setattr(checks, "compiled_coarse_available", lambda: False)
        for guess in ctx.seeds:
            try:
                r = cand.check(guess, starts, full=False)
                out.append("seen" if r is S._SEEN else "passed")
            except checks.Failure as f:
                out.append((f.reason, str(f), f.progress))
    return out


def _compiled_decisions(cand, ctx):
    from pdsc.motion.placement import checks

    status, segment, node, sign, theta, starts = checks.screen_guesses(
        ctx.robot, cand.scaled, cand.task, ctx.seeds, cand.start, cand.derive_tool, ctx.free, ctx.search, ctx.lo,
        ctx.hi)
    out = []
    for g in range(len(ctx.seeds)):
        if status[g] == checks.SEEN:
            out.append("seen")
        elif status[g] == checks.PASSED:
            out.append("passed")
        elif status[g] == checks.START_FAILED:
            out.append(("IK failed at the start", f"no IK solution at the start (x, y) = ({cand.start[0]:.4f}, "
                                                  f"{cand.start[1]:.4f})", 0.0))
        else:
            f = checks.coarse_failure(ctx.robot, cand.scaled, cand.task_at(starts[g]), ctx.search, ctx.lo, ctx.hi,
                                      status[g], segment[g], node[g], sign[g], theta[g])
            out.append((f.reason, str(f), f.progress))
    return out


@pytest.mark.parametrize("arm,contour,scales,expect", [
    ("panda", "epitrochoid", (1.0, 0.64, 0.262, 0.0687),
     {"IK failed", "near a singularity", "slaves race the master", "slaves' velocity servo unstable",
      "master reverses in a segment"}),
    ("panda", "circle", (0.262, 0.21), {"passed"}),
    ("ur5", "diamond", (1.0,), {"passed", "IK failed at the start"}),
    ("twodofs", "epitrochoid", (0.21, 0.0687), {"seen"})])
def test_the_compiled_coarse_check_decides_as_its_python_twin_guess_by_guess(arm, contour, scales, expect,
                                                                            monkeypatch):
    # The same candidates, each from every IK start guess: the compiled screen and the Python
    # checks (NumPy between compiled IK steps) skip, pass and fail the same guesses, and a
    # failure stated from the compiled verdict is the Python's (reason, message, progress).
    ctx, cands = _candidates(load_robot(arm), contour, scales)
    assert len(cands) >= 6
    kinds = set()
    for cand in cands:
        python = _python_decisions(cand, ctx, monkeypatch)
        assert _compiled_decisions(cand, ctx) == python, cand.plane
        kinds |= {d if isinstance(d, str) else d[0] for d in python}
    # The comparison covers every check, skipped starts and passing guesses, not one kind of failure.
    assert expect <= kinds, kinds


def test_the_compiled_task_kinematics_keeps_no_state_between_calls():
    # Two tasks on one compiled solver (it is cached per model and thread), called in both
    # orders: each call gives what it gives alone, and what the Python twin gives.
    from pdsc.model.kinematics import Placement, Task, ik_dls

    robot = load_robot("panda")
    a = Task("pose", Placement(origin=(0.4, 0.0, 0.4), rotation=((1, 0, 0), (0, 1, 0), (0, 0, 1))))
    b = Task("position", Placement(origin=(0.3, 0.2, 0.5), rotation=((0, 0, 1), (1, 0, 0), (0, 1, 0))))
    theta0 = np.array([0.1, -0.3, 0.2, -1.9, 0.1, 1.6, 0.5])
    poses = np.array([[0.05, 0.02, 0.1], [0.06, 0.0, 0.2], [0.04, -0.03, 0.3]])

    def solve(task, engine):
        return ik_dls(robot, task, poses, theta0, engine=engine)

    ab = [solve(a, "native"), solve(b, "native")]
    ba = [solve(b, "native"), solve(a, "native")][::-1]
    for x, y, task in zip(ab, ba, (a, b)):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_allclose(x, solve(task, "python"), rtol=0, atol=1e-10)
    # The screen of one candidate is the same before and after another's.
    ctx, cands = _candidates(robot, "epitrochoid", (0.262,))
    first = _compiled_decisions(cands[0], ctx)
    _compiled_decisions(cands[-1], ctx)
    assert _compiled_decisions(cands[0], ctx) == first


def test_an_unplaceable_contour_is_refused_within_the_guess_budget(monkeypatch):
    # The budget counts IK start guesses, not seconds: the search stops before a candidate
    # that would exceed it, on either screen alike, and says so.
    from pdsc.errors import PlacementError
    from pdsc.motion.placement import search as S

    robot = load_robot("twodofs")
    checked = []
    real = S._Attempts.attempt

    def counting(self, opt, s, full):
        try:
            return real(self, opt, s, full)
        finally:
            checked.append(self.guesses)

    monkeypatch.setattr(S._Attempts, "attempt", counting)
    search = PlacementSearch(max_guesses=100)
    reports = []
    for engine in ("native", "python"):
        checked.clear()
        with pytest.raises(PlacementError) as info:
            place_contour(robot, paper_contour("epitrochoid"), search=replace(search, screen_engine=engine))
        assert checked and checked[-1] <= 100 < checked[-1] + search.seeds
        reports.append(str(info.value))
    assert reports[0] == reports[1]
    assert "stopped at its budget of 100 IK start guesses" in reports[0]
    # Without the budget the same search checks more than 100 guesses before it gives up.
    with pytest.raises(PlacementError) as info:
        place_contour(robot, paper_contour("epitrochoid"))
    assert info.value.candidates * search.seeds > 100 and "budget" not in str(info.value)


def test_where_the_python_checks_pass_a_node_the_compiled_failed_the_python_loop_decides(monkeypatch):
    # A node on a threshold to rounding: the compiled verdict is not stated but redone by the
    # Python loop, guess by guess, which gives what the search gives without the compiled screen.
    from pdsc.errors import PlacementError
    from pdsc.motion.placement import search as S

    robot = load_robot("twodofs")
    reports = []
    for undecided in (False, True):
        with monkeypatch.context() as m:
            if undecided:
                m.setattr(S, "coarse_failure", lambda *a, **k: None)
            with pytest.raises(PlacementError) as info:
                place_contour(robot, paper_contour("epitrochoid"))
        reports.append((str(info.value), info.value.failures, info.value.closest))
    assert reports[0] == reports[1]
