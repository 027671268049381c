"""Exceptions raised by pdsc.

Every error names the file, joint, time or value at fault, so that a user can
fix the input without reading the code.
"""


class PdscError(ValueError):
    """Base class of the errors pdsc raises for bad input."""


class RobotModelError(PdscError):
    """A URDF that is missing, malformed, or not the serial revolute chain the method needs."""


class ContourError(PdscError):
    """A contour that cannot be followed: unreachable, singular, or ill-defined."""


class SegmentError(PdscError):
    """A master motion that stalls or reverses inside a position-domain segment."""


class GainError(PdscError):
    """Controller gains that are not positive (definite) or have the wrong size."""


class SimulationError(RuntimeError):
    """A simulation that diverged or stalled.

    Attributes
    ----------
    t : float
        Time at which the run stopped.
    state : numpy.ndarray
        Last state reached.
    result : object or None
        What was logged up to ``t`` (a :class:`pdsc.simulation.SimulationResult`).
    """

    def __init__(self, message, t, state, result=None):
        super().__init__(message)
        self.t = t
        self.state = state
        self.result = result
