"""The placement search screened on the compiled IK: results, starts and trajectories those of the Python IK."""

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


def test_a_search_that_fails_reports_the_same_on_either_screen():
    from pdsc.errors import PlacementError

    robot = load_robot("twodofs")
    reports = []
    for engine in ("native", "python"):
        with pytest.raises(PlacementError) as info:
            place_contour(robot, paper_contour("epitrochoid"), search=PlacementSearch(screen_engine=engine))
        e = info.value
        reports.append((str(e), e.candidates, e.failures, e.closest, e.suggestions))
    assert reports[0] == reports[1]
    assert "no placement of contour 'epitrochoid' on twodofs" in reports[0][0] and reports[0][1] > 50
