"""What a study writes and prints: ``summary.csv``, ``metadata.json``, ``stability.json``,
``runs/*.npz``, the figures, and the tables in the paper's layout."""

from __future__ import annotations

import csv
import os
import platform
from pathlib import Path

from pdsc import plotting
from pdsc.control.laws import gain_preset
from pdsc.experiments.case import case_stability, has_stability, prepare, save_run
from pdsc.experiments.config import StudyConfig
from pdsc.util.files import atomic_write, write_json
from pdsc.util.folder import OutputFolder

__all__ = ["summary_rows", "format_tables", "versions", "write_summary", "write_outputs", "metadata",
           "stability_section", "stability_entries"]


def summary_rows(results):
    rows = []
    for case in results:
        if case.metrics is not None:
            rows.extend(case.metrics.rows())
    return rows


def format_tables(results, joint_names=None) -> str:
    """One table per contour, like the paper's: contour error and joint errors per controller.

    ``joint_names``: the arm's joints (the URDF's names), heading the joint columns
    (default ``e1``, ``e2``, ...)."""
    out = []
    for contour in dict.fromkeys(c.contour for c in results):
        cases = [c for c in results if c.contour == contour and c.metrics is not None]
        if not cases:
            continue
        nv = cases[0].metrics.tracking_error.values.shape[1]
        names = list(joint_names) if joint_names is not None else [f"e{j + 1}" for j in range(nv)]
        width = max(8, *(len(c.controller) for c in cases))
        head = f"{'controller':<{width}} {'contour mean':>12} {'contour SD':>11} {'contour max':>11}"
        widths = [max(12, len(n) + 7) for n in names]
        head += "".join(f" {'|' + n + '| mean':>{w}}" for n, w in zip(names, widths))
        head += "  sync |eps| mean (joints)"
        lines = [f"\n{contour} (contour error in mm, joint errors in mrad)", head, "-" * len(head)]
        for c in cases:
            m = c.metrics
            ce = m.contour_error
            line = f"{c.controller:<{width}} {ce.mean[0] * 1e3:12.4f} {ce.sd[0] * 1e3:11.4f} {ce.max[0] * 1e3:11.4f}"
            line += "".join(f" {v * 1e3:{w}.4f}" for v, w in zip(m.tracking_error.mean, widths))
            line += "  " + ", ".join(f"{v * 1e3:.4f}" for v in m.sync_error.mean)
            line += f" ({','.join(str(j) for j in m.sync_error.joints)})"
            if c.error:
                line += "  [DIVERGED]"
            lines.append(line)
        out.append("\n".join(lines))
    return "\n".join(out)


def versions():
    """Versions of Python and of pdsc's main dependencies (for metadata)."""
    import importlib.metadata as md
    out = {"python": platform.python_version()}
    for pkg in ("pdsc", "pin", "numpy", "scipy", "example-robot-data", "matplotlib"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def write_summary(results, path) -> Path:
    """``summary.csv``: columns contour,controller,quantity,joint,mean,sd,max (SI units), written whole."""
    with atomic_write(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["contour", "controller", "quantity", "joint", "mean", "sd", "max"])
        for row in summary_rows(results):
            w.writerow(list(row[:4]) + [f"{v:.9e}" for v in row[4:]])
    return Path(path)


def write_outputs(config: StudyConfig, results, out_dir, figures=True, runs=True, folder=None, provenance=None,
                  robot=None) -> Path:
    """Write summary.csv, metadata.json, stability.json, runs/*.npz (unless ``runs`` is False:
    written by :func:`run_study`'s ``runs_dir``) and figures/*.png to ``out_dir``.

    Every file is written whole or not at all (:mod:`pdsc.util.files`). ``folder``: the
    :class:`~pdsc.util.folder.OutputFolder` of ``out_dir`` the caller holds, to record the
    files in; default: one entered here (the folder locked while it is written, and the
    files of an earlier study there that this one does not write again removed).
    ``provenance``: :func:`pdsc.experiments.provenance.provenance`, stored as
    ``metadata.json``'s ``"provenance"``. ``robot``: the arm, for the stability of runs
    that do not carry it (default loaded from ``config``).
    """
    if folder is None:
        with OutputFolder(out_dir, "pdsc study") as own:
            return write_outputs(config, results, out_dir, figures, runs, own, provenance, robot)
    out = Path(out_dir)
    write_summary(results, folder.path("summary.csv"))
    for case in results if runs else ():
        folder.record(save_run(case, out / "runs"))
    meta = metadata(config, results)
    if provenance is not None:
        meta["provenance"] = provenance
    write_json(folder.path("metadata.json"), meta, indent=2, default=str)
    if figures:
        with plotting.PngWriter(opener=atomic_write) as writer:
            folder.record(*plotting.study_figures(results, config, out / "figures", writer))
    stability_section(config, results, out, figures, folder, robot)
    return out


def metadata(config: StudyConfig, results) -> dict:
    """``metadata.json`` of a study: versions, readings, each run's status, placement and gains, the skipped contours."""
    return {
        "study": "Ouyang & Pano (2014), Sec. 5",
        "versions": versions(),
        "readings": config.readings(),
        "runs": [{"contour": c.contour, "controller": c.controller, "wall_time_s": round(c.wall_time, 3),
                  "status": c.simulation.status, "error": c.error, "solver_stats": c.simulation.stats,
                  "controller_description": c.description,
                  "metrics_sampling": c.metrics.sampling if c.metrics else None,
                  "placement": c.placement.to_dict() if c.placement else None,
                  "gain_derivation": c.gain_info} for c in results],
        # The presets (or the user's gains) when every run used them; the rule's are per run.
        "gains": ({kind: (config.gains or {}).get(kind, gain_preset(kind)).to_dict()
                   for kind in ("linear", "nonlinear")}
                  if all((c.gain_info or {"source": "paper"})["source"] in ("paper", "given") for c in results)
                  else "per run: runs[].gain_derivation"),
        "skipped": [exc.to_dict() for exc in getattr(results, "skipped", {}).values()],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }


def stability_section(config: StudyConfig, results, out_dir, figures=True, folder=None, robot=None) -> list:
    """``stability.json`` (and a figure per run): the theorem along each PDSC run; returns its entries.

    For each PDSC run: the conditions of Eq. (15) along the desired trajectory
    with the K = k I that :func:`pdsc.control.stability.suggest_K` picks, and along the
    run V (Eq. 28), dV/dq_m, rho and the ultimate bounds (Eq. 39) beside the
    measured errors (:func:`pdsc.control.stability.analyse_simulation`). A run analysed
    here keeps its analysis in ``case.stability``. ``folder``: the
    :class:`~pdsc.util.folder.OutputFolder` to record the files in.
    """
    out = Path(out_dir)
    entries = []
    with plotting.PngWriter(opener=atomic_write) as writer:
        for case in results:
            if not has_stability(case):
                continue
            if case.stability is None:
                case.stability = case_stability(config, case, prepare(config, case.geometry, robot,
                                                                      placement=case.placement))
            entries.append(case.stability["entry"])
            if figures:
                path = plotting.stability_figure(case, out / "figures", writer)
                if folder is not None:
                    folder.record(path)
    if entries:
        doc = {"theorem": "Ouyang & Pano (2014), Sec. 4, Eq. (15); forms checked: see pdsc.control.stability",
               "reading": "derived", "positive_definiteness": "checked on symmetric parts", "runs": entries}
        path = folder.path("stability.json") if folder is not None else out / "stability.json"
        write_json(path, doc, indent=1, default=str)
    return entries


def stability_entries(results) -> list:
    """The ``stability.json`` entries of the runs of ``results`` analysed so far (in ``case.stability``)."""
    return [case.stability["entry"] for case in results if has_stability(case) and case.stability is not None]
