"""Pareto tunings (``pdsc tune --pareto``): the front of contour error against RMS joint torque.

A tuning with ``Objective(kind="pareto")`` (:func:`pdsc.experiments.tune.search.tune`)
minimises two objectives over its contours: the mean contour error (the mean over
the contours of each run's mean) and the RMS joint torque (over every logged
sample of every joint of every run), under the constraints of any tuning (no
divergence, the lag limit, the torque limit; by default, on the command line,
the URDF's effort limits, :func:`effort_limits`). :class:`ParetoFront` is its
non-dominated feasible trials (:mod:`pdsc.experiments.tune.pareto`), written as

- ``pareto.csv``: one row per front trial, :data:`FRONT_COLUMNS` then the gains;
- ``gains.json``: the tuned-gains file of :mod:`pdsc.experiments.tune.files`, whose
  entry has the whole ``front`` beside ``best`` (the front's lowest error), so that
  ``pdsc study --gain-source tuned:FILE#trial=N`` or ``tuned:FILE#max_torque_rms=X`` runs
  any point of it;
- ``figures/front.png``: the front over the other feasible trials.

:func:`compare_fronts` and :func:`comparison_figures` put the fronts of several
controllers (one per seed) side by side: hypervolume against one reference point
per contour kind and execution model, shared by all the controllers and seeds
(:func:`pdsc.experiments.tune.pareto.reference_point`), and the share of each
controller's front that another's dominates, each as mean and SD over the seeds.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdsc import plotting
from pdsc.control.laws import CONTROLLERS
from pdsc.experiments.tune.pareto import dominated_share, hypervolume, nondominated, reference_point
from pdsc.util.files import atomic_write

__all__ = ["FRONT_COLUMNS", "effort_limits", "ParetoFront", "write_front_csv", "compare_fronts",
           "comparison_figures"]

FRONT_COLUMNS = ("controller", "contour_kind", "execution", "trial", "contour_error_mean_m", "torque_rms_Nm",
                 "torque_peak_Nm")


def effort_limits(robot):
    """The URDF's effort limits of ``robot`` (N m per joint) as a torque limit, or None when it gives none.

    A joint whose limit is 0 or not finite (a URDF without ``effort``) is not limited.
    """
    lim = np.asarray(robot.model.effortLimit, dtype=float)[:robot.nv]
    if not np.any(np.isfinite(lim) & (lim > 0)):
        return None
    return tuple(float(x) if np.isfinite(x) and x > 0 else float("inf") for x in lim)


@dataclass
class ParetoFront:
    """The non-dominated feasible trials of a Pareto tuning.

    Attributes
    ----------
    result : pdsc.experiments.tune.search.TuneResult
    points : list of dict
        Per front trial, by increasing contour error: ``trial``, ``contour_error_mean_m``,
        ``torque_rms_Nm``, ``torque_peak_Nm``, ``gains`` (dict), ``v_min``, ``runs``.
    others : ndarray (m, 2)
        (contour error in m, RMS torque in N m) of every feasible trial.
    """

    result: object
    points: list
    others: np.ndarray

    @classmethod
    def from_result(cls, result) -> "ParetoFront":
        from optuna.trial import TrialState
        feasible = [t for t in result.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
                    if t.user_attrs.get("feasible")]
        values = np.array([[t.values[0] * 1e-3, t.values[1]] for t in feasible]).reshape(-1, 2)
        on_front = nondominated(values) if len(values) else np.zeros(0, bool)
        points = []
        for t, v, keep in zip(feasible, values, on_front):
            if keep:
                points.append({"trial": t.number, "contour_error_mean_m": float(v[0]), "torque_rms_Nm": float(v[1]),
                               "torque_peak_Nm": t.user_attrs["torque"]["peak"], "gains": t.user_attrs["gains"],
                               "v_min": t.params.get("v_min", result.start_v_min), "runs": t.user_attrs.get("runs")})
        points.sort(key=lambda p: (p["contour_error_mean_m"], p["torque_rms_Nm"], p["trial"]))
        return cls(result, points, values)

    @property
    def array(self) -> np.ndarray:
        """(n, 2): contour error (m) and RMS torque (N m) of the front's points."""
        return np.array([[p["contour_error_mean_m"], p["torque_rms_Nm"]] for p in self.points]).reshape(-1, 2)

    @property
    def kinds(self) -> str:
        return "+".join(self.result.entry()["kinds"])

    @property
    def execution(self) -> str:
        return self.result.settings["execution"]["name"]

    def rows(self, seed=None) -> list:
        """``pareto.csv``'s rows: :data:`FRONT_COLUMNS`, then Kp, Kd, B, Ks per joint and v_min."""
        rows = []
        for p in self.points:
            row = dict(zip(FRONT_COLUMNS, (self.result.controller, self.kinds, self.execution, p["trial"],
                                           p["contour_error_mean_m"], p["torque_rms_Nm"], p["torque_peak_Nm"])))
            if seed is not None:
                row["seed"] = seed
            for name in ("Kp", "Kd", "B", "Ks"):
                row.update({f"{name}{j + 1}": v for j, v in enumerate(p["gains"][name])})
            row["v_min"] = p["v_min"]
            rows.append(row)
        return rows

    def entry(self) -> dict:
        """The tuning's tuned-gains entry, with the front (``best``: its lowest-error point)."""
        entry = self.result.entry()
        front = [{"trial": p["trial"], "gains": p["gains"], "v_min": p["v_min"],
                  "value": p["contour_error_mean_m"] * 1e3, "contour_error_mean_m": p["contour_error_mean_m"],
                  "torque_rms_Nm": p["torque_rms_Nm"], "torque_peak_Nm": p["torque_peak_Nm"], "runs": p["runs"]}
                 for p in self.points]
        return {**entry, "best": front[0] if front else None, "front": front}

    def write(self, out, figures=True) -> list:
        """The tuning's files (:meth:`TuneResult.write`, without its one-objective figures), ``pareto.csv``,
        the gains file with the front and ``figures/front.png``; returns notes."""
        def extra(folder):
            write_front_csv(self.rows(), folder.path("pareto.csv"))
            if figures:
                s = self.result.settings
                plotting.pareto_figure({self.result.controller: self.array}, folder.path("figures/front.png"),
                                       f"{self.result.controller} on {'+'.join(s['contours'])}, {self.execution}: "
                                       f"{len(self.points)} of {len(self.others)} feasible trials on the front",
                                       others=self.others)
        return self.result.write(out, figures=False, entry=self.entry(), extra=extra)

    def summary(self) -> str:
        s = self.result.settings
        head = (f"{self.result.controller} on {', '.join(s['contours'])} ({self.execution}), Pareto front of "
                f"contour error and RMS torque, {s['sampler']} seed {s['seed']}: {self.result.n_trials} trials, "
                f"{len(self.others)} feasible, {len(self.points)} on the front")
        lines = [head] + [f"  trial {p['trial']:>4}: contour error {p['contour_error_mean_m'] * 1e3:.4g} mm, "
                          f"RMS torque {p['torque_rms_Nm']:.4g} N m, peak {p['torque_peak_Nm']:.4g} N m"
                          for p in self.points]
        return "\n".join(lines)


def write_front_csv(rows, path):
    """Rows of :meth:`ParetoFront.rows` (of one front or several) as CSV, columns in their first order."""
    fields = list(dict.fromkeys(k for r in rows for k in r)) or list(FRONT_COLUMNS)
    with atomic_write(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def _groups(fronts):
    """``fronts`` (list of ParetoFront with their seed, as (seed, front)) by (kinds, execution):
    {group: {controller: {seed: array}}}, controllers in :data:`CONTROLLERS` order."""
    out = {}
    for seed, f in fronts:
        out.setdefault((f.kinds, f.execution), {}).setdefault(f.result.controller, {})[seed] = f.array
    return {g: {c: by[c] for c in CONTROLLERS if c in by} for g, by in out.items()}


def _spread(values) -> str:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if not len(v):
        return "-"
    return f"{v.mean():.3f} ± {v.std(ddof=1):.3f}" if len(v) > 1 else f"{v[0]:.3f}"


def compare_fronts(fronts) -> str:
    """Markdown: per contour kind and execution model, each controller's hypervolume and the
    dominance shares between controllers, as mean ± SD over the seeds.

    Parameters
    ----------
    fronts : list of (seed, ParetoFront)

    Notes
    -----
    The hypervolume is divided by the area of the box from the origin to the
    reference point (so 1 would be a front at zero error and zero torque); the
    reference point is the worst error and the worst RMS torque over every front
    of the group (all controllers, all seeds), times 1.1. A dominance cell (row A,
    column B) is the share of A's front that B's front of the same seed dominates, over the
    seeds where A has a front (their number is given when some have none).
    """
    lines = []
    for (kinds, execution), by in _groups(fronts).items():
        seeds = sorted({s for per in by.values() for s in per})
        lines += [f"### {kinds} contours, {execution}", ""]
        if not any(len(a) for per in by.values() for a in per.values()):
            lines += [f"No controller has a feasible trial (seeds {', '.join(map(str, seeds))}).", ""]
            continue
        ref = reference_point([a for per in by.values() for a in per.values()])
        area = float(ref[0] * ref[1])
        lines += [
                  f"Reference point: contour error {ref[0] * 1e3:.4g} mm, RMS torque {ref[1]:.4g} N m; "
                  f"seeds {', '.join(map(str, seeds))}.", "",
                  "| controller | hypervolume (mean ± SD) | per seed | front points | lowest error (mm) |",
                  "|---|---|---|---|---|"]
        for c, per in by.items():
            hv = [hypervolume(per[s], ref) / area if len(per[s]) else 0.0 for s in seeds if s in per]
            low = min((a[:, 0].min() * 1e3 for a in per.values() if len(a)), default=None)
            lines.append(f"| {c} | {_spread(hv)} | {', '.join(f'{x:.3f}' for x in hv)} | "
                         f"{', '.join(str(len(per[s])) for s in seeds if s in per)} | "
                         f"{'no feasible trial' if low is None else f'{low:.4g}'} |")
        names = list(by)
        lines += ["", "Share of the row's front dominated by the column's front (mean ± SD over the seeds):", "",
                  "| front of \\ dominated by | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for a in names:
            cells = []
            for b in names:
                shares = [dominated_share(by[a][s], by[b][s]) for s in seeds if s in by[a] and s in by[b]]
                shares = [x for x in shares if np.isfinite(x)]  # a seed whose front of A is empty has no share
                note = f" ({len(shares)} of {len(seeds)} seeds)" if 0 < len(shares) < len(seeds) else ""
                cells.append("-" if a == b else _spread(shares) + note)
            lines.append(f"| {a} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def comparison_figures(fronts, out_dir) -> list:
    """One figure per contour kind and execution model with every controller's front: the front of
    all its seeds' points together, bold, and each seed's front faint. Returns the paths."""
    paths = []
    for (kinds, execution), by in _groups(fronts).items():
        union = {}
        for c, per in by.items():
            pts = np.vstack([a for a in per.values() if len(a)] or [np.zeros((0, 2))])
            union[c] = pts[nondominated(pts)] if len(pts) else pts
        path = Path(out_dir) / f"front_{kinds}_{execution}.png"
        plotting.pareto_figure(union, path, f"Pareto fronts, {kinds} contours, {execution} "
                                            f"(faint: each of {len(next(iter(by.values())))} seeds)",
                               seeds={c: list(per.values()) for c, per in by.items()})
        paths.append(path)
    return paths
