"""The results of a sweep as tables and figures.

One tidy table (``results.csv``, and ``results.parquet`` when pyarrow is installed):
one row per run and error quantity/joint, as in
:meth:`pdsc.sim.metrics.RunMetrics.rows`, with every run parameter as a column, plus
``status``, ``error`` and ``wall_time``; and per-group summaries (``summary.md``,
``figures/``): the contour error against each varied level, one line per controller.
"""

from __future__ import annotations

import importlib.util
import json
from dataclasses import fields
from pathlib import Path

import numpy as np

from pdsc.control.laws import CONTROLLERS
from pdsc.experiments.sweep.spec import RunParams, SweepSpec
from pdsc.experiments.sweep.store import ResultStore
from pdsc.util.files import atomic_write

__all__ = ["RESULT_COLUMNS", "results_frame", "write_table", "group_summary", "summary_markdown",
           "summary_figures"]


RESULT_COLUMNS = ["key", "status", "error", "wall_time", "t_simulated", "worker", "quantity", "joint", "mean", "sd",
                  "max"]


def results_frame(spec: SweepSpec, store: ResultStore, stored=None):
    """The tidy table of every stored run of ``spec``, in spec order.

    One row per run and error quantity/joint (a run without metrics has one row
    with empty quantity); parameter columns first. A per-joint parameter given as
    a list is a JSON string in its column. ``stored``: records just written to
    ``store``, by key, taken as they are instead of read back.
    """
    import pandas as pd
    names = RunParams.names()
    rows = []
    stored = stored or {}
    for params in spec.runs:
        rec = stored.get(params.key) or store.load(params.key)
        if rec is None:
            continue
        pvals = [json.dumps(list(v)) if isinstance(v, (list, tuple)) else v for v in
                 (rec["params"][n] for n in names)]
        meta = [rec["key"], rec["status"], rec["error"], rec["wall_time"], rec["t_simulated"], rec["worker"]]
        for q, j, mean, sd, mx in rec["rows"] or [[None, None, np.nan, np.nan, np.nan]]:
            rows.append(pvals + meta + [q, j, mean, sd, mx])
    frame = pd.DataFrame(rows, columns=names + RESULT_COLUMNS)
    frame["joint"] = frame["joint"].astype("Int64")
    for n in (f.name for f in fields(RunParams) if f.metadata["kind"].startswith("vec")):
        # A column holding lists somewhere holds JSON text everywhere (one type per column, for Parquet);
        # only a per-joint parameter can hold a list.
        if frame[n].map(lambda v: isinstance(v, str) and v.startswith("[")).any():
            frame[n] = frame[n].map(lambda v: v if isinstance(v, str) or v is None else json.dumps(v))
    return frame


def write_table(frame, out_dir) -> list:
    """``results.csv`` and, if pyarrow is installed, ``results.parquet``, each written whole or
    not at all; returns the paths written."""
    out = Path(out_dir)
    paths = [out / "results.csv"]
    with atomic_write(paths[0], "w", newline="") as fh:
        frame.to_csv(fh, index=False)
    if importlib.util.find_spec("pyarrow") is None:
        return paths
    with atomic_write(out / "results.parquet", "wb") as fh:
        frame.to_parquet(fh, index=False)
    paths.append(out / "results.parquet")
    return paths


def group_summary(spec: SweepSpec, frame, group: str, quantity="contour_error"):
    """Mean of ``quantity`` (mean over the run) per level of the group's varied axis and controller.

    Returns a DataFrame indexed by (contour, level) with one column per
    controller; levels averaged over seeds (and over any other varied axis of the
    group) unless the seed is the group's only axis. A failed run's cell is NaN.
    ``frame.attrs["axis"]`` names the axis.
    """
    axes, keys = spec.groups[group]
    # A group varying only the seed shows one row per seed: the spread a noise realisation makes.
    axis = next((a for a in axes if a not in ("controller", "contour", "seed")), "seed" if "seed" in axes else None)
    sel = frame[frame["key"].isin(keys) & (frame["quantity"] == quantity)].copy()
    sel.loc[sel["status"] != "ok", "mean"] = np.nan
    by = ["contour"] + ([axis] if axis else [])
    table = sel.groupby(by + ["controller"], dropna=False)["mean"].mean().unstack("controller")
    table = table[[c for c in CONTROLLERS if c in table.columns]]
    table.attrs["axis"] = axis
    return table


def summary_markdown(spec: SweepSpec, frame) -> str:
    """Per group and contour, a Markdown table of the mean contour error (mm) per level and controller."""
    out = [f"# Sweep {spec.name}: mean contour error (mm)\n"]
    for group in spec.groups:
        table = group_summary(spec, frame, group)
        if table.empty:
            continue
        axis = table.attrs["axis"]
        for contour in table.index.get_level_values("contour").unique():
            sub = table.xs(contour, level="contour") if axis else table.loc[[contour]]
            out.append(f"## {group}: {contour}" + (f", against {axis}" if axis else "") + "\n")
            head = f"| {axis or 'contour'} | " + " | ".join(sub.columns) + " |"
            out += [head, "|" + "---|" * (len(sub.columns) + 1)]
            for level, row in sub.iterrows():
                cells = " | ".join("failed" if not np.isfinite(v) else f"{v * 1e3:.4f}" for v in row.values)
                out.append(f"| {level:g} | {cells} |" if isinstance(level, float) else f"| {level} | {cells} |")
            out.append("")
    n_bad = frame.drop_duplicates("key")["status"].ne("ok").sum()
    if n_bad:
        out.append(f"{n_bad} run(s) did not finish ok; see the status and error columns of results.csv.\n")
    return "\n".join(out)


def summary_figures(spec: SweepSpec, frame, out_dir) -> list:
    """Contour error against each group's varied level, one line per controller; one PNG per group and contour."""
    from pdsc.plotting import COLORS, _figure
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for group in spec.groups:
        table = group_summary(spec, frame, group)
        axis = table.attrs["axis"]
        if table.empty or axis is None or not np.issubdtype(frame[axis].dtype, np.number):
            continue
        for contour in table.index.get_level_values("contour").unique():
            sub = table.xs(contour, level="contour")
            fig = _figure(figsize=(6, 4))
            ax = fig.subplots()
            for ctrl in sub.columns:
                ax.plot(sub.index, sub[ctrl] * 1e3, "o-", color=COLORS.get(ctrl), label=ctrl)
            x = np.asarray(sub.index, dtype=float)
            positive = x[x > 0]
            if len(positive) and x.min() >= 0 and x.max() / positive.min() >= 100:
                ax.set_xscale("symlog", linthresh=positive.min())
            unit = dict((f.name, f.metadata["unit"]) for f in fields(RunParams)).get(axis, "")
            ax.set_xlabel(f"{axis} [{unit}]" if unit else axis)
            ax.set_ylabel("mean contour error [mm]")
            ax.set_title(f"{spec.name}/{group}: {contour}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            fig.tight_layout()
            path = out / f"{group}_{contour}_{axis}.png"
            with atomic_write(path, "wb") as fh:
                fig.savefig(fh, format="png", dpi=110)
            written.append(path)
    return written
