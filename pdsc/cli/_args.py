"""Argument types shared by the ``pdsc`` commands.

Each type checks its value when the command line is parsed, so a bad value stops
the command before anything runs, with argparse's one-line message naming the
option::

    pdsc study: error: argument --rtol: must be a finite number > 0, got -1.0

Use them as ``type=`` of ``add_argument``: ``positive_float``, ``nonnegative_float``,
``positive_int``, ``nonnegative_int``, ``finite_float``, ``fraction`` (in [0, 1]),
``float_in(low, high)``, ``int_in(low, high)``, ``creatable_dir`` (an output folder
that exists or can be made; nothing is created at parse time), ``writable_file``
(an output file whose folder exists or can be made) and ``existing_file``.
The checks are those of :mod:`pdsc.util.validation`, which the configuration classes use.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pdsc.util import validation
from pdsc.errors import PdscError

__all__ = [
    "alias",
    "master_joint",
    "positive_float",
    "nonnegative_float",
    "finite_float",
    "fraction",
    "positive_int",
    "nonnegative_int",
    "float_in",
    "int_in",
    "creatable_dir",
    "writable_file",
    "existing_file",
]


def alias(parser, action, *spellings):
    """Accept ``spellings`` (earlier names of ``action``'s option) as that option, unlisted in ``--help``.

    ``action`` is what ``add_argument`` returned for the option's one listed name, which
    is its Python keyword (``docs/cli.md``); an alias stores into the same ``dest``.
    """
    kinds = {argparse._StoreTrueAction: "store_true", argparse._StoreFalseAction: "store_false"}
    for spelling in spellings:
        if type(action) in kinds:
            parser.add_argument(spelling, dest=action.dest, action=kinds[type(action)], default=argparse.SUPPRESS,
                                help=argparse.SUPPRESS)
        else:
            parser.add_argument(spelling, dest=action.dest, nargs=action.nargs, type=action.type,
                                choices=action.choices, metavar=action.metavar, default=argparse.SUPPRESS,
                                help=argparse.SUPPRESS)
    return action


def master_joint(text):
    """``--master``: an integer is an index into the joint velocities, anything else a joint name."""
    try:
        return int(text)
    except ValueError:
        return text


def _number_type(label, integer=False, **bounds):
    def parse(text):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            value = text
        try:
            return validation.check_number("", value, integer=integer, **bounds)
        except PdscError as exc:
            raise argparse.ArgumentTypeError(str(exc).lstrip()) from None
    parse.__name__ = label  # argparse names the type in "invalid <name> value" messages
    return parse


positive_float = _number_type("positive_float", low=0.0, low_open=True)
nonnegative_float = _number_type("nonnegative_float", low=0.0)
finite_float = _number_type("finite_float")
fraction = _number_type("fraction", low=0.0, high=1.0)
positive_int = _number_type("positive_int", integer=True, low=1)
nonnegative_int = _number_type("nonnegative_int", integer=True, low=0)


def float_in(low=None, high=None, low_open=False, high_open=False):
    """A float type within the bounds, e.g. ``float_in(0, 1, high_open=True)`` for [0, 1)."""
    return _number_type("float", low=low, high=high, low_open=low_open, high_open=high_open)


def int_in(low=None, high=None):
    """An integer type within [low, high]."""
    return _number_type("int", integer=True, low=low, high=high)


def _path_type(check, label):
    def parse(text):
        try:
            check(text)
        except PdscError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return Path(text)
    parse.__name__ = label
    return parse


def _existing_file(text):
    path = Path(text)
    if not path.is_file():
        raise PdscError(f"{text!r}: {'no such file' if not path.exists() else 'not a file'}")


creatable_dir = _path_type(lambda text: validation.creatable_dir(text, "folder"), "creatable_dir")
writable_file = _path_type(lambda text: validation.writable_file(text, "file"), "writable_file")
existing_file = _path_type(_existing_file, "existing_file")
