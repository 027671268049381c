"""The resumable storage of a tuning: its Optuna study in ``optuna.db`` (SQLite), opened new
or resumed (:func:`open_study`), and the storage's errors as one line naming the file
(:func:`storage_errors`).

A resumed tuning's settings must be the stored ones, unless its input files (the URDF,
with their SHA-256 in ``settings["inputs"]``) differ: then the stored trials, made on
other files, are dropped and the tuning starts again, with a warning.
"""

from __future__ import annotations

import contextlib
import warnings
from pathlib import Path

from pdsc.errors import PdscError, keyword

__all__ = ["open_study", "storage_errors"]


def _changed_inputs(stored, settings) -> str:
    """The input files of ``settings`` whose content differs from the ``stored`` settings'
    (none for settings stored without their inputs): ``"arm.urdf (urdf) changed ..."``, or ""."""
    before = stored.get("inputs")
    if before is None:
        return ""
    notes = [f"{now['path']} ({role}) changed since the tuning was stored (sha256 "
             f"{str((before.get(role) or {}).get('sha256'))[:12]} -> {now['sha256'][:12]})"
             for role, now in settings["inputs"].items() if (before.get(role) or {}).get("sha256") != now["sha256"]]
    return "; ".join(notes)


def _first_difference(a, b, path=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
            if d:
                return d
        return None
    return None if a == b else f"{path}: stored {a!r}, now {b!r}"


@contextlib.contextmanager
def storage_errors(path):
    """An error of the Optuna storage at ``path`` (not a database, damaged, full, locked) as one
    :class:`~pdsc.errors.PdscError` line naming the file."""
    import sqlalchemy.exc
    try:
        yield
    except sqlalchemy.exc.SQLAlchemyError as exc:
        cause = str(getattr(exc, "orig", None) or exc).splitlines()[0]
        raise PdscError(f"{path}: the tuning's Optuna storage cannot be used ({cause}); move it away to start "
                        "again, or choose another output folder") from None


def open_study(name, out, resume, settings, start_params, n_objectives=1):
    """The Optuna study ``name`` (``n_objectives`` minimised): new (its first trial the starting gains,
    ``start_params``), or the one stored in ``out/optuna.db`` when resuming, whose settings must be ``settings``."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = None
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        storage = f"sqlite:///{Path(out).resolve() / 'optuna.db'}"
    existing = ([s.study_name for s in optuna.get_all_study_summaries(storage)]
                if storage and (Path(out) / "optuna.db").exists() else [])
    if name in existing and not resume:
        raise PdscError(f"{Path(out) / 'optuna.db'} already holds the tuning {name!r}; pass "
                        f"{keyword('resume', True)} to continue it, or choose another output folder")
    study = optuna.create_study(study_name=name, storage=storage, directions=["minimize"] * n_objectives,
                                load_if_exists=True)
    if name in existing:
        stored = study.user_attrs.get("settings", {})
        inputs = _changed_inputs(stored, settings)
        diff = _first_difference({**stored, "inputs": None}, {**settings, "inputs": None})
        if diff and not inputs:
            raise PdscError(f"cannot resume {name!r} in {out}: its settings differ ({diff})")
        if inputs:
            # The stored trials ran on other input files (and what follows from them, such as the
            # starting gains of the rule, may differ too): they are dropped and the tuning starts again.
            warnings.warn(f"{inputs}: the tuning {name!r} starts again ({len(study.trials)} stored trial(s) "
                          "dropped)", stacklevel=3)
            optuna.delete_study(study_name=name, storage=storage)
            return open_study(name, out, False, settings, start_params, n_objectives)
    else:
        study.set_user_attr("settings", settings)
        study.enqueue_trial(start_params, user_attrs={"start": True})
    return study
