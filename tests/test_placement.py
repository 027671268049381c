"""The placement search screened on the compiled IK: results, starts and trajectories those of the Python IK."""

import numpy as np
import pytest

from pdsc.contours import paper_contour
from pdsc.placement import PlacementSearch, place_contour
from pdsc.robot import load_robot
from pdsc.trajectory import IKOptions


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
