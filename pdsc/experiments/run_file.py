"""One run's NPZ file (``runs/<contour>_<controller>.npz``): its log, error series and set-up, read back whole.

:func:`write_run` writes what :class:`~pdsc.experiments.case.CaseResult` holds: the 1 kHz
log of :class:`~pdsc.sim.engine.SimulationResult` (``t``, ``theta``, ``theta_dot``, ``tau``,
``z``, ``theta_d``, ``theta_dot_d``), the error series of its
:class:`~pdsc.sim.metrics.RunMetrics` at their sample times (``metrics_t``,
``contour_error``, ``tracking_error``, ``sync_error``, ``slave_error``), the end-effector
path in the contour plane (``ee_plane``) and the contour's nearest points to it
(``ee_nearest``), and, as JSON in ``case_json``, the contour (:func:`pdsc.motion.contours.contour_to_dict`),
gains, gain derivation, controller description, solver statistics, status and the placement
(:meth:`~pdsc.motion.placement.search.PlacementResult.to_dict`: the contour's plane and
tool in the world, its scale and start, what the viewer draws the run with). Every
quantity is in SI units (m, rad, s, N m). :func:`read_run` reads the fields of the
:class:`~pdsc.experiments.case.CaseResult` back from it (the placement without its joint
trajectory, which it does not keep); :func:`pdsc.experiments.case.load_run` makes the result.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pdsc.control.laws import Gains
from pdsc.errors import PdscError
from pdsc.model.kinematics import Placement, Task
from pdsc.motion.contours import contour_from_dict, contour_to_dict
from pdsc.motion.placement.search import PlacementResult
from pdsc.sim.engine import SimulationResult
from pdsc.sim.metrics import ErrorSeries, RunMetrics
from pdsc.util.files import atomic_write, json_default

__all__ = ["RUN_FILE_VERSION", "write_run", "read_run"]

#: Version of the layout of a run's NPZ file (``case_json["version"]``).
RUN_FILE_VERSION = 1

_LOG = ("t", "theta", "theta_dot", "tau", "z", "theta_d", "theta_dot_d")
_SERIES = ("contour_error", "tracking_error", "sync_error", "slave_error")


def write_run(case, path) -> Path:
    """Write ``case`` (a :class:`~pdsc.experiments.case.CaseResult`) to ``path`` (an ``.npz``)."""
    sim, m = case.simulation, case.metrics
    # The log's names, status and message as arrays too, as SimulationResult.save_npz writes them.
    arrays = {k: getattr(sim, k) for k in _LOG} | {"controller": sim.controller, "contour": sim.contour,
                                                   "status": sim.status, "message": sim.message}
    meta = {"version": RUN_FILE_VERSION, "contour": case.contour, "controller": case.controller,
            "sim_controller": sim.controller, "sim_contour": sim.contour, "status": sim.status,
            "message": sim.message, "stats": sim.stats, "wall_time": case.wall_time, "description": case.description,
            "error": case.error, "gains": case.gains.to_dict() if case.gains is not None else None,
            "gain_info": case.gain_info,
            "geometry": contour_to_dict(case.geometry) if case.geometry is not None else None, "metrics": None,
            "placement": case.placement.to_dict() if case.placement is not None else None}
    if m is not None:
        meta["metrics"] = {"contour": m.contour, "controller": m.controller, "sampling": m.sampling,
                           "joints": {s.quantity: list(s.joints) for s in m.series()},
                           "nearest": m.ee_nearest is not None}
        arrays.update(metrics_t=m.t, ee_plane=m.ee_plane, **{s.quantity: s.values for s in m.series()})
        if m.ee_nearest is not None:
            arrays["ee_nearest"] = m.ee_nearest
    # Uncompressed: the doubles of a log deflate by about 13 %, at many times the cost of writing them.
    with atomic_write(path, "wb") as fh:                    # whole or not at all
        np.savez(fh, case_json=json.dumps(meta, default=json_default), **arrays)
    return Path(path)


def read_run(path) -> dict:
    """The fields of the :class:`~pdsc.experiments.case.CaseResult` that :func:`write_run` wrote to ``path``
    (:func:`pdsc.experiments.case.load_run` makes the result of them).

    Raises
    ------
    PdscError
        For a file that is not such a run (naming the file).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise PdscError(f"{path}: not a run's NPZ file: {exc}") from None
    if "case_json" not in data:
        raise PdscError(f"{path}: not a run file of this pdsc (no case_json); write it with Study.save or Run.save")
    meta = json.loads(str(data["case_json"]))
    sim = SimulationResult(**{k: data[k] for k in _LOG}, controller=meta["sim_controller"],
                           contour=meta["sim_contour"], status=meta["status"], message=meta["message"],
                           stats=meta["stats"])
    metrics = None
    if meta["metrics"] is not None:
        mm = meta["metrics"]
        series = {q: ErrorSeries(q, data[q], tuple(None if j is None else int(j) for j in joints))
                  for q, joints in mm["joints"].items()}
        metrics = RunMetrics(mm["contour"], mm["controller"], data["metrics_t"], series["contour_error"],
                             series["tracking_error"], series["sync_error"], series.get("slave_error"),
                             data["ee_plane"], mm["sampling"], data.get("ee_nearest"))
    geometry = contour_from_dict(meta["geometry"]) if meta["geometry"] is not None else None
    gains = Gains(**meta["gains"]) if meta["gains"] is not None else None
    placement = meta.get("placement")        # optional in the layout: None without it
    placement = _placement(placement, geometry) if placement is not None and geometry is not None else None
    return {"contour": meta["contour"], "controller": meta["controller"], "simulation": sim, "metrics": metrics,
            "wall_time": meta["wall_time"], "description": meta["description"], "geometry": geometry,
            "error": meta["error"], "placement": placement, "gains": gains, "gain_info": meta["gain_info"]}


def _placement(d, contour) -> PlacementResult:
    """The :class:`~pdsc.motion.placement.search.PlacementResult` of its ``to_dict()`` and its (placed) contour."""
    def matrix(rows):
        return tuple(tuple(float(v) for v in row) for row in rows)
    task = Task(d["task"], Placement(tuple(float(v) for v in d["origin"]), matrix(d["rotation"]), matrix(d["tool"])))
    return PlacementResult(contour, task, float(d["scale"]), tuple(d["theta0"]), d["mode"],
                           float(d["min_singular_value"]), float(d["limit_clearance_rad"]),
                           int(d["candidates_checked"]), elbow=d["elbow"])
