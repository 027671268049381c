"""Shared pieces of :mod:`pdsc.control.stability`: the readings, symmetric and skew parts, JSON helpers."""

from __future__ import annotations

import json

import numpy as np

from pdsc.errors import PdscError
from pdsc.util.files import write_text

__all__ = ["READINGS", "CONDITIONS", "SHARP", "SYMMETRIC_PART_NOTE"]

READINGS = ("derived", "printed")
CONDITIONS = ("C1", "C2", "C3", "C4", "C5")
SHARP = "sharp"
SYMMETRIC_PART_NOTE = ("Positive definiteness of the non-symmetric Kps(I+BT), Kds(I+BT) and A is checked "
                       "on their symmetric parts (x^T X x = x^T sym(X) x).")


def _sym(X):
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def _skw(X):
    return 0.5 * (X - np.swapaxes(X, -1, -2))


def _json_text(d, path=None) -> str:
    text = json.dumps(d, indent=1)
    if path is not None:
        write_text(path, text)
    return text


def _json_list(a):
    a = np.asarray(a, dtype=float)
    return [None if not np.isfinite(v) else float(v) for v in a.ravel()]


def _readonly(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _check_reading(reading):
    if reading not in READINGS:
        raise PdscError(f"unknown reading {reading!r} of the theorem; choose one of {', '.join(READINGS)}")


def _finite_or_none(v):
    return float(v) if np.isfinite(v) else None
