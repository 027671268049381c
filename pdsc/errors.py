"""Exceptions raised by pdsc.

Every error names the file, joint, time or value at fault, so that a user can
fix the input without reading the code.
"""

import contextlib

__all__ = [
    "advice_for",
    "setting",
    "keyword",
    "PdscError",
    "PdscTypeError",
    "RobotModelError",
    "ContourError",
    "SegmentError",
    "GainError",
    "SimulationError",
    "PlacementError",
    "OutputError",
    "FolderBusyError",
    "MissingExtraError",
]


#: Who reads pdsc's advice: ``"python"`` (the default: keywords of the Python API) or
#: ``"cli"`` (the ``pdsc`` command sets it: its options). One per process, so that the
#: threads and forked workers of a command advise as the command does.
_AUDIENCE = ["python"]


@contextlib.contextmanager
def advice_for(audience):
    """Within the block, advice in messages names ``audience``'s spelling: ``"python"`` or ``"cli"``."""
    if audience not in ("python", "cli"):
        raise ValueError(f"audience must be 'python' or 'cli', got {audience!r}")
    before, _AUDIENCE[0] = _AUDIENCE[0], audience
    try:
        yield
    finally:
        _AUDIENCE[0] = before


def setting(python, cli):
    """How to name a setting in advice: its Python spelling (``task_kind='position'``) or,
    under :func:`advice_for` ``("cli")``, its command-line option (``--task-kind position``)."""
    return cli if _AUDIENCE[0] == "cli" else python


def keyword(name, value=None, python_value=None):
    """A setting named by its keyword in the caller's spelling (:func:`setting`).

    Every long option of the command is its Python keyword with ``-`` for ``_``
    (``docs/cli.md``), so one name gives both: ``keyword("resume", True)`` is
    ``resume=True`` from Python and ``--resume`` from the command line,
    ``keyword("max_scale", "S")`` is ``max_scale=S`` and ``--max-scale S``. ``value``
    is written as given (``repr`` of a string in Python, unless ``python_value``
    spells it there, e.g. a placeholder); without one, the bare ``name`` and ``--name``.

    Examples
    --------
    >>> keyword("task_kind", "position")
    "task_kind='position'"
    >>> with advice_for("cli"):
    ...     keyword("task_kind", "position"), keyword("resume", True)
    ('--task-kind position', '--resume')
    """
    option = "--" + name.replace("_", "-")
    if value is None:
        return setting(name, option)
    if python_value is None:
        python_value = repr(value) if isinstance(value, str) else value
    cli = option if value is True else f"{option} {value}"
    return setting(f"{name}={python_value}", cli)


class PdscError(ValueError):
    """Base class of the errors pdsc raises for bad input."""


class PdscTypeError(PdscError, TypeError):
    """An argument of the wrong type: a :class:`TypeError` and a :class:`PdscError` both."""


class RobotModelError(PdscError):
    """A URDF that is missing, malformed, or not the serial revolute chain the method needs."""


class ContourError(PdscError):
    """A contour that cannot be followed: unreachable, singular, or ill-defined."""


class SegmentError(PdscError):
    """A master motion that stalls or reverses inside a position-domain segment."""


class GainError(PdscError):
    """Controller gains that are not positive (definite) or have the wrong size."""


class OutputError(PdscError):
    """A file pdsc could not write whole; the message names the file and the cause
    (``no space left on device writing out/metadata.json``)."""


class FolderBusyError(PdscError):
    """An output folder another process is writing (its lock is held); the message names
    the folder and the holder's PID."""


class SimulationError(RuntimeError):
    """A simulation that diverged or stalled.

    Attributes
    ----------
    t : float
        Time at which the run stopped.
    state : numpy.ndarray
        Last state reached.
    result : object or None
        What was logged up to ``t`` (a :class:`pdsc.sim.engine.SimulationResult`).
    """

    def __init__(self, message, t, state, result=None):
        super().__init__(message)
        self.t = t
        self.state = state
        self.result = result


class PlacementError(ContourError):
    """No placement of a contour on an arm passed the checks (:func:`pdsc.motion.placement.search.place_contour`).

    Its message is a short report: the checks that failed most often with one
    example each, the candidates that came closest, and what to try.

    Attributes
    ----------
    contour, robot : str
    candidates : int
        Candidates checked.
    failures : list of dict
        Per check, most frequent first: ``reason``, ``count``, ``example``.
    closest : list of dict
        The candidates that got furthest along the path: ``progress`` (fraction of
        the path checked before the failure; 1 = failed only the full trajectory
        check), ``option`` (scale, plane height, centre, tool, IK start), ``reason``,
        ``message``.
    suggestions : list of str
        What to try, from the checks that failed.
    """

    def __init__(self, message, contour, robot, candidates, failures, closest, suggestions):
        super().__init__(message)
        self.contour = contour
        self.robot = robot
        self.candidates = candidates
        self.failures = list(failures)
        self.closest = list(closest)
        self.suggestions = list(suggestions)

    def __reduce__(self):
        # Raised in a worker process and pickled back to the parent.
        return (type(self), (str(self), self.contour, self.robot, self.candidates, self.failures, self.closest,
                             self.suggestions))

    def to_dict(self) -> dict:
        return {"contour": self.contour, "robot": self.robot, "candidates": self.candidates,
                "failures": self.failures, "closest": self.closest, "suggestions": self.suggestions,
                "message": str(self)}


class MissingExtraError(PdscError):
    """A command or function needs an optional dependency that is not installed.

    The message names the extra of ``pyproject.toml`` that installs it (for example
    ``pip install 'pdsc[tune]'``), in one line.
    """
