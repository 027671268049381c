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

from pdsc.errors import PdscError, PdscTypeError

__all__ = [
    "check_number",
    "positive",
    "nonnegative",
    "optional",
    "check_choice",
    "MAX_MAGNITUDE",
    "options_of",
    "check_document_size",
    "creatable_dir",
    "make_dir",
    "writable_file",
]


#: The largest magnitude a user-given number may have: its square and the product of two
#: such numbers stay finite in double precision (1e150**2 = 1e300 < 1.8e308).
MAX_MAGNITUDE = 1e150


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
    if abs(value) > MAX_MAGNITUDE:
        raise error(f"{name} must be {want} and of magnitude at most {MAX_MAGNITUDE:g} (so that its square "
                    f"stays finite), got {value!r}")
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


def options_of(name, value, cls):
    """``value`` as a ``cls`` (a dataclass of settings): one already, or a dict of its fields.

    Raises :class:`~pdsc.errors.PdscTypeError` for another type and
    :class:`~pdsc.errors.PdscError` for a dict with a key that is not a field,
    both naming ``name`` and what it accepts.
    """
    if isinstance(value, cls):
        return value
    known = [f for f in getattr(cls, "__dataclass_fields__", {}) if getattr(cls.__dataclass_fields__[f], "init", True)]
    if isinstance(value, dict):
        unknown = sorted(str(k) for k in value if k not in known)
        if unknown:
            raise PdscError(f"{name}: unknown field(s) {', '.join(unknown)}; {cls.__name__} has {', '.join(known)}")
        return cls(**value)
    raise PdscTypeError(f"{name} must be a {cls.__module__}.{cls.__name__} or a dict of its fields "
                        f"({', '.join(known)}), got {type(value).__name__} {value!r}")


def check_document_size(where, doc, max_items=100_000):
    """``doc`` (parsed YAML or JSON) if, expanded, it has at most ``max_items`` values; else a :class:`PdscError`.

    YAML aliases share one object however often they are used, so a 1 KB file can
    stand for a document of billions of values (an "alias bomb") that blows up only
    when it is copied or written out. This walk counts a shared object at each of
    its uses, and stops at the budget (so it takes at most ``max_items`` steps, and
    a self-referencing document is refused too).
    """
    stack, count = [doc], 0
    while stack:
        item = stack.pop()
        count += 1
        if count > max_items:
            raise PdscError(f"{where}: the document expands to more than {max_items} values (YAML aliases "
                            "repeated inside each other?); write the values out or shorten it")
        if isinstance(item, dict):
            stack.extend(item.keys())
            stack.extend(item.values())
        elif isinstance(item, (list, tuple)):
            stack.extend(item)
    return doc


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
