"""The registry table: every named arm, where the paper's contours fit it, and how the controllers do.

:func:`registry_table` runs a study (:func:`pdsc.experiments.study.run_study`, so the same
placement, gains and closed loop as ``pdsc study --arm NAME``) on each arm of
:data:`pdsc.model.robot.REGISTRY` and gathers, per arm, its joints, master and task,
which contours place and at what scale, the range of the gains' Kp, and each
controller's mean contour error on each placed contour. ``pdsc arms`` prints it
as the Markdown tables of ``docs/results.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from pdsc.motion.contours import PAPER_CONTOURS
from pdsc.control.laws import CONTROLLERS
from pdsc.model.robot import REGISTRY
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.study import run_study

__all__ = ["ArmRow", "RegistryTable", "arm_row", "summarize", "registry_table"]


@dataclass(frozen=True)
class ArmRow:
    """One arm of the table.

    Attributes
    ----------
    arm : str
        Registry name.
    joints : int
        Its joints (velocities).
    master : str
        The master joint's name.
    task : str
        The task kind of the automatic placement.
    scales : dict
        Contour -> scale of its placement, or None if no placement fits.
    skipped : dict
        Contour -> for the contours not placed, the check that stopped the candidate that
        came closest (``closest`` of :class:`pdsc.errors.PlacementError`).
    gain_source : str
        ``"paper"`` or ``"rule"`` (:mod:`pdsc.control.gain_rule`).
    kp_range : tuple
        Smallest and largest Kp over the joints and the placed contours (N m/rad), or None.
    contour_error : dict
        (contour, controller) -> mean contour error (m), NaN if the run diverged.
    diverged : dict
        (contour, controller) -> the error of each run that diverged or stalled.
    """

    arm: str
    joints: int
    master: str
    task: str
    scales: dict
    skipped: dict = field(default_factory=dict)
    gain_source: str = ""
    kp_range: tuple | None = None
    contour_error: dict = field(default_factory=dict)
    diverged: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RegistryTable:
    """:func:`registry_table`'s result: one :class:`ArmRow` per arm, and the settings it ran with."""

    rows: tuple
    contours: tuple
    controllers: tuple
    t_end: float | None

    def to_frame(self):
        """A pandas DataFrame, one row per (arm, contour)."""
        import pandas as pd
        recs = []
        for r in self.rows:
            for c in self.contours:
                rec = {"arm": r.arm, "joints": r.joints, "master": r.master, "task": r.task, "contour": c,
                       "scale": r.scales.get(c), "gain_source": r.gain_source,
                       "kp_min": r.kp_range[0] if r.kp_range else None,
                       "kp_max": r.kp_range[1] if r.kp_range else None}
                rec.update({f"contour_error_{k}": r.contour_error.get((c, k)) for k in self.controllers})
                recs.append(rec)
        return pd.DataFrame(recs)

    def to_markdown(self) -> str:
        """Two Markdown tables: the arms (placement scale per contour, gains) and the mean contour errors (mm)."""
        head = ["arm", "joints", "master", "task"] + list(self.contours) + ["Kp (N m/rad)"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.rows:
            cells = [r.arm, str(r.joints), f"`{r.master}`", r.task]
            cells += [f"{r.scales[c]:.3g}" if r.scales.get(c) is not None else "no" for c in self.contours]
            kp = f"{r.kp_range[0]:.3g} .. {r.kp_range[1]:.3g} ({r.gain_source})" if r.kp_range else "-"
            lines.append("| " + " | ".join(cells + [kp]) + " |")
        span = "whole contours" if self.t_end is None else f"the first {self.t_end:g} s of each run"
        lines += ["", f"Mean contour error in mm ({span}; \"diverged\" where a run did not finish):", ""]
        head = ["arm", "contour", "scale"] + list(self.controllers)
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.rows:
            for c in self.contours:
                if r.scales.get(c) is None:
                    continue
                errs = ["diverged" if (c, k) in r.diverged else f"{r.contour_error[(c, k)] * 1e3:.4f}"
                        for k in self.controllers]
                lines.append("| " + " | ".join([r.arm, c, f"{r.scales[c]:.3g}"] + errs) + " |")
        lines += ["", "Contours not placed, and the check that stopped the closest candidate:", ""]
        lines += [f"- {r.arm} {c}: {reason}" for r in self.rows for c, reason in r.skipped.items()]
        return "\n".join(lines)


def arm_row(arm: str, config: StudyConfig = StudyConfig(), progress=None) -> ArmRow:
    """Run ``config``'s study on registry arm ``arm`` and sum it up as an :class:`ArmRow`."""
    cfg = replace(config, urdf=arm)
    return summarize(cfg, run_study(cfg, progress, stability=False))


def summarize(config: StudyConfig, results) -> ArmRow:
    """The :class:`ArmRow` of a study's results (:func:`pdsc.experiments.study.run_study` on ``config``)."""
    robot = config.load_robot()
    scales = {c: None for c in config.contours}
    kps, source = [], ""
    errors, diverged = {}, {}
    for case in results:
        scales[case.contour] = case.placement.scale
        kps.extend(case.gains.Kp)
        source = case.gain_info["source"]
        if case.error or case.metrics is None:
            diverged[(case.contour, case.controller)] = case.error
            errors[(case.contour, case.controller)] = float("nan")
        else:
            errors[(case.contour, case.controller)] = float(case.metrics.contour_error.mean[0])
    # The check that stopped the candidate that got furthest says more than the most frequent one
    # (which is often "beyond the reach", from the largest scales).
    skipped = {c: (exc.closest or exc.failures)[0]["reason"] for c, exc in results.skipped.items()}
    return ArmRow(config.urdf, robot.nv, robot.joint_names[robot.master], config.task_kind_for(robot), scales,
                  skipped, source, (float(np.min(kps)), float(np.max(kps))) if kps else None, errors, diverged)


def registry_table(arms=None, contours=tuple(PAPER_CONTOURS), controllers=CONTROLLERS, t_end=None,
                   config: StudyConfig = StudyConfig(), progress=None) -> RegistryTable:
    """:class:`ArmRow` of every arm of ``arms`` (default: all of :data:`pdsc.model.robot.REGISTRY`).

    Parameters
    ----------
    arms : sequence of str, optional
    contours, controllers : sequences of names
    t_end : float, optional
        Cut every run at this time (a quick table).
    config : StudyConfig
        Every other setting of the studies (solver, readings, placement search, jobs, ...).
    progress : callable, optional
        ``progress(arm, done, total, case)`` after each run.
    """
    arms = tuple(REGISTRY) if arms is None else tuple(arms)
    cfg = replace(config, contours=tuple(contours), controllers=tuple(controllers), t_end=t_end)
    rows = []
    for arm in arms:
        report = (lambda done, total, case, arm=arm: progress(arm, done, total, case)) if progress else None
        rows.append(arm_row(arm, cfg, report))
    return RegistryTable(tuple(rows), tuple(contours), tuple(controllers), t_end)
