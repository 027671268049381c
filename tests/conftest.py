"""Fixtures shared by the test modules: the bundled arm, two paper contours' references,
and a guard that no process a test starts outlives it."""

import os
import signal
import uuid

import pytest

from browser import TAG_VARIABLE, processes_left
from pdsc.motion.contours import paper_contour
from pdsc.motion.reference import PositionDomainReference
from pdsc.model.robot import load_robot
from pdsc.motion.trajectory import JointTrajectory

# A suite started in the background of a non-interactive shell (`nohup scripts/stress-test &`)
# inherits SIGINT ignored, and so would every process the Ctrl-C tests start (Python then
# installs no KeyboardInterrupt handler, and SIGINT does nothing): give them the default back.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def zigzag(robot):
    traj = JointTrajectory(robot, paper_contour("zigzag"))
    return traj, PositionDomainReference(traj)


@pytest.fixture(scope="module")
def circle(robot):
    traj = JointTrajectory(robot, paper_contour("circle"))
    return traj, PositionDomainReference(traj)


@pytest.fixture
def no_leftover_processes(monkeypatch):
    """Every process started during a test carries a tag; none may outlive the test."""
    tag = uuid.uuid4().hex
    monkeypatch.setenv(TAG_VARIABLE, tag)
    yield tag
    left = processes_left(tag)
    for pid, _ in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"processes left behind: {left}"


def pytest_collection_modifyitems(config, items):
    """Tests marked ``wheel`` run only when a ``-m`` expression names the marker (``pytest -m wheel``)."""
    if "wheel" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="installs from the package index: run with -m wheel")
    for item in items:
        if "wheel" in item.keywords:
            item.add_marker(skip)
