"""The study beside the paper's tables, under the defaults and under each alternative reading.

:func:`alternative_readings` lists the readings the project documents
(``docs/readings.md``), each as a change of one :class:`pdsc.experiments.config.StudyConfig`
field, plus two diagnostics (a plant without gravity, one without friction) that
no reading proposes but that show where the error budget comes from.
:func:`reproduce` runs the study under the defaults and under each of them
(:func:`pdsc.experiments.study.run_study`, in parallel over local processes) and writes:

- ``comparison.csv``: contour,controller,paper_mean,paper_sd,ours_mean,ours_sd,ratio
  (metres; ratio = ours_mean / paper_mean), the 16 cases under the defaults;
- ``sensitivity.csv``: for each reading the 16 contour-error statistics, and the
  ratio of each mean to the default's;
- ``summary.csv``: every statistic of the default study (as ``pdsc study`` writes it);
- ``claims.csv``: each claim of :data:`pdsc.paper.claims.CLAIMS` checked on ``summary.csv``;
- ``metadata.json``: versions, the readings of every study, wall times.

:func:`pdsc.paper.report.write_report` then builds ``report.md`` and ``report.html``
from these files alone.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pdsc.errors import PdscError
from pdsc.model.friction import NoFriction
from pdsc.paper.claims import CLAIMS, check_claims, contour_error_table
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.outputs import versions, write_summary
from pdsc.experiments.study import run_study
from pdsc.experiments.workers.pool import worker_pool
from pdsc.util.files import atomic_write, write_json
from pdsc.util.folder import OutputFolder

__all__ = [
    "COMPARISON_COLUMNS",
    "SENSITIVITY_COLUMNS",
    "Reading",
    "alternative_readings",
    "select_readings",
    "StudyRun",
    "run_one",
    "write_comparison",
    "write_sensitivity",
    "read_summary",
    "write_claims",
    "reproduce",
]

COMPARISON_COLUMNS = ["contour", "controller", "paper_mean", "paper_sd", "ours_mean", "ours_sd", "ratio"]
SENSITIVITY_COLUMNS = ["reading", "kind", "point", "setting", "contour", "controller", "mean_m", "sd_m", "max_m",
                       "default_mean_m", "ratio", "status"]


@dataclass(frozen=True)
class Reading:
    """One alternative to the default study: a name, what it changes, and the changed config.

    Attributes
    ----------
    key : str
        Short unique name (``"v_min=0.01"``), used on the command line and in the files.
    point : str
        The open point of the paper it reads differently.
    setting : str
        The alternative, in words (the default's value in parentheses).
    kind : {"reading", "diagnostic"}
        A diagnostic is no reading of the paper (gravity or friction removed).
    config : StudyConfig
    """

    key: str
    point: str
    setting: str
    kind: str
    config: StudyConfig


def alternative_readings(base: StudyConfig = StudyConfig(), v_mins=(0.01, 0.02, 0.1, 0.2),
                         margins=(1e-4, 1e-3), smoothings=(1e-4, 1e-2), blends=(0.02,)) -> tuple:
    """The documented alternatives to ``base``, one field changed each.

    The elbow branch is switched with the paper's own placement (``placement="given"``):
    the automatic search would move and shrink a contour until the other branch
    passes its checks, which would not be the paper's set-up. Values equal to the
    default's are left out of the sweeps.
    """
    f, floor = base.friction, base.floor
    other_psc = "integral" if base.psc_coupling == "proportional" else "proportional"
    other_sampling = "time" if base.pd_sampling == "master" else "master"
    out = [
        Reading("elbow", "elbow branch of the IK", f"q2 {'<=' if base.ik.elbow > 0 else '>='} 0, the paper's placement",
                "reading", replace(base, ik=replace(base.ik, elbow=-base.ik.elbow), placement="given")),
        Reading(f"psc={other_psc}", "PSC coupling", f"{other_psc} (default {base.psc_coupling})", "reading",
                replace(base, psc_coupling=other_psc)),
        Reading(f"sampling={other_sampling}", "sampling of the position-domain statistics",
                f"{other_sampling} (default {base.pd_sampling})", "reading", replace(base, pd_sampling=other_sampling)),
    ]
    out += [Reading(f"v_min={v:g}", "floor v_min of the master's rate", f"{v:g} rad/s (default {floor.v_min:g})",
                    "reading", replace(base, floor=replace(floor, v_min=v))) for v in v_mins if v != floor.v_min]
    out += [Reading(f"margin={m:g}", "lookup band beyond a segment's range", f"{m:g} rad (default {base.lookup_margin:g})",
                    "reading", replace(base, lookup_margin=m)) for m in margins if m != base.lookup_margin]
    out += [Reading(f"blend={b:g}", "lookup's switch at a master reversal",
                    f"blended over {b:g} s (default {base.reversal_blend:g} s: at the instant)", "reading",
                    replace(base, reversal_blend=b)) for b in blends if b != base.reversal_blend]
    if not isinstance(f, NoFriction):
        out += [Reading(f"v_smooth={v:g}", "friction sign smoothing", f"tanh(qd / {v:g}) (default {f.v_smooth:g})",
                        "reading", replace(base, friction=replace(f, v_smooth=v)))
                for v in smoothings if v != f.v_smooth]
        other_form = "multiplier" if f.stribeck_form == "velocity" else "velocity"
        out.append(Reading(f"f_t={other_form}", "f_t of Eq. (42)", f"f_t as a {other_form} (default {f.stribeck_form})",
                           "reading", replace(base, friction=replace(f, stribeck_form=other_form))))
    out.append(Reading("merge=off" if base.merge_segments else "merge=on", "merging of same-direction segments",
                       "not merged" if base.merge_segments else "merged", "reading",
                       replace(base, merge_segments=not base.merge_segments)))
    out.append(Reading("gravity=off", "diagnostic: gravity", "plant without gravity", "diagnostic",
                       replace(base, gravity=False)))
    if not isinstance(f, NoFriction):
        out.append(Reading("friction=off", "diagnostic: friction", "plant without friction", "diagnostic",
                           replace(base, friction=NoFriction())))
    return tuple(out)


def select_readings(readings, keys) -> tuple:
    """The readings named in ``keys`` (all with ``keys=None``); an unknown key is an error naming the choices."""
    if keys is None:
        return tuple(readings)
    known = {r.key: r for r in readings}
    bad = [k for k in keys if k not in known]
    if bad:
        raise PdscError(f"unknown reading {bad[0]!r}; choose from {', '.join(known)}")
    return tuple(known[k] for k in keys)


@dataclass
class StudyRun:
    """The cases of one study: ``cases[(contour, controller)] = (mean, sd, max, status)``, and its full results."""

    key: str
    cases: dict
    results: list
    wall_time: float
    readings: dict


def _case_stats(case):
    if case.error is not None or case.metrics is None:
        return (np.nan, np.nan, np.nan, f"diverged: {case.error}")
    ce = case.metrics.contour_error
    return (float(ce.mean[0]), float(ce.sd[0]), float(ce.max[0]), "ok")


def run_one(key, config: StudyConfig, callback=None, executor=None) -> StudyRun:
    """One study; a contour that cannot be set up (e.g. a reversing master) is recorded, not raised.

    ``callback(case)`` is called after each run (and once per case of a contour that failed);
    ``executor`` is handed to :func:`pdsc.experiments.study.run_study`.
    """
    t0 = time.perf_counter()
    cases, results = {}, []
    step = (lambda done, total, case: callback(case)) if callback else None
    skipped = {}
    try:
        results = run_study(config, step, stability=False, executor=executor)
        skipped.update(getattr(results, "skipped", {}))
    except PdscError:
        # Study by study failed; contour by contour, to keep what can run and say why the rest cannot.
        for contour in config.contours:
            try:
                part = run_study(replace(config, contours=(contour,)), step, stability=False, executor=executor)
            except PdscError as exc:
                for k in config.controllers:
                    cases[(contour, k)] = (np.nan, np.nan, np.nan, f"not run: {exc}")
                    if callback:
                        callback(None)
                continue
            results.extend(part)
            skipped.update(getattr(part, "skipped", {}))
    for case in results:
        cases[(case.contour, case.controller)] = _case_stats(case)
    # Contours the study skipped (no placement fits them) are recorded with the reason.
    for name, exc in skipped.items():
        for k in config.controllers:
            cases[(name, k)] = (np.nan, np.nan, np.nan, f"not run: {exc}")
            if callback:
                callback(None)
    order = [(c if isinstance(c, str) else c.name, k) for c in config.contours for k in config.controllers]
    cases = {pair: cases[pair] for pair in order}
    return StudyRun(key, cases, results, time.perf_counter() - t0, config.readings())


def _fmt(v):
    return "" if not np.isfinite(v) else f"{v:.9e}"


def write_comparison(default: StudyRun, path) -> list:
    """``comparison.csv`` (paper's values as shipped, ours to 10 digits); returns its rows."""
    rows = []
    for p in contour_error_table():
        mean, sd, _, _ = default.cases.get((p["contour"], p["controller"]), (np.nan,) * 4)
        rows.append([p["contour"], p["controller"], repr(p["mean_m"]), repr(p["sd_m"]), _fmt(mean), _fmt(sd),
                     _fmt(mean / p["mean_m"])])
    with atomic_write(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COMPARISON_COLUMNS)
        w.writerows(rows)
    return rows


def write_sensitivity(default: StudyRun, runs, readings, path):
    """``sensitivity.csv``: one row per reading and case, with the ratio of its mean to the default's."""
    by_key = {r.key: r for r in readings}
    with atomic_write(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SENSITIVITY_COLUMNS)
        for run in runs:
            reading = by_key[run.key]
            for (contour, controller), (mean, sd, mx, status) in run.cases.items():
                ref = default.cases.get((contour, controller), (np.nan,) * 4)[0]
                w.writerow([run.key, reading.kind, reading.point, reading.setting, contour, controller, _fmt(mean),
                            _fmt(sd), _fmt(mx), _fmt(ref), _fmt(mean / ref), status])


def read_summary(path) -> dict:
    """``summary.csv`` as {(contour, controller, quantity, joint): (mean, sd, max)}."""
    with open(path, newline="") as f:
        return {(r["contour"], r["controller"], r["quantity"], r["joint"]): (float(r["mean"]), float(r["sd"]),
                                                                               float(r["max"]))
                for r in csv.DictReader(f)}


def write_claims(summary_path, path) -> list:
    """``claims.csv``: every claim of :data:`pdsc.paper.claims.CLAIMS` checked on ``summary.csv``."""
    checks = check_claims(read_summary(summary_path), CLAIMS)
    rows = [c.row() for c in checks]
    columns = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_write(path, "w", newline="") as f:
        w = csv.DictWriter(f, columns, restval="")
        w.writeheader()
        w.writerows(rows)
    return checks


def reproduce(out_dir="results/reproduce", base: StudyConfig = StudyConfig(jobs=2), readings=None, progress=None,
              command=None, report=True, folder=None) -> Path:
    """Run the default study and every reading's, write the files (module docstring) and the report.

    Parameters
    ----------
    out_dir : path
    base : StudyConfig
        The defaults (its ``jobs`` workers run each study; its ``t_end`` shortens every run).
    readings : sequence of Reading, optional
        Default: :func:`alternative_readings` of ``base``.
    progress : pdsc.util.progress.Progress, optional
        Advanced by one per run (``(1 + len(readings)) * 16`` runs in all).
    command : str, optional
        The command line, for metadata and the report.
    report : bool
        Also write ``report.md``, ``report.html`` and ``figures/`` (:mod:`pdsc.paper.report`).
    folder : pdsc.util.folder.OutputFolder, optional
        The folder of ``out_dir``, entered (locked) by the caller; default: entered here.
        Each file is written whole or not at all, and an earlier reproduction's files that
        this one does not write again are removed.
    """
    if folder is not None:
        return _reproduce(folder, base, readings, progress, command, report)
    with OutputFolder(out_dir, "pdsc reproduce") as own:
        return _reproduce(own, base, readings, progress, command, report)


def _reproduce(folder, base, readings, progress, command, report) -> Path:
    """:func:`reproduce` into the :class:`~pdsc.util.folder.OutputFolder` ``folder`` (locked)."""
    out = folder.root
    readings = alternative_readings(base) if readings is None else tuple(readings)
    t0 = time.perf_counter()

    def callback(key):
        def step(case):
            if progress is not None:
                progress.update(1, postfix=f"{key}: {case.contour} {case.controller}" if case else key)
                if case is not None and case.error:
                    progress.write(f"{key}, {case.contour} {case.controller}: DIVERGED: {case.error}")
        return step

    pool = worker_pool(base.jobs) if base.jobs > 1 else None
    try:
        default = run_one("default", base, callback("default"), pool)
        runs = [run_one(r.key, r.config, callback(r.key), pool) for r in readings]
    finally:
        if pool is not None:
            pool.shutdown()
    if any(status != "ok" for *_, status in default.cases.values()):
        bad = [f"{c} {k}: {s}" for (c, k), (*_, s) in default.cases.items() if s != "ok"]
        raise PdscError("the default study did not finish: " + "; ".join(bad))
    write_summary(default.results, folder.path("summary.csv"))
    write_comparison(default, folder.path("comparison.csv"))
    write_claims(out / "summary.csv", folder.path("claims.csv"))
    write_sensitivity(default, runs, readings, folder.path("sensitivity.csv"))
    meta = {
        "command": command,
        "paper": "Ouyang & Pano (2014), Tables 4, 5, 7, 8 (pdsc/paper/data/paper_contour_error.csv)",
        "versions": versions(),
        "default": {"readings": default.readings, "wall_time_s": round(default.wall_time, 2)},
        "alternatives": [{"key": r.key, "kind": r.kind, "point": r.point, "setting": r.setting,
                          "readings": run.readings, "wall_time_s": round(run.wall_time, 2)}
                         for r, run in zip(readings, runs)],
        "wall_time_s": round(time.perf_counter() - t0, 2),
    }
    write_json(folder.path("metadata.json"), meta, indent=2, default=str)
    if report:
        from pdsc.paper.report import write_report
        write_report(out, folder)
    return out
