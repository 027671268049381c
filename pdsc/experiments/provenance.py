"""Where a study's results came from, for ``metadata.json``: the arm, the call, the code.

:func:`provenance` records the arm's URDF (absolute path and SHA-256 of its bytes) or,
for a model given in Python, the SHA-256 of its serialization; the command line or the
Python call that ran the study; pdsc's version; and, when pdsc runs from a git checkout,
its commit and whether the work tree had changes.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

__all__ = ["arm_provenance", "code_provenance", "provenance", "command_line"]

_CHECKOUT = Path(__file__).resolve().parents[2]


def arm_provenance(robot) -> dict:
    """The arm: name, source, URDF path and SHA-256 (when it came from a file), locked joints, model hash."""
    from pdsc.model.robot import model_text
    from pdsc.util.files import file_digests
    source = Path(robot.source)
    is_file = source.is_file()
    return {"name": robot.name, "source": robot.source,
            "urdf": str(source.resolve()) if is_file else None,
            "urdf_sha256": file_digests({"urdf": source})["urdf"]["sha256"] if is_file else None,
            "model_sha256": hashlib.sha256(model_text(robot.model).encode()).hexdigest(),
            "locked_joints": list(robot.locked_joints), "nv": robot.nv, "joint_names": robot.joint_names,
            "ee_frame": robot.ee_frame, "master": robot.joint_names[robot.master]}


def _git(*args):
    try:
        out = subprocess.run(["git", "-C", str(_CHECKOUT), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def code_provenance() -> dict:
    """pdsc's version, and its git commit (and whether the tree had changes) when run from a checkout."""
    import importlib.metadata
    try:
        version = importlib.metadata.version("pdsc")
    except importlib.metadata.PackageNotFoundError:
        version = None
    commit = _git("rev-parse", "HEAD") if (_CHECKOUT / ".git").exists() else None
    dirty = None
    if commit is not None:
        status = _git("status", "--porcelain", "--untracked-files=no")
        dirty = None if status is None else bool(status)
    return {"pdsc_version": version, "git_commit": commit, "git_dirty": dirty}


def command_line() -> dict:
    """The command line of this process (``pdsc ...``)."""
    return {"command_line": [Path(sys.argv[0]).name, *sys.argv[1:]]}


def provenance(robot, call: dict) -> dict:
    """``{"arm": ..., "call": call, "code": ...}`` for ``metadata.json``.

    Parameters
    ----------
    robot : pdsc.model.robot.Robot
    call : dict
        ``{"command_line": [...]}`` (:func:`command_line`) or ``{"api_call": "pdsc.compare(...)"}``.
    """
    return {"arm": arm_provenance(robot), "call": call, "code": code_provenance()}
