"""The results of the public face: :class:`Run` and :class:`Study`, their tables, figures and files.

Every number a result holds is in SI units (m, rad, s); only the printed and HTML
tables show mm and mrad, with the unit in each column's header. Joints are named as
in the arm's URDF. The figures of :meth:`Run.plot` and :meth:`Study.plot` are made by
pyplot, so that ``plt.show()`` shows them and a notebook displays them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from pdsc.errors import PdscError
from pdsc.experiments.outputs import format_tables, summary_rows, write_outputs
from pdsc.experiments.provenance import provenance
from pdsc.experiments.case import load_run, run_file_name
from pdsc.plotting import MAGNIFICATION, controller_colors

__all__ = ["Stat", "Metrics", "Run", "Study", "PLOTS"]

#: The kinds of :meth:`Run.plot` and :meth:`Study.plot`.
PLOTS = ("path", "contour_error", "tracking_error", "sync_error")
_FRAME_COLUMNS = ["contour", "controller", "quantity", "joint", "mean", "sd", "max"]


@dataclass(frozen=True)
class Stat:
    """Mean, SD and maximum of an error's absolute value over the run (floats, SI units).

    Examples
    --------
    >>> import pdsc
    >>> ce = pdsc.run("planar_3r", "zigzag", "PDSC", t_end=0.2).metrics.contour_error
    >>> type(ce.mean), ce.sd <= ce.max
    (<class 'float'>, True)
    """

    mean: float
    sd: float
    max: float


class Metrics:
    """A run's error measures as floats, keyed by the URDF's joint names.

    Attributes
    ----------
    contour_error : Stat
        Distance of the end effector from the contour (m).
    tracking_error : dict of str to Stat
        Per joint (rad).
    sync_error : dict of str to Stat
        Per joint j: eps_j = e_j - e_(next joint of the synchronised set) (rad).
    t : ndarray
        The sample times of the series (s).
    series : pdsc.sim.metrics.RunMetrics
        The samples themselves (``series.contour_error.values``, ...).

    Examples
    --------
    >>> import pdsc
    >>> m = pdsc.run("planar_3r", "zigzag", "TDC-PD", t_end=0.2).metrics
    >>> list(m.tracking_error)
    ['joint1', 'joint2', 'joint3']
    >>> m.series.contour_error.values.shape[1]
    1
    """

    def __init__(self, metrics, joint_names):
        self.series = metrics
        self.t = metrics.t

        def stats(s):
            return [Stat(float(a), float(b), float(c)) for a, b, c in zip(s.mean, s.sd, s.max)]
        self.contour_error = stats(metrics.contour_error)[0]
        self.tracking_error = dict(zip(_names(metrics.tracking_error.joints, joint_names),
                                       stats(metrics.tracking_error)))
        self.sync_error = dict(zip(_names(metrics.sync_error.joints, joint_names), stats(metrics.sync_error)))

    def __repr__(self):
        return f"Metrics(contour_error={self.contour_error}, joints={list(self.tracking_error)})"


def _names(joints, joint_names):
    return [joint_names[j - 1] if joint_names is not None and j else (str(j) if j else "") for j in joints]


def _check_plot(kind):
    if kind not in PLOTS:
        raise PdscError(f"unknown plot {kind!r}; choose from {', '.join(PLOTS)}")


def _frame(rows, joint_names):
    """The rows of :meth:`RunMetrics.rows` as a DataFrame: joints by name (str), numbers float64."""
    import pandas as pd
    rows = [(c, k, q, _names((j,), joint_names)[0] if j != "" else "", mean, sd, mx)
            for c, k, q, j, mean, sd, mx in rows]
    frame = pd.DataFrame(rows, columns=_FRAME_COLUMNS)
    return frame.astype({"contour": str, "controller": str, "quantity": str, "joint": str,
                         "mean": float, "sd": float, "max": float})


def _pyplot_error_figure(cases, kind, title, joint_names):
    """:func:`pdsc.plotting.error_figure` into a pyplot figure, the joints named as in the URDF."""
    import matplotlib.pyplot as plt

    from pdsc.plotting import error_figure, set_margins
    joints = list(dict.fromkeys(j for c in cases for j in getattr(c.metrics, kind).joints))
    fig = plt.figure(figsize=(8, 2.2 * len(joints) + 0.6))
    fig.subplots(len(joints), 1, sharex=True, squeeze=False)
    set_margins(fig, left=1.06, right=0.15, top=0.47, bottom=0.585, gap=0.2)
    error_figure(cases, kind, title, fig=fig)
    unit = "m" if kind == "contour_error" else "rad"
    for ax, name in zip(fig.axes, _names(joints, joint_names)):
        ax.set_ylabel(f"{name or 'distance'} [{unit}]")
    return fig


class Run:
    """One closed-loop run and its error measures (made by :func:`pdsc.run`, :func:`pdsc.compare`, :meth:`load`).

    Attributes
    ----------
    robot : pdsc.model.robot.Robot or None
        None for a loaded run whose arm cannot be loaded again (a model built in Python).
    controller : str
    contour : pdsc.motion.contours.Contour
        The contour as placed for the arm.
    simulation : pdsc.sim.engine.SimulationResult
        The 1 kHz log (``simulation.to_frame()`` for a table of it); ``simulation.stats``
        says which engine ran and, for a controller without ``partials``, that its
        Jacobian was taken by finite differences (``"controller_jacobian"``).
    metrics : Metrics or None
        ``metrics.contour_error.mean`` (m, a float), ``tracking_error["joint1"]`` (rad), ...
    gains : pdsc.control.laws.Gains
    gain_info : dict
        Where the gains came from (the paper's preset, or the rule's derivation:
        ``rule``, ``inertia``, ``effective_inertia``, ``disturbance``).
    placement : pdsc.motion.placement.search.PlacementResult or None
        Where the contour was placed (a loaded run's, from its file, without the joint
        trajectory); None for a file written before placements were kept.
    config : pdsc.experiments.config.StudyConfig or None
        Every reading and setting of the run (None for a loaded run).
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

    def __init__(self, case, robot, config, call=None):
        self._case = case
        self._call = call
        self.robot = robot
        self.config = config
        self.controller = case.controller
        self.contour = case.geometry
        self.simulation = case.simulation
        self.metrics = Metrics(case.metrics, self.joint_names) if case.metrics is not None else None
        self.gains = case.gains
        self.gain_info = case.gain_info
        self.placement = case.placement
        self.error = case.error

    @property
    def joint_names(self):
        """The arm's joints, as the URDF names them."""
        return self.robot.joint_names if self.robot is not None else None

    @property
    def ok(self) -> bool:
        """True if the run reached its end."""
        return self.error is None

    @property
    def wall_time(self) -> float:
        """Seconds the run took."""
        return self._case.wall_time

    def to_frame(self):
        """Mean, SD and max of |error| per quantity and joint (by name), as a pandas DataFrame (SI units)."""
        return _frame(self._case.metrics.rows() if self._case.metrics is not None else [], self.joint_names)

    def plot(self, kind="path", magnify=MAGNIFICATION):
        """A pyplot figure of the run (``plt.show()`` shows it; a notebook displays it).

        Parameters
        ----------
        kind : {"path", "contour_error", "tracking_error", "sync_error"}
            The end-effector path against the contour (its distance magnified by
            ``magnify``), or an error over time (m, rad).
        magnify : float
        """
        _check_plot(kind)
        if self._case.metrics is None:
            raise PdscError(f"{self.controller} on {self.contour.name} logged too little to plot: {self.error}")
        if kind == "path":
            import matplotlib.pyplot as plt

            from pdsc.plotting import path_figure
            fig, ax = plt.subplots(figsize=(6, 6))
            path_figure([self._case], self.contour, magnify, ax=ax)
            fig.tight_layout()
            return fig
        return _pyplot_error_figure([self._case], kind,
                                    f"{self.contour.name}, {self.controller}: {kind.replace('_', ' ')}",
                                    self.joint_names)

    def scene(self, magnify=MAGNIFICATION, scene=None):
        """A :class:`pdsc.viz.MeshcatScene` with this run drawn (its own server; close it when done)."""
        from pdsc.viz import MeshcatTrace, viewer_scene
        if self.robot is None:
            raise PdscError(f"{self.controller} on {self.contour.name}: a loaded run without its arm cannot be drawn; "
                            "load it with its arm (pdsc.Run.load(path, robot=arm) or pdsc.Study.load(folder, "
                            "robot=arm))")
        if self.placement is None:
            raise PdscError(f"{self.controller} on {self.contour.name}: its file keeps no placement to draw it "
                            "with (written by an earlier pdsc); run it again")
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

    def save(self, path) -> Path:
        """Write the run to ``path`` (an ``.npz``: :mod:`pdsc.experiments.run_file`); :meth:`load` reads it."""
        from pdsc.experiments.run_file import write_run
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_run(self._case, path)

    @classmethod
    def load(cls, path, robot=None) -> "Run":
        """The run that :meth:`save` (or :meth:`Study.save`, in ``runs/``) wrote to ``path``.

        ``robot``: the arm, for its joint names and the viewer (:meth:`show`; default
        None: the joints are then numbered from 1, and the run cannot be shown)."""
        return cls(load_run(path), robot, None)

    def _summary(self) -> str:
        status = "ok" if self.ok else f"DIVERGED: {self.error}"
        t_end = self.simulation.t[-1] if len(self.simulation.t) else 0.0
        arm = self.robot.name if self.robot is not None else "arm not loaded"
        if self.metrics is None:
            return f"{self.controller} on {self.contour.name}, {arm}: no metrics; {status}"
        ce = self.metrics.contour_error
        return (f"{self.controller} on {self.contour.name}, {arm}: contour error mean "
                f"{ce.mean * 1e3:.4f} mm, max {ce.max * 1e3:.4f} mm; {t_end:.2f} s simulated, {status}")

    def __repr__(self):
        return f"Run({self._summary()})"

    def _repr_html_(self):
        import html
        return f"<p><b>Run</b> {html.escape(self._summary())}</p>" + _table([self]).to_html(float_format="%.4f")


def _table(runs):
    """One row per run: contour error (mm), mean |joint errors| and mean |sync errors| (mrad), joints by name."""
    import pandas as pd
    rows, index = [], []
    for r in runs:
        row = {}
        if r.metrics is not None:
            m = r.metrics
            ce = m.contour_error
            row.update({"contour mean [mm]": ce.mean * 1e3, "contour SD [mm]": ce.sd * 1e3,
                        "contour max [mm]": ce.max * 1e3})
            row.update({f"|e| {j} mean [mrad]": s.mean * 1e3 for j, s in m.tracking_error.items()})
            row.update({f"sync {j} mean [mrad]": s.mean * 1e3 for j, s in m.sync_error.items()})
        row["status"] = "ok" if r.ok else "DIVERGED"
        rows.append(row)
        index.append((r.contour.name, r.controller))
    return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["contour", "controller"]))


class Study:
    """Runs of contours x controllers on one arm (made by :func:`pdsc.compare` or :meth:`load`).

    Attributes
    ----------
    runs : list of Run
    config : pdsc.experiments.config.StudyConfig or None
        None for a loaded study (``metadata`` holds its readings).
    metadata : dict or None
        A loaded study's ``metadata.json``.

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
    >>> len(pdsc.Study.load(out))
    2
    >>> fig = s.plot("contour_error")
    >>> len(s.to_frame()) == sum(len(r.to_frame()) for r in s.runs)
    True
    """

    def __init__(self, runs, config, call=None, metadata=None):
        self.runs = list(runs)
        self.config = config
        self.metadata = metadata
        self._call = call

    @property
    def robot(self):
        return self.runs[0].robot if self.runs else None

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
        return _frame(summary_rows([r._case for r in self.runs]), self.runs[0].joint_names if self.runs else None)

    def plot(self, kind="path", contour=None, magnify=MAGNIFICATION):
        """A pyplot figure: one panel per contour (``"path"``, ``"contour_error"``) or per joint (SI units).

        Parameters
        ----------
        kind : {"path", "contour_error", "tracking_error", "sync_error"}
        contour : str, optional
            Only this contour; needed for the per-joint kinds when the study has several.
        magnify : float
            Magnification of the distance from the contour (``"path"``).
        """
        import matplotlib.pyplot as plt

        from pdsc.plotting import path_figure
        _check_plot(kind)
        names = [contour] if contour is not None else list(dict.fromkeys(r.contour.name for r in self.runs))
        groups = {n: [r for r in self.runs if r.contour.name == n and r.metrics is not None] for n in names}
        if not all(groups.values()):
            raise PdscError(f"nothing to plot for {', '.join(n for n, g in groups.items() if not g)}; the study has "
                            + ", ".join(dict.fromkeys(r.contour.name for r in self.runs)))
        if kind in ("tracking_error", "sync_error"):
            if len(names) > 1:
                raise PdscError(f"{kind} has a panel per joint: choose one contour (contour=...) of {', '.join(names)}")
            return _pyplot_error_figure([r._case for r in groups[names[0]]], kind,
                                        f"{names[0]}: {kind.replace('_', ' ')}", self.runs[0].joint_names)
        fig, axes = plt.subplots(1, len(names), squeeze=False, figsize=(5 * len(names), 5 if kind == "path" else 3.2))
        colors = controller_colors([r.controller for r in self.runs])
        for ax, name in zip(axes[0], names):
            runs = groups[name]
            if kind == "path":
                path_figure([r._case for r in runs], runs[0].contour, magnify, ax=ax)
                continue
            for r in runs:
                ax.plot(r.metrics.t, r._case.metrics.contour_error.values[:, 0], lw=0.8, label=r.controller,
                        color=colors[r.controller])
            ax.set(title=f"{name}: contour error", xlabel="t [s]", ylabel="contour error [m]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        return fig

    def save(self, out_dir, figures=True) -> Path:
        """Write ``summary.csv``, ``metadata.json``, ``stability.json``, ``runs/`` and ``figures/`` (as ``pdsc study``).

        Into a folder of an earlier study, the files that study's manifest lists (:mod:`pdsc.util.folder`)
        are replaced; no other file of the folder is touched. :meth:`load` reads the folder.
        """
        if self.config is None:
            raise PdscError("a loaded study is already saved (its folder is its record); run it again to save anew")
        prov = provenance(self.robot, self._call or {"api_call": "pdsc.Study(...)"}) if self.robot else None
        return write_outputs(self.config, [r._case for r in self.runs], out_dir, figures=figures, provenance=prov,
                             robot=self.robot)

    @classmethod
    def load(cls, out_dir, robot=None) -> "Study":
        """The study that :meth:`save` or ``pdsc study`` wrote into ``out_dir``: its runs (``runs/*.npz``, in the
        order of ``metadata.json``) and ``metadata``.

        ``robot``: the arm; default loaded again from the metadata's provenance when it
        names a registry arm or a URDF file (with its locked joints), else None."""
        out = Path(out_dir)
        try:
            meta = json.loads((out / "metadata.json").read_text())
        except (OSError, ValueError) as exc:
            raise PdscError(f"{out}: not a study's folder (metadata.json: {exc})") from None
        robot = robot if robot is not None else _arm_of(meta)
        runs = []
        for entry in meta.get("runs", []):
            path = out / "runs" / run_file_name(entry["contour"], entry["controller"])
            if not path.is_file():
                raise PdscError(f"{out}: metadata.json lists the run {entry['controller']} on {entry['contour']}, "
                                f"but {path} is missing")
            runs.append(Run(load_run(path), robot, None))
        return cls(runs, None, metadata=meta)

    def __repr__(self):
        contours = ", ".join(dict.fromkeys(r.contour.name for r in self.runs))
        controllers = ", ".join(dict.fromkeys(r.controller for r in self.runs))
        arm = self.robot.name if self.robot is not None else "arm not loaded"
        head = f"Study({arm}: {len(self.runs)} runs, {contours} x {controllers})"
        return head + format_tables([r._case for r in self.runs], self.runs[0].joint_names if self.runs else None)

    def _repr_html_(self):
        import html
        return f"<p><b>{html.escape(repr(self).splitlines()[0])}</b></p>" + self.table().to_html(float_format="%.4f")


def _arm_of(meta):
    """The arm of a study's metadata, loaded again from its URDF or registry name (None if it cannot be)."""
    from pdsc.model.robot import REGISTRY, load_robot
    arm = (meta.get("provenance") or {}).get("arm") or {}
    source = arm.get("urdf") or (arm.get("name") if arm.get("name") in REGISTRY else None)
    if source is None:
        return None
    try:
        return load_robot(source, arm.get("ee_frame"), arm.get("master", 0), arm.get("locked_joints") or ())
    except PdscError:
        return None
