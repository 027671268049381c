"""Checks of user-given values, shared by the configuration classes and the ``pdsc`` command.

Each check returns the value (converted) or raises :class:`~pdsc.errors.PdscError`
with a message that names the value at fault, says what it must be and shows
what was given: ``rtol must be a finite number > 0, got -1.0``. The argparse types
of :mod:`pdsc.cli._args` are built on these, so the command line and the Python API
refuse the same values with the same words.
"""

from __future__ import annotations

import math
import os
from numbers import Integral, Real
from pathlib import Path

from pdsc.errors import PdscError

__all__ = [
    "check_number",
    "positive",
    "nonnegative",
    "optional",
    "check_choice",
    "creatable_dir",
    "make_dir",
    "writable_file",
]


def _range_text(low, high, low_open, high_open) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    return " and ".join(parts)


def check_number(name, value, low=None, high=None, low_open=False, high_open=False, integer=False,
                 error=PdscError):
    """``value`` as a float (or int with ``integer``), finite and within the bounds.

    Parameters
    ----------
    name : str
        How the value is named in the message (an option, a field, a key).
    low, high : float or None
        Bounds; ``low_open`` / ``high_open`` exclude them.
    integer : bool
        Require an integer (a bool is not one).
    error : type
        The :class:`PdscError` subclass to raise.
    """
    kind = "an integer" if integer else "a finite number"
    bounds = _range_text(low, high, low_open, high_open)
    want = f"{kind} {bounds}".rstrip()
    if integer and isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, Integral if integer else Real):
        raise error(f"{name} must be {want}, got {value!r}")
    value = int(value) if integer else float(value)
    if not math.isfinite(value):
        raise error(f"{name} must be {want}, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise error(f"{name} must be {want}, got {value!r}")
    if high is not None and (value >= high if high_open else value > high):
        raise error(f"{name} must be {want}, got {value!r}")
    return value


def positive(name, value, error=PdscError) -> float:
    """A finite float > 0."""
    return check_number(name, value, low=0.0, low_open=True, error=error)


def nonnegative(name, value, error=PdscError) -> float:
    """A finite float >= 0."""
    return check_number(name, value, low=0.0, error=error)


def optional(check, name, value, *args, **kwargs):
    """``check(name, value, ...)`` unless ``value`` is None."""
    return None if value is None else check(name, value, *args, **kwargs)


def check_choice(name, value, choices, error=PdscError):
    """``value`` if it is one of ``choices``; the message lists the valid ones."""
    choices = list(choices)
    if value not in choices:
        raise error(f"unknown {name} {value!r}; choose one of {', '.join(map(str, choices))}")
    return value


def creatable_dir(path, name="output folder") -> Path:
    """``path`` if it is a folder or can be created as one (nothing is created here).

    Walks up to the nearest existing ancestor: it must be a folder this process can
    write into, and no ancestor on the way may be a file.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise PdscError(f"{name} {str(path)!r} exists and is not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise PdscError(f"{name} {str(path)!r} is not writable")
        return path
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise PdscError(f"{name} {str(path)!r} cannot be created: {str(ancestor)!r} is a file")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise PdscError(f"{name} {str(path)!r} cannot be created: {str(ancestor)!r} is not writable")
    return path


def make_dir(path, name="output folder") -> Path:
    """Create the folder ``path`` (and its parents); a :class:`PdscError` says why it cannot be."""
    path = creatable_dir(path, name)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PdscError(f"{name} {str(path)!r} cannot be created: {exc.strerror}") from None
    return path


def writable_file(path, name="output file") -> Path:
    """``path`` if a file can be written there: its folder exists or can be created, and it is not a folder."""
    path = Path(path)
    if path.is_dir():
        raise PdscError(f"{name} {str(path)!r} is a folder")
    creatable_dir(path.absolute().parent, f"folder of the {name}")
    return path
