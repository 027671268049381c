"""The public face of pdsc: load an arm, run a controller on a contour, run a study, check P1-P3.

Everything here is re-exported by :mod:`pdsc` (``pdsc.run``, ``pdsc.Study``, ...).
The functions choose the set-up as ``pdsc study`` does (:mod:`pdsc.experiments.study`): the
contour placed for the arm (:mod:`pdsc.motion.placement.search`; the paper's placement on the
paper's arm), the inverse-kinematics branch of :class:`pdsc.motion.trajectory.IKOptions`,
the paper's gains on the paper's arm and :mod:`pdsc.control.gain_rule`'s rule on any other.
Each choice can be replaced by a keyword:

``elbow``
    The elbow branch, +1 (q2 >= 0, the default) or -1.
``gains``
    A :class:`pdsc.control.laws.Gains` used as it is, or a dict of replacements
    ``{"Kp": ..., "Kd": ..., "Ks": ..., "B": ...}`` (one value, or one per joint)
    applied to the preset or rule (:func:`pdsc.control.gain_rule.override_gains`).
any field of :class:`pdsc.experiments.config.StudyConfig`
    ``t_end``, ``floor``, ``friction``, ``solver``, ``psc_coupling``, ``placement``,
    ``task``, ``task_kind``, ``placement_search``, ``gain_source``, ``gain_rule``,
    ``pd_sampling``, ``jobs``, ...

Results are objects, not tuples: :class:`Run` and :class:`Study` print readably,
show as tables in Jupyter, and have ``plot``, ``to_frame`` and (runs) ``show``.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from pdsc.control.laws import CONTROLLERS, Gains
from pdsc.errors import PdscError
from pdsc.plotting import MAGNIFICATION
from pdsc.util.progress import progress_bar, study_callback
from pdsc.model.robot import PLANAR_NAME, REGISTRY, Robot
from pdsc.model.robot import load_robot as _load_robot
from pdsc.experiments.case import prepare, run_case
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.outputs import format_tables, summary_rows, write_outputs
from pdsc.experiments.study import run_study
from pdsc.motion.trajectory import IKOptions

__all__ = ["load_robot", "run", "compare", "check", "Run", "Study"]

_ARM_FIELDS = ("contours", "controllers", "urdf", "ee_frame", "master")
_OPTIONS = tuple(sorted({f.name for f in fields(StudyConfig)} - set(_ARM_FIELDS)))
_GAIN_NAMES = ("Kp", "Kd", "Ks", "B")
_PLOTS = ("path", "contour_error", "tracking_error", "sync_error")


def load_robot(name_or_path=None, *, ee_frame=None, master=0) -> Robot:
    """An arm from a registry name or a URDF file (default: the paper's 3R arm).

    Parameters
    ----------
    name_or_path : str or Path, optional
        A registry name (``planar_3r``, ``ur5``, ``panda``, ... and ``planar_<N>r``
        for N = 2..10, see :data:`pdsc.model.robot.REGISTRY`) or the path of a URDF file.
    ee_frame : str, optional
        End-effector frame; default the registry's, else the chain's last body.
    master : int or str
        The master joint, an index (0-based) or a joint name; default the first.

    Returns
    -------
    pdsc.model.robot.Robot

    Examples
    --------
    >>> import pdsc
    >>> arm = pdsc.load_robot("planar_3r")
    >>> arm.nv, arm.joint_names[arm.master], arm.ee_frame
    (3, 'joint1', 'ee')
    """
    return _load_robot(None if name_or_path is None else str(name_or_path), ee_frame, master)


def _arm(arm) -> Robot:
    return arm if isinstance(arm, Robot) else load_robot(arm)


def _same_model(a: Robot, b: Robot) -> bool:
    ma, mb = a.model, b.model
    if a.joint_names != b.joint_names or ma.nv != mb.nv:
        return False
    return all(np.allclose(ma.inertias[j].toDynamicParameters(), mb.inertias[j].toDynamicParameters(), atol=1e-12)
               and np.allclose(ma.jointPlacements[j].homogeneous, mb.jointPlacements[j].homogeneous, atol=1e-12)
               for j in range(1, ma.njoints))


def _source(arm: Robot) -> str:
    """The name or path that loads ``arm`` again (for the config, its metadata and worker processes)."""
    candidates = []
    if arm.name in REGISTRY or PLANAR_NAME.fullmatch(arm.name or ""):
        candidates.append(arm.name)
    if Path(arm.source).is_file():
        candidates.append(arm.source)
    for candidate in candidates:
        if _same_model(_load_robot(candidate, arm.ee_frame, arm.master), arm):
            return candidate
    raise PdscError(f"{arm.name} (from {arm.source}) cannot be loaded again by name or path; load the arm with "
                    "pdsc.load_robot (a registry name or a URDF file) or write its URDF to a file first")


def _config(arm: Robot, contours, controllers, options) -> StudyConfig:
    options = dict(options)
    unknown = sorted(set(options) - set(_OPTIONS) - {"elbow"})
    if unknown:
        raise PdscError(f"unknown option(s) {', '.join(unknown)}; choose from elbow, {', '.join(_OPTIONS)}")
    if "elbow" in options:
        elbow = options.pop("elbow")
        if elbow not in (1, -1):
            raise PdscError(f"elbow must be +1 or -1, got {elbow!r}")
        options["ik"] = replace(options.get("ik", IKOptions()), elbow=elbow)
    gains = options.get("gains")
    if isinstance(gains, Gains):
        options["gains"] = {"linear": gains, "nonlinear": gains}
    elif isinstance(gains, dict) and gains and set(gains) <= set(_GAIN_NAMES):
        options["gain_overrides"] = {**(options.get("gain_overrides") or {}), **options.pop("gains")}
    elif gains is not None and not (isinstance(gains, dict) and set(gains) <= {"linear", "nonlinear"}):
        raise PdscError(f"gains must be a pdsc.control.laws.Gains or a dict with keys from {', '.join(_GAIN_NAMES)}, "
                        f"got {gains!r}")
    contours = tuple(contours)
    for c in contours:
        if not isinstance(c, str):
            raise PdscError(f"contours are named (zigzag, diamond, circle, epitrochoid), got {c!r}")
    return StudyConfig(contours=contours, controllers=tuple(controllers), urdf=_source(arm), ee_frame=arm.ee_frame,
                       master=arm.master, **options)


def run(arm=None, contour="zigzag", controller="PDSC", **options) -> Run:
    """One closed-loop run: ``controller`` tracking ``contour`` on ``arm``.

    Parameters
    ----------
    arm : Robot or str, optional
        An arm from :func:`load_robot`, or its registry name or URDF path; default
        the paper's 3R arm.
    contour : str
        ``"zigzag"``, ``"diamond"``, ``"circle"`` or ``"epitrochoid"``.
    controller : str
        ``"TDC-PD"``, ``"PSC"``, ``"PDC-PD"`` or ``"PDSC"``.
    **options
        ``elbow``, ``gains`` and the fields of :class:`pdsc.experiments.config.StudyConfig`
        (see :mod:`pdsc.api`); e.g. ``t_end=0.5`` cuts the run at 0.5 s.

    Returns
    -------
    Run
        A run that diverged is returned with its ``error`` and what was logged.

    Examples
    --------
    >>> import pdsc
    >>> arm = pdsc.load_robot("planar_3r")
    >>> r = pdsc.run(arm, "zigzag", "PDSC", t_end=0.2)
    >>> r.ok, r.controller, r.contour.name
    (True, 'PDSC', 'zigzag')
    >>> bool(0 < r.metrics.contour_error.mean[0] < 1e-3)   # metres
    True
    >>> r.gains.Kp                                         # the paper's gains on the paper's arm
    (9090.0, 8300.0, 6720.0)
    """
    arm = _arm(arm)
    if controller not in CONTROLLERS:
        raise PdscError(f"unknown controller {controller!r}; choose from {', '.join(CONTROLLERS)}")
    config = _config(arm, (contour,), (controller,), options)
    case = run_case(config, contour, controller, prepared=prepare(config, contour, robot=arm))
    return Run(case, arm, config)


def compare(arm=None, contours=None, controllers=None, *, progress=True, viewer=None, live=None, **options) -> Study:
    """The paper's study on ``arm``: every contour with every controller, side by side.

    (Named ``compare`` because ``pdsc.experiments.study`` is the module that does the work.)

    Parameters
    ----------
    arm : Robot or str, optional
        Default the paper's 3R arm.
    contours, controllers : sequences of str, optional
        Default all four of each.
    progress : bool
        A progress bar (terminal or notebook).
    viewer : pdsc.viz.MeshcatScene, optional
        Draw the runs into this scene while they are computed (serially), one group
        per contour (e.g. :func:`pdsc.viz.viewer_scene`).
    live : pdsc.viz.LiveDrawing, optional
        How often the live trace is redrawn, and real-time pacing.
    **options
        As for :func:`run`; ``jobs=2`` runs in two worker processes (from a script,
        call it under ``if __name__ == "__main__":``).

    Returns
    -------
    Study

    Examples
    --------
    >>> import pdsc
    >>> s = pdsc.compare("planar_3r", ["zigzag"], ["TDC-PD", "PDSC"], t_end=0.2, progress=False)
    >>> [r.controller for r in s.runs]
    ['TDC-PD', 'PDSC']
    >>> s["zigzag", "PDSC"].ok
    True
    >>> list(s.table().columns[:3])
    ['contour mean [mm]', 'contour SD [mm]', 'contour max [mm]']
    """
    arm = _arm(arm)
    base = StudyConfig()
    config = _config(arm, contours or base.contours, controllers or base.controllers, options)
    observers_for = None
    if viewer is not None:
        import io

        from pdsc.viz import LiveDrawing, study_observers
        _, observers_for = study_observers(viewer, live or LiveDrawing(), stream=io.StringIO())
    with progress_bar(len(config.contours) * len(config.controllers), "pdsc.compare", enabled=progress) as bar:
        results = run_study(config, study_callback(bar), observers_for, robot=arm)
    return Study([Run(case, arm, config) for case in results], config)


def check(arm=None, **options):
    """Properties P1-P3 of the arm's dynamics at random states (:func:`pdsc.model.properties.check_properties`).

    Parameters
    ----------
    arm : Robot or str, optional
        Default the paper's 3R arm.
    **options
        ``n_samples`` (200), ``seed``, ``tol``, ``speed``, ``dmdt_method``, ...

    Returns
    -------
    pdsc.model.properties.PropertyReport
        ``passed``, ``failures``, ``to_text()``; it prints as its table.

    Examples
    --------
    >>> import pdsc
    >>> report = pdsc.check("planar_3r", n_samples=20)
    >>> report.passed
    True
    >>> print(report)                                      # doctest: +ELLIPSIS
    Properties P1-P3 of planar_3r (...)
    ...
    all properties hold within the tolerance
    """
    from pdsc.model.properties import check_properties
    return check_properties(_arm(arm), **options)


def _check_plot(kind):
    if kind not in _PLOTS:
        raise PdscError(f"unknown plot {kind!r}; choose from {', '.join(_PLOTS)}")


class Run:
    """One closed-loop run and its error measures (made by :func:`run` and :func:`compare`).

    Attributes
    ----------
    robot : pdsc.model.robot.Robot
    controller : str
    contour : pdsc.motion.contours.Contour
        The contour as placed for the arm.
    simulation : pdsc.sim.engine.SimulationResult
        The 1 kHz log (``simulation.to_frame()`` for a table of it).
    metrics : pdsc.sim.metrics.RunMetrics or None
        ``metrics.contour_error.mean`` (m), ``tracking_error``, ``sync_error`` (rad), ...
    gains : pdsc.control.laws.Gains
    gain_info : dict
        Where the gains came from (the paper's preset, or the rule's derivation:
        ``rule``, ``inertia``, ``effective_inertia``, ``disturbance``).
    placement : pdsc.motion.placement.search.PlacementResult
    config : pdsc.experiments.config.StudyConfig
        Every reading and setting of the run.
    error : str or None
        Why the run stopped early (diverged or stalled), else None.

    Examples
    --------
    >>> import pdsc
    >>> r = pdsc.run("planar_3r", "circle", "TDC-PD", t_end=0.2)
    >>> r                                                  # doctest: +ELLIPSIS
    Run(TDC-PD on circle, planar_3r: contour error mean ... mm, max ... mm; 0.20 s simulated, ok)
    >>> sorted(set(r.to_frame()["quantity"]))
    ['contour_error', 'sync_error', 'tracking_error']
    >>> r.plot("contour_error").axes[0].get_ylabel()
    'distance [m]'
    """

    def __init__(self, case, robot, config):
        self._case = case
        self.robot = robot
        self.config = config
        self.controller = case.controller
        self.contour = case.geometry
        self.simulation = case.simulation
        self.metrics = case.metrics
        self.gains = case.gains
        self.gain_info = case.gain_info
        self.placement = case.placement
        self.error = case.error

    @property
    def ok(self) -> bool:
        """True if the run reached its end."""
        return self.error is None

    @property
    def wall_time(self) -> float:
        """Seconds the run took."""
        return self._case.wall_time

    def to_frame(self):
        """Mean, SD and max of |error| per quantity and joint, as a pandas DataFrame (SI units)."""
        import pandas as pd
        rows = self.metrics.rows() if self.metrics is not None else []
        return pd.DataFrame(rows, columns=["contour", "controller", "quantity", "joint", "mean", "sd", "max"])

    def plot(self, kind="path", magnify=MAGNIFICATION):
        """A matplotlib figure of the run.

        Parameters
        ----------
        kind : {"path", "contour_error", "tracking_error", "sync_error"}
            The end-effector path against the contour (its distance magnified by
            ``magnify``), or an error over time.
        magnify : float
        """
        from pdsc.plotting import error_figure, path_figure
        _check_plot(kind)
        if self.metrics is None:
            raise PdscError(f"{self.controller} on {self.contour.name} logged too little to plot: {self.error}")
        if kind == "path":
            return path_figure([self._case], self.contour, magnify)
        return error_figure([self._case], kind, f"{self.contour.name}, {self.controller}: {kind.replace('_', ' ')}")

    def scene(self, magnify=MAGNIFICATION, scene=None):
        """A :class:`pdsc.viz.MeshcatScene` with this run drawn (its own server; close it when done)."""
        from pdsc.viz import MeshcatTrace, viewer_scene
        scene = scene if scene is not None else viewer_scene(magnify)
        trace = MeshcatTrace(scene, group=self.contour.name)
        path = self.placement.task.placement.to_world(self.contour.sample_path())
        trace.on_start(self.robot, path, self.controller)
        trace.on_finish(self.simulation.t, self.simulation.theta)
        return scene

    def show(self, magnify=MAGNIFICATION, height=450):
        """The run in a Meshcat viewer embedded in the notebook (a static copy of the scene).

        Each trace is drawn as desired + ``magnify`` x (actual - desired), beside the
        desired contour; the replay is in the viewer's Animations panel.
        """
        with self.scene(magnify) as scene:
            return scene.static_cell(height=height)

    def _summary(self) -> str:
        status = "ok" if self.ok else f"DIVERGED: {self.error}"
        t_end = self.simulation.t[-1] if len(self.simulation.t) else 0.0
        if self.metrics is None:
            return f"{self.controller} on {self.contour.name}, {self.robot.name}: no metrics; {status}"
        ce = self.metrics.contour_error
        return (f"{self.controller} on {self.contour.name}, {self.robot.name}: contour error mean "
                f"{ce.mean[0] * 1e3:.4f} mm, max {ce.max[0] * 1e3:.4f} mm; {t_end:.2f} s simulated, {status}")

    def __repr__(self):
        return f"Run({self._summary()})"

    def _repr_html_(self):
        import html
        return f"<p><b>Run</b> {html.escape(self._summary())}</p>" + _table([self]).to_html(float_format="%.4f")


def _table(runs):
    """One row per run: contour error (mm), mean |joint errors| and mean |sync errors| (mrad)."""
    import pandas as pd
    rows, index = [], []
    for r in runs:
        row = {}
        if r.metrics is not None:
            m = r.metrics
            ce = m.contour_error
            row.update({"contour mean [mm]": ce.mean[0] * 1e3, "contour SD [mm]": ce.sd[0] * 1e3,
                        "contour max [mm]": ce.max[0] * 1e3})
            row.update({f"|e{j}| mean [mrad]": v * 1e3 for j, v in zip(m.tracking_error.joints, m.tracking_error.mean)})
            row.update({f"sync {j} mean [mrad]": v * 1e3 for j, v in zip(m.sync_error.joints, m.sync_error.mean)})
        row["status"] = "ok" if r.ok else "DIVERGED"
        rows.append(row)
        index.append((r.contour.name, r.controller))
    return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["contour", "controller"]))


class Study:
    """Runs of contours x controllers on one arm (made by :func:`compare`).

    Attributes
    ----------
    runs : list of Run
    config : pdsc.experiments.config.StudyConfig

    Examples
    --------
    >>> import pdsc
    >>> s = pdsc.compare(contours=["circle"], controllers=["PSC", "PDSC"], t_end=0.2, progress=False)
    >>> s                                                  # doctest: +ELLIPSIS
    Study(planar_3r: 2 runs, circle x PSC, PDSC)
    circle (contour error in mm, joint errors in mrad)
    ...
    >>> import tempfile
    >>> out = s.save(tempfile.mkdtemp(), figures=False)
    >>> (out / "summary.csv").is_file() and (out / "metadata.json").is_file()
    True
    >>> fig = s.plot("contour_error")
    >>> len(s.to_frame()) == sum(len(r.to_frame()) for r in s.runs)
    True
    """

    def __init__(self, runs, config):
        self.runs = list(runs)
        self.config = config

    @property
    def robot(self) -> Robot:
        return self.runs[0].robot

    def __getitem__(self, key) -> Run:
        contour, controller = key
        for r in self.runs:
            if r.contour.name == contour and r.controller == controller:
                return r
        raise KeyError(f"no run of {controller!r} on {contour!r}; runs: "
                       + ", ".join(f"({r.contour.name!r}, {r.controller!r})" for r in self.runs))

    def __iter__(self):
        return iter(self.runs)

    def __len__(self):
        return len(self.runs)

    def table(self):
        """One row per run: contour error (mm) and mean absolute joint and synchronization errors (mrad)."""
        return _table(self.runs)

    def to_frame(self):
        """Mean, SD and max of |error| per run, quantity and joint (SI units), as in ``summary.csv``."""
        import pandas as pd
        return pd.DataFrame(summary_rows([r._case for r in self.runs]),
                            columns=["contour", "controller", "quantity", "joint", "mean", "sd", "max"])

    def plot(self, kind="path", contour=None, magnify=MAGNIFICATION):
        """A matplotlib figure: one panel per contour (``"path"``, ``"contour_error"``) or per joint.

        Parameters
        ----------
        kind : {"path", "contour_error", "tracking_error", "sync_error"}
        contour : str, optional
            Only this contour; needed for the per-joint kinds when the study has several.
        magnify : float
            Magnification of the distance from the contour (``"path"``).
        """
        from pdsc.plotting import _figure, error_figure, path_figure
        _check_plot(kind)
        names = [contour] if contour is not None else list(dict.fromkeys(r.contour.name for r in self.runs))
        groups = {n: [r for r in self.runs if r.contour.name == n and r.metrics is not None] for n in names}
        if not all(groups.values()):
            raise PdscError(f"nothing to plot for {', '.join(n for n, g in groups.items() if not g)}; the study has "
                            + ", ".join(dict.fromkeys(r.contour.name for r in self.runs)))
        if kind in ("tracking_error", "sync_error"):
            if len(names) > 1:
                raise PdscError(f"{kind} has a panel per joint: choose one contour (contour=...) of {', '.join(names)}")
            return error_figure([r._case for r in groups[names[0]]], kind, f"{names[0]}: {kind.replace('_', ' ')}")
        fig = _figure(figsize=(5 * len(names), 5 if kind == "path" else 3.2))
        axes = fig.subplots(1, len(names), squeeze=False)[0]
        for ax, name in zip(axes, names):
            runs = groups[name]
            if kind == "path":
                path_figure([r._case for r in runs], runs[0].contour, magnify, ax=ax)
                continue
            for r in runs:
                ax.plot(r.metrics.t, r.metrics.contour_error.values[:, 0] * 1e3, lw=0.8, label=r.controller,
                        color=_color(r.controller))
            ax.set(title=f"{name}: contour error", xlabel="t [s]", ylabel="contour error [mm]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        return fig

    def save(self, out_dir, figures=True) -> Path:
        """Write ``summary.csv``, ``metadata.json``, ``stability.json``, ``runs/`` and ``figures/`` (as ``pdsc study``)."""
        return write_outputs(self.config, [r._case for r in self.runs], out_dir, figures=figures)

    def __repr__(self):
        contours = ", ".join(dict.fromkeys(r.contour.name for r in self.runs))
        controllers = ", ".join(dict.fromkeys(r.controller for r in self.runs))
        head = f"Study({self.robot.name}: {len(self.runs)} runs, {contours} x {controllers})"
        return head + format_tables([r._case for r in self.runs])

    def _repr_html_(self):
        import html
        return f"<p><b>{html.escape(repr(self).splitlines()[0])}</b></p>" + self.table().to_html(float_format="%.4f")


def _color(controller):
    from pdsc.plotting import COLORS
    return COLORS.get(controller)
