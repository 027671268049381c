"""The public face of pdsc: load an arm, run a controller on a contour, run a study, check P1-P3.

Everything here is re-exported by :mod:`pdsc` (``pdsc.run``, ``pdsc.Study``, ...).
The functions choose the set-up as ``pdsc study`` does (:mod:`pdsc.experiments.study`): the
contour placed for the arm (:mod:`pdsc.motion.placement.search`; the paper's placement on the
paper's arm), the inverse-kinematics branch of :class:`pdsc.motion.trajectory.IKOptions`,
the paper's gains on the paper's arm and :mod:`pdsc.control.gain_rule`'s rule on any other.
Each choice can be replaced by a keyword:

``gains``
    A :class:`pdsc.control.laws.Gains` used as it is, or a dict of replacements
    ``{"Kp": ..., "Kd": ..., "Ks": ..., "B": ...}`` (one value, or one per joint)
    applied to the preset or rule (:func:`pdsc.control.gain_rule.override_gains`).
any field of :class:`pdsc.experiments.config.StudyConfig`
    ``t_end``, ``floor``, ``friction``, ``solver``, ``psc_coupling``, ``placement``,
    ``task``, ``task_kind``, ``placement_search``, ``gain_source``, ``gain_rule``,
    ``pd_sampling``, ``jobs``, ...
one setting of those by its own name (:mod:`pdsc.experiments.settings`)
    ``rtol``, ``v_min``, ``elbow``, ``scale``, ``rate``, ``omega_n``, ...: the long options
    of ``pdsc study`` spelled as keywords (``--v-min 0.02`` is ``v_min=0.02``; the table
    is in ``docs/cli.md``).

What you bring (see ``docs/your-own.md``):

arm
    A registry name, a URDF path, a :class:`pdsc.model.robot.Robot`, a ``pinocchio.Model``
    (with its geometry as a pair ``(model, visual_model)``) or a ``RobotWrapper``;
    ``locked_joints=[...]`` locks joints at their neutral angle.
contour
    A paper contour's name or a :class:`pdsc.Contour` (``Contour.polyline``, ``Contour.arc``,
    ``Contour.parametric``, :func:`pdsc.read_contour_csv`).
controller
    A built-in's name or a factory (a :class:`pdsc.Controller` subclass or a function)
    called with the prepared case (``case.trajectory``, ``case.reference``, ``case.gains``,
    ``case.robot``) that returns a :class:`pdsc.Controller`.

Results are objects, not tuples: :class:`Run` and :class:`Study` print readably,
show as tables in Jupyter, and have ``plot``, ``to_frame``, ``save`` and ``load``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdsc.api.results import Run, Study
from pdsc.control.laws import CONTROLLERS, Controller, Gains
from pdsc.errors import PdscError
from pdsc.experiments.case import prepare, run_case
from pdsc.experiments.config import StudyConfig, contour_label, controller_label
from pdsc.experiments.settings import KEYWORDS, study_config
from pdsc.experiments.study import run_study
from pdsc.model.properties import DEFAULT_FD_STEP
from pdsc.model.robot import PLANAR_NAME, REGISTRY, Robot
from pdsc.model.robot import load_robot as _load_robot
from pdsc.motion.contours import PAPER_CONTOURS, Contour, read_contour_csv
from pdsc.util.progress import progress_bar, study_callback

__all__ = ["load_robot", "run", "compare", "check", "Run", "Study", "Contour", "Controller", "read_contour_csv"]

_ARM_FIELDS = ("contours", "controllers", "urdf", "ee_frame", "master", "locked_joints")
#: The keywords of :func:`run` and :func:`compare` beside their own parameters (``**options``):
#: the settings of :mod:`pdsc.experiments.settings`, each one a long option of ``pdsc study``.
OPTIONS = tuple(sorted(set(KEYWORDS) - set(_ARM_FIELDS)))
_GAIN_NAMES = ("Kp", "Kd", "Ks", "B")


def load_robot(arm=None, *, ee_frame=None, master=0, locked_joints=()) -> Robot:
    """An arm from a registry name, a URDF file or a Pinocchio model (default: the paper's 3R arm).

    Parameters
    ----------
    arm : str, Path, pinocchio.Model, (Model, GeometryModel), pinocchio.RobotWrapper or Robot, optional
        A registry name (``planar_3r``, ``ur5``, ``panda``, ... and ``planar_<N>r``
        for N = 2..10, see :data:`pdsc.model.robot.REGISTRY`), the path of a URDF file,
        or a model built in Python (used as it is: the compiled engine receives it).
    ee_frame : str, optional
        End-effector frame; default the registry's, else the chain's last body.
    master : int or str
        The master joint, an index (0-based) or a joint name; default the first.
    locked_joints : sequence of str
        Joints locked at their neutral angle (a reduced model, as the registry's panda's fingers).

    Returns
    -------
    pdsc.model.robot.Robot

    Examples
    --------
    >>> import pdsc
    >>> arm = pdsc.load_robot("planar_3r")
    >>> arm.nv, arm.joint_names[arm.master], arm.ee_frame
    (3, 'joint1', 'ee')
    >>> pdsc.load_robot("planar_3r", locked_joints=["joint3"]).nv
    2
    """
    if isinstance(arm, Robot):
        if not locked_joints and ee_frame is None and master in (0, arm.master):
            return arm
        return Robot.from_model((arm.model, arm._visual if not callable(arm._visual) else arm.visual_model),
                                ee_frame=ee_frame or arm.ee_frame, master=master, locked_joints=locked_joints,
                                name=arm.name)
    return _load_robot(arm, ee_frame, master, locked_joints)


def _arm(arm, locked_joints=(), ee_frame=None, master=None) -> Robot:
    """The arm of a call; ``master=None`` keeps a :class:`Robot`'s own master (else the first joint)."""
    if master is None:
        master = arm.master if isinstance(arm, Robot) else 0
    return load_robot(arm, ee_frame=ee_frame, master=master, locked_joints=locked_joints)


def _same_model(a: Robot, b: Robot) -> bool:
    ma, mb = a.model, b.model
    if a.joint_names != b.joint_names or ma.nv != mb.nv:
        return False
    return all(np.allclose(ma.inertias[j].toDynamicParameters(), mb.inertias[j].toDynamicParameters(), atol=1e-12)
               and np.allclose(ma.jointPlacements[j].homogeneous, mb.jointPlacements[j].homogeneous, atol=1e-12)
               for j in range(1, ma.njoints))


def _source(arm: Robot) -> str:
    """The name or path that loads ``arm`` again, else the arm's own description of its source.

    Every run of :func:`run` and :func:`compare` is given the arm itself (worker processes
    a copy of it), so an arm built in Python needs no file."""
    candidates = []
    if arm.name in REGISTRY or PLANAR_NAME.fullmatch(arm.name or ""):
        candidates.append(arm.name)
    if Path(arm.source).is_file():
        candidates.append(arm.source)
    for candidate in candidates:
        if _same_model(_load_robot(candidate, arm.ee_frame, arm.master), arm):
            return candidate
    return arm.source


def _contours(contours):
    """A contour or a sequence of them (names or Contours), as a tuple."""
    if contours is None:
        return tuple(StudyConfig().contours)
    if isinstance(contours, (str, Contour)):
        return (contours,)
    contours = tuple(contours)
    for c in contours:
        if not isinstance(c, (str, Contour)):
            raise PdscError(f"a contour is a name ({', '.join(PAPER_CONTOURS)}) or a pdsc.Contour, got {c!r}")
    return contours


def _controllers(controllers):
    if controllers is None:
        return tuple(CONTROLLERS)
    if isinstance(controllers, str) or not isinstance(controllers, (list, tuple)):
        return (controllers,)
    return tuple(controllers)


def _config(arm: Robot, contours, controllers, options) -> StudyConfig:
    """The study of ``options``: the keywords of :mod:`pdsc.experiments.settings` and ``gains``."""
    options = dict(options)
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise PdscError(f"unknown option(s) {', '.join(unknown)}; choose from {', '.join(sorted(OPTIONS))}")
    if "elbow" in options and options["elbow"] not in (1, -1):
        raise PdscError(f"elbow must be +1 or -1, got {options['elbow']!r}")
    gains = options.get("gains")
    if isinstance(gains, Gains):
        options["gains"] = {"linear": gains, "nonlinear": gains}
    elif isinstance(gains, dict) and gains and set(gains) <= set(_GAIN_NAMES):
        options["gain_overrides"] = {**(options.get("gain_overrides") or {}), **options.pop("gains")}
    elif gains is not None and not (isinstance(gains, dict) and set(gains) <= {"linear", "nonlinear"}):
        raise PdscError(f"gains must be a pdsc.control.laws.Gains or a dict with keys from {', '.join(_GAIN_NAMES)}, "
                        f"got {gains!r}")
    for c in controllers:
        if isinstance(c, str) and c not in CONTROLLERS:
            raise PdscError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}, or give a factory "
                            "(a pdsc.Controller subclass or a function of the prepared case)")
    return study_config(contours=contours, controllers=controllers, urdf=_source(arm), ee_frame=arm.ee_frame,
                        master=arm.master, **options)


def _call(function, arm, *args, **options) -> dict:
    """The Python call, for the provenance of ``metadata.json``."""
    def show(value):
        if isinstance(value, (tuple, list)):
            return "[" + ", ".join(show(v) for v in value) + "]"
        if isinstance(value, (str, int, float, type(None))):
            return repr(value)
        if isinstance(value, Contour):
            return f"<Contour {value.name!r}>"
        if callable(value) and not isinstance(value, Gains):
            return f"<controller {controller_label(value)!r}>"
        return repr(value)
    parts = [show(arm.name)] + [show(a) for a in args] + [f"{k}={show(v)}" for k, v in options.items()]
    return {"api_call": f"pdsc.{function}({', '.join(parts)})"}


def run(arm=None, contour="zigzag", controller="PDSC", *, locked_joints=(), ee_frame=None, master=None,
        **options) -> Run:
    """One closed-loop run: ``controller`` tracking ``contour`` on ``arm``.

    Parameters
    ----------
    arm : Robot, str, Path, pinocchio.Model or RobotWrapper, optional
        As :func:`load_robot`; default the paper's 3R arm.
    contour : str or Contour
        ``"zigzag"``, ``"diamond"``, ``"circle"``, ``"epitrochoid"`` or a :class:`pdsc.Contour`.
    controller : str or callable
        ``"TDC-PD"``, ``"PSC"``, ``"PDC-PD"``, ``"PDSC"``, or a factory called with the
        prepared case that returns a :class:`pdsc.Controller` (its ``name``, else the
        factory's, names the run).
    locked_joints : sequence of str
        Joints of ``arm`` locked at their neutral angle.
    ee_frame, master : optional
        The end-effector frame and the master joint (index or name), as for :func:`load_robot`;
        default the arm's own.
    **options
        ``gains``, the fields of :class:`pdsc.experiments.config.StudyConfig` and the settings
        of :mod:`pdsc.experiments.settings` (see :mod:`pdsc.api`); e.g.
        ``t_end=0.5`` cuts the run at 0.5 s, ``rtol=1e-8`` tightens the solver.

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
    >>> 0 < r.metrics.contour_error.mean < 1e-3              # metres, a float
    True
    >>> r.gains.Kp                                         # the paper's gains on the paper's arm
    (9090.0, 8300.0, 6720.0)
    """
    arm = _arm(arm, locked_joints, ee_frame, master)
    contour, = _contours(contour)
    config = _config(arm, (contour,), (controller,), options)
    case = run_case(config, contour, controller, prepared=prepare(config, contour, robot=arm))
    return Run(case, arm, config, _call("run", arm, contour_label(contour), controller, **options))


def compare(arm=None, contours=None, controllers=None, *, locked_joints=(), ee_frame=None, master=None,
            progress=True, viewer=None, live=None, **options) -> Study:
    """The paper's study on ``arm``: every contour with every controller, side by side.

    (Named ``compare`` because ``pdsc.experiments.study`` is the module that does the work.)

    Parameters
    ----------
    arm : Robot, str, Path, pinocchio.Model or RobotWrapper, optional
        As :func:`load_robot`; default the paper's 3R arm.
    contours : str, Contour or a sequence of them, optional
        Default the paper's four; one name (``"zigzag"``) is one contour.
    controllers : str, callable or a sequence of them, optional
        Names and factories as for :func:`run`; default the four built-in laws.
    locked_joints : sequence of str
        Joints of ``arm`` locked at their neutral angle.
    ee_frame, master : optional
        As for :func:`run`.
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
    >>> s = pdsc.compare("planar_3r", "zigzag", ["TDC-PD", "PDSC"], t_end=0.2, progress=False)
    >>> [r.controller for r in s.runs]
    ['TDC-PD', 'PDSC']
    >>> s["zigzag", "PDSC"].ok
    True
    >>> list(s.table().columns[:3])
    ['contour mean [mm]', 'contour SD [mm]', 'contour max [mm]']
    """
    arm = _arm(arm, locked_joints, ee_frame, master)
    config = _config(arm, _contours(contours), _controllers(controllers), options)
    observers_for = None
    if viewer is not None:
        import io

        from pdsc.viz import LiveDrawing, study_observers
        _, observers_for = study_observers(viewer, live or LiveDrawing(), stream=io.StringIO())
    with progress_bar(len(config.contours) * len(config.controllers), "pdsc.compare", enabled=progress) as bar:
        results = run_study(config, study_callback(bar), observers_for, robot=arm)
    call = _call("compare", arm, [contour_label(c) for c in config.contours], list(config.controllers), **options)
    return Study([Run(case, arm, config) for case in results], config, call)


def check(arm=None, *, locked_joints=(), ee_frame=None, master=None, n_samples=200, seed=0, tol=None, speed=2.0,
          dmdt_method="rnea", fd_step=DEFAULT_FD_STEP):
    """Properties P1-P3 of the arm's dynamics at random states (:func:`pdsc.model.properties.check_properties`).

    Parameters
    ----------
    arm : Robot, str, Path, pinocchio.Model or RobotWrapper, optional
        As :func:`load_robot`; default the paper's 3R arm.
    locked_joints : sequence of str
    ee_frame, master : optional
        As for :func:`run`.
    n_samples : int
        Random states (within the joint limits).
    seed : int or None
    tol : float, optional
        Tolerance on the relative errors (default per property).
    speed : float
        Joint velocities uniform in [-speed, speed] rad/s.
    dmdt_method : {"rnea", "central"}
        dM/dt from RNEA derivatives or central differences of M.
    fd_step : float
        Central differences: displacement of the fastest joint (rad).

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
    return check_properties(_arm(arm, locked_joints, ee_frame, master), n_samples=n_samples, seed=seed, tol=tol,
                            speed=speed, dmdt_method=dmdt_method, fd_step=fd_step)
